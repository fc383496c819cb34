"""The request and response models of /v1 (they make the OpenAPI schema)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field


class JobRequest(BaseModel):
    spec: dict[str, Any] = Field(
        description="the job spec (docs/job.schema.json); paths are asset "
        "references `sha256:HEX` from POST /v1/assets"
    )
    chunk_size: int | None = Field(None, ge=1, le=10_000, description="frames per task")
    animation: Literal["webp", "apng"] | None = Field(
        None, description="also make an animated preview"
    )


class PreviewRequest(BaseModel):
    spec: dict[str, Any] = Field(
        description="a job spec, resolution at most 512x512; outputs are ignored"
    )
    frame: int = Field(0, ge=0, le=1_000_000, description="index of the sequence's frame to render")
    format: Literal["png", "webp"] = "png"


class Asset(BaseModel):
    sha256: str
    kind: Literal["mesh", "image", "keys"]
    ext: str
    size: int
    filename: str | None
    entry: str | None = Field(None, description="a zip asset: the mesh file inside it")
    created: bool = False


class Error(BaseModel):
    detail: str
    field: str | None = None
    reason: str | None = None


ERRORS = {s: {"model": Error} for s in (401, 404, 408, 409, 413, 415, 422, 429, 503)}

MULTIPART_DOC = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/JobRequest"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["spec"],
                    "properties": {
                        "spec": {
                            "type": "string",
                            "description": "the job spec as JSON; paths may name the files below",
                        },
                        "chunk_size": {"type": "integer", "minimum": 1},
                        "animation": {"type": "string", "enum": ["webp", "apng"]},
                        "mesh": {"type": "string", "format": "binary"},
                        "texture": {"type": "string", "format": "binary"},
                        "keys": {"type": "string", "format": "binary"},
                    },
                }
            },
        },
    }
}

"""The request and response models of /v1 (they make the OpenAPI schema)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field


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
        description="a job spec, resolution at most 512x512; its outputs are ignored but "
        "`outputs.first_frame`, which numbers the frames"
    )
    frame: int | None = Field(
        None,
        ge=0,
        le=1_000_000,
        description="the number of the frame to render, as the job's files are numbered "
        "(from `outputs.first_frame`, 1 by default, as in GET /v1/jobs/{id}/frames/{n}); "
        "default: the first frame",
    )
    format: Literal["png", "webp"] = "png"


JobState = Literal["queued", "running", "done", "failed", "cancelled"]


class JobFrames(BaseModel):
    done: int = Field(description="frames rendered so far")
    total: int
    first: int = Field(description="the first frame's number (`outputs.first_frame`)")


class JobChunks(BaseModel):
    total: int
    done: int
    running: int
    size: int = Field(description="frames per chunk (task)")
    retries: int = Field(description="chunks run again after a lost worker or an error")


class JobTimings(BaseModel):
    queued_s: float = Field(description="from submission to the first chunk's start")
    wall_s: float = Field(description="from submission to the end (or now)")
    render_s: float = Field(description="the finished chunks' render time, summed")


class JobLinks(BaseModel):
    model_config = ConfigDict(populate_by_name=True)

    self_: str = Field(alias="self")
    events: str
    cancel: str
    frame: str = Field(description="a template: `{n}` is a frame number")
    artifacts: str


class Job(BaseModel):
    """A job as the API shows it. Times are seconds since the epoch, by the job table's
    clock."""

    id: str
    name: str
    state: JobState
    frames: JobFrames
    chunks: JobChunks
    created: float
    started: float | None
    finished: float | None
    timings: JobTimings
    error: str | None
    links: JobLinks


class SubmittedJob(Job):
    replayed: bool = Field(description="an Idempotency-Key's earlier job, not a new one")


class JobList(BaseModel):
    jobs: list[Job]
    next_cursor: str | None = Field(description="pass as ?cursor= for the next page")


class Artifacts(BaseModel):
    state: JobState
    files: list[str]
    links: dict[str, str] = Field(description="manifest, zip and animation, once done")


class Asset(BaseModel):
    sha256: str
    kind: Literal["mesh", "image", "keys", "animation"]
    ext: str
    size: int
    filename: str | None
    entry: str | None = Field(None, description="a zip asset: the mesh file inside it")
    created: bool = False


class Error(BaseModel):
    detail: str
    field: str | None = None
    reason: str | None = None


ERRORS: dict[int | str, dict[str, Any]] = {
    s: {"model": Error} for s in (401, 404, 408, 409, 413, 415, 422, 429, 503)
}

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

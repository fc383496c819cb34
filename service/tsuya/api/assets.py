"""POST /v1/assets (upload), GET and DELETE /v1/assets/{sha256}. An asset is the token's
that uploaded it: other tokens get 404."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, UploadFile
from fastapi.responses import JSONResponse, Response
from starlette.concurrency import run_in_threadpool

from .deps import AssetsDep, Owner, Sha, auth, multipart_body
from .schemas import ERRORS, Asset

router = APIRouter(prefix="/v1/assets", tags=["assets"], dependencies=[Depends(auth)])


def _sha(s: str) -> str:
    return s.removeprefix("sha256:")


def _body(row: dict[str, Any], created: bool) -> Asset:
    return Asset(
        sha256=row["sha256"],
        kind=row["kind"],
        ext=row["ext"],
        size=row["size"],
        filename=row["filename"],
        entry=row["entry"],
        created=created,
    )


@router.post(
    "",
    status_code=201,
    response_model=Asset,
    responses={200: {"model": Asset}, **ERRORS},
    dependencies=[Depends(multipart_body)],
)
async def upload(file: UploadFile, owner: Owner, assets: AssetsDep) -> JSONResponse:
    """A mesh (or a zip of a mesh with its MTL, textures, .bin), an image or a key file;
    checked by the renderer's own loaders. 201 when new to this token, 200 when it holds
    these bytes already."""
    row, created = await run_in_threadpool(assets.ingest, owner, file.file, file.filename, "file")
    return JSONResponse(
        _body(row, created).model_dump(mode="json"),
        status_code=201 if created else 200,
        headers={"Location": f"/v1/assets/{row['sha256']}"},
    )


@router.get("/{sha256}", response_model=Asset, responses=ERRORS)
def get(sha256: Sha, owner: Owner, assets: AssetsDep) -> Asset:
    return _body(assets.get(owner, _sha(sha256)), False)


@router.delete("/{sha256}", status_code=204, responses=ERRORS)
def delete(sha256: Sha, owner: Owner, assets: AssetsDep) -> Response:
    """Forget the asset for this token (409 while one of its live jobs uses it)."""
    assets.delete(owner, _sha(sha256))
    return Response(status_code=204)

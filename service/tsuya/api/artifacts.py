"""A job's outputs: GET /v1/jobs/{id}/frames/{n}, /artifacts, /artifacts/{name}."""

from __future__ import annotations

import json
import threading
import zipfile
from pathlib import Path
from typing import Literal

from fastapi import APIRouter, Depends
from fastapi.responses import FileResponse

from ..errors import Conflict, NotFound
from ..io import atomic
from ..jobs.submit import job_dir
from .deps import JobId, Owner, SettingsDep, StoreDep, auth
from .jobs import own_job
from .schemas import ERRORS, Artifacts

router = APIRouter(prefix="/v1/jobs", tags=["artifacts"], dependencies=[Depends(auth)])
_ZIP_LOCK = threading.Lock()


@router.get(
    "/{job_id}/frames/{n}",
    response_class=FileResponse,
    responses={200: {"content": {"image/png": {}, "image/x-exr": {}}}, **ERRORS},
)
def frame(
    job_id: JobId,
    n: int,
    owner: Owner,
    store: StoreDep,
    settings: SettingsDep,
    format: Literal["png", "exr"] | None = None,
) -> FileResponse:
    """Frame number `n` (numbered as the files are: from `outputs.first_frame`)."""
    row = own_job(store, job_id, owner)
    outs = json.loads(row["spec"]).get("outputs") or {}
    first = outs.get("first_frame", 1)
    name = outs.get("name", "frame")
    if not first <= n < first + row["frames_total"]:
        raise NotFound(
            "frame", f"{n} is not a frame of this job ({first}-{first + row['frames_total'] - 1})"
        )
    has_png = outs.get("png", {}) is not None
    fmt = format or ("png" if has_png else "exr")
    p = job_dir(settings, job_id) / "out" / f"{name}.{n:04d}.{fmt}"
    if not p.is_file():
        if (fmt == "png" and not has_png) or (fmt == "exr" and outs.get("exr", {}) is None):
            raise NotFound("format", f"this job writes no {fmt} frames")
        raise Conflict("frame", f"{n} is not rendered yet (job is {row['state']})")
    return FileResponse(
        p, media_type="image/png" if fmt == "png" else "image/x-exr", filename=p.name
    )


def _outputs(out: Path) -> list[Path]:
    """The finished files in a job's output folder (no hidden or temporary ones)."""
    if not out.is_dir():
        return []
    return sorted(p for p in out.iterdir() if p.is_file() and not p.name.startswith("."))


@router.get("/{job_id}/artifacts", response_model=Artifacts, responses=ERRORS)
def artifacts(job_id: JobId, owner: Owner, store: StoreDep, settings: SettingsDep) -> Artifacts:
    row = own_job(store, job_id, owner)
    files = [p.name for p in _outputs(job_dir(settings, job_id) / "out")]
    base = f"/v1/jobs/{job_id}/artifacts"
    links = {}
    if row["state"] == "done":
        links = {"manifest": f"{base}/manifest.json", "zip": f"{base}/frames.zip"}
        for f in files:
            if f.startswith("animation."):
                links["animation"] = f"{base}/{f}"
    return Artifacts(
        state=row["state"], files=[f for f in files if f != "manifest.json"], links=links
    )


@router.get("/{job_id}/artifacts/{name}", response_class=FileResponse, responses=ERRORS)
def artifact(
    job_id: JobId,
    name: Literal["manifest.json", "frames.zip", "animation.webp", "animation.apng"],
    owner: Owner,
    store: StoreDep,
    settings: SettingsDep,
) -> FileResponse:
    row = own_job(store, job_id, owner)
    if row["state"] != "done":
        raise Conflict("state", f"job {job_id} is {row['state']}; artifacts come when it is done")
    folder = job_dir(settings, job_id)
    if name == "frames.zip":
        p = folder / "frames.zip"
        with _ZIP_LOCK:
            if not p.is_file():
                _make_zip(folder / "out", p)
        return FileResponse(p, media_type="application/zip", filename=f"{row['name']}.zip")
    p = folder / "out" / name
    if not p.is_file():
        raise NotFound("artifact", f"this job has no {name}")
    media = {
        "manifest.json": "application/json",
        "animation.webp": "image/webp",
        "animation.apng": "image/apng",
    }[name]
    return FileResponse(p, media_type=media)


def _make_zip(out: Path, dst: Path) -> None:
    with (
        atomic.replacing(dst) as tmp,
        zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as z,
    ):
        for p in _outputs(out):
            z.write(p, p.name)

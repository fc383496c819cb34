"""POST /v1/preview: one frame rendered at once on the API process's GL engine, bypassing
the queue, cached on disk by the hash of its inputs and its owner (a token never sees
another's entries), the cache bounded by entries and bytes (least recently used go)."""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from pathlib import Path

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response

from ..errors import SpecError
from ..io.atomic import write_bytes
from ..jobs.submit import canonical_spec, check_limits, digest, materialise
from .deps import Owner, auth, json_body, state
from .schemas import ERRORS, PreviewRequest

router = APIRouter(prefix="/v1/preview", tags=["preview"], dependencies=[Depends(auth)])


class PreviewCache:
    """Encoded previews on disk, at most `max_entries` files and `max_bytes` bytes."""

    def __init__(self, folder: Path, max_entries: int, max_bytes: int):
        self.folder, self.max_entries, self.max_bytes = folder, max_entries, max_bytes
        folder.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._index: OrderedDict[str, int] = OrderedDict()
        files = [p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")]
        for p in sorted(files, key=lambda p: p.stat().st_mtime):
            self._index[p.name] = p.stat().st_size
        self.bytes = sum(self._index.values())
        with self._lock:
            self._evict()

    def _evict(self) -> None:
        while self._index and (len(self._index) > self.max_entries or self.bytes > self.max_bytes):
            name, size = self._index.popitem(last=False)
            self.bytes -= size
            (self.folder / name).unlink(missing_ok=True)

    def get(self, name: str) -> bytes | None:
        with self._lock:
            if name not in self._index:
                return None
            self._index.move_to_end(name)
        try:
            return (self.folder / name).read_bytes()
        except OSError:
            return None

    def has(self, name: str) -> bool:
        with self._lock:
            return name in self._index

    def put(self, name: str, data: bytes) -> None:
        if self.max_entries == 0 or len(data) > self.max_bytes:
            return
        write_bytes(self.folder / name, data)
        with self._lock:
            if name in self._index:
                self.bytes -= self._index.pop(name)
            self._index[name] = len(data)
            self.bytes += len(data)
            self._evict()

    def __len__(self) -> int:
        return len(self._index)


def _key(st, owner: str, spec: dict, frame: int, fmt: str) -> str:
    fp = st.gl.fingerprint if st.gl else ""
    return digest({"owner": owner, "spec": spec, "frame": frame, "format": fmt, "renderer": fp})


@router.post(
    "",
    response_class=Response,
    dependencies=[Depends(json_body)],
    responses={
        200: {"content": {"image/png": {}, "image/webp": {}}},
        304: {"description": "not modified"},
        **ERRORS,
    },
)
def preview(req: PreviewRequest, request: Request, owner: Owner):
    st = state(request)
    t0 = time.perf_counter()
    spec = canonical_spec(req.spec)
    spec["outputs"] = {"name": "preview", "exr": None, "png": {"bits": 8}}
    key = _key(st, owner, spec, req.frame, req.format)
    name = f"{key}.{req.format}"
    inm = request.headers.get("if-none-match")
    if inm and key in inm and st.previews.has(name):
        st.metrics.preview(time.perf_counter() - t0, "304")
        return Response(status_code=304, headers={"ETag": f'"{key}"'})
    data = st.previews.get(name)
    hit = data is not None
    if data is None:
        data = _render(st, owner, spec, req.frame, req.format)
        st.previews.put(name, data)
    st.metrics.preview(time.perf_counter() - t0, "hit" if hit else "miss")
    return Response(
        data,
        media_type=f"image/{req.format}",
        headers={
            "ETag": f'"{key}"',
            "Cache-Control": "private, max-age=0, must-revalidate",
            "X-Tsuya-Cache": "hit" if hit else "miss",
        },
    )


def _render(st, owner: str, spec: dict, frame: int, fmt: str) -> bytes:
    from ..rendering.live import encode_png
    from ..sequence import frames as job_frames

    # Assets are linked under their content hashes into the owner's folder, so a scene
    # seen before resolves to the same paths and its built renderer is reused (warm: one
    # draw and one readback per preview).
    folder = st.settings.storage / "previews-inputs" / owner.replace(":", "_")
    job, _ = materialise(st.assets, owner, spec, folder)
    check_limits(st.settings, job, side=st.settings.preview_max_side)
    frames = job_frames(job.spec)
    if not 0 <= frame < len(frames):
        n = len(frames)
        raise SpecError(
            "frame", f"{frame} is not a frame index of the sequence's {n} frames (0-{n - 1})"
        )
    pixels, _ = st.live.frame(job, frames[frame])
    return encode_png(pixels, fmt)

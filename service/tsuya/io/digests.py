"""Content digests for the disk caches (the bench's float64 references, the pilot's
measurements): SHA-256 of what a file holds and of the package's own source,
so that an entry keyed by them is never read stale."""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

import numpy as np

from .images import read_pixels_raw

PACKAGE = Path(__file__).resolve().parents[1]
SHADERS = PACKAGE / "shaders"
_IMAGES = {".exr", ".png", ".jpg", ".jpeg", ".tif", ".tiff", ".hdr"}


@lru_cache(maxsize=4)
def source_digest(exclude: frozenset[str] = frozenset(), shaders: bool = False) -> str:
    """SHA-256 of the package's Python source less the top-level folders in `exclude`
    (and of its shaders/ where `shaders`): what a cached result is computed by."""
    h = hashlib.sha256()
    files = sorted(PACKAGE.rglob("*.py"))
    if shaders:
        files += sorted(p for p in SHADERS.rglob("*") if p.is_file())
    for p in files:
        rel = p.relative_to(PACKAGE)
        if rel.parts[0] in exclude:
            continue
        h.update(str(rel).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def file_digest(path: Path) -> str:
    """SHA-256 of what a file holds: an image's pixels and channel names (its header
    carries a write time), any other file's bytes."""
    h = hashlib.sha256()
    if Path(path).suffix.lower() in _IMAGES:
        px, info = read_pixels_raw(path)
        h.update(repr((px.shape, px.dtype.str, info["channels"])).encode())
        h.update(np.ascontiguousarray(px).tobytes())
        return h.hexdigest()
    return bytes_digest(path)


def bytes_digest(path: Path) -> str:
    """SHA-256 of a file's bytes as stored, kept per path, size and modification time (a
    file read again costs a stat)."""
    st = Path(path).stat()
    return _bytes_digest(str(path), st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=256)
def _bytes_digest(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()

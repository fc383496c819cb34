"""A disk cache of float64 reference images, for the bench and the tests that measure
against the reference (`measure.reference`).

A reference costs seconds to minutes and changes only when what it is computed from
does: the scene (the spec less how GL renders it), what its mesh and textures hold, and
the code that loads and resolves the scene and computes the reference (the package's
source less the GL frame pass and the service). The key hashes all of them, so a stale
entry is never read. Off unless `TSUYA_REFERENCE_CACHE` names a folder (the tests set
.cache/reference in the checkout); entries are written atomically, so xdist workers can
share the folder.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..io.atomic import replacing
from ..io.images import read_pixels_raw

ENV = "TSUYA_REFERENCE_CACHE"
_NOT_THE_REFERENCE = {"gl", "api", "web", "jobs", "farm"}
_IMAGES = {".exr", ".png", ".jpg", ".jpeg", ".tif", ".tiff", ".hdr"}


@lru_cache(maxsize=1)
def _source_digest() -> str:
    """SHA-256 of the source a reference is computed by: every module of the package but
    the GL frame pass and the service (gl/, api/, web/, jobs/, farm/), whose changes
    cannot change a reference. Loading, posing, the scene and the frame step can."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        rel = p.relative_to(root)
        if rel.parts[0] in _NOT_THE_REFERENCE:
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
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cached(parts: tuple, compute: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """compute(), or what an earlier compute() with the same `parts` (strings and numbers
    naming everything the result depends on besides the source) stored."""
    folder = os.environ.get(ENV)
    if not folder:
        return compute()
    key = hashlib.sha256(repr((parts, _source_digest())).encode()).hexdigest()
    path = Path(folder) / f"{key}.npz"
    if path.is_file():
        try:
            with np.load(path) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError):  # a damaged entry is computed again
            pass
    result = compute()
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, Any] = dict(result)  # (savez's stubs read ** as its allow_pickle too)
    with replacing(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)
    return result

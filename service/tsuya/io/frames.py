"""A frame's files: the pixels read back for one frame, the EXR channel layout of the AOVs,
and the writer that encodes them (the batch's writer thread, and the bench's floor, which
writes exactly as the batch does).

Channels: `beauty` is R, G, B, A; a colour AOV `<aov>.R` ... `.A`; the normals `N.X`,
`N.Y`, `N.Z` (and `Nb`); depth `Z`; a layer AOV (`<layer>.u`, `.v`, `.mask`) is one channel
of its own name. Colour channels are half floats, data channels (`is_data`) 32-bit floats.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Iterable
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .images import write_exr, write_png

DATA_AOVS = ("N", "Nb", "Z")
CHANNELS = {
    "beauty": ["R", "G", "B", "A"],
    "diffuse": ["diffuse.R", "diffuse.G", "diffuse.B", "diffuse.A"],
    "highlight": ["highlight.R", "highlight.G", "highlight.B", "highlight.A"],
    "N": ["N.X", "N.Y", "N.Z"],
    "Nb": ["Nb.X", "Nb.Y", "Nb.Z"],
    "Z": ["Z"],
}


def is_data(name: str) -> bool:
    """A data target or AOV (float, one sample per pixel, never averaged): the normals,
    depth, a packed lookup target (`lookupK`) and a layer AOV (`<layer>.u`)."""
    return name in DATA_AOVS or name.startswith("lookup") or "." in name


@dataclass
class FrameArrays:
    """Preallocated readback arrays for one frame (row 0 = image top): exr, AOV name ->
    (H, W, C) float16 or float32; png (H, W, 4) uint8 or float32 (16-bit PNG), or None."""

    exr: dict[str, np.ndarray] = field(default_factory=dict)
    png: np.ndarray | None = None


def exr_pixels(
    arrays: FrameArrays, names: Iterable[str]
) -> tuple[np.ndarray, list[str], list[str]]:
    """(H, W, C) pixels, channel names and formats of an EXR frame of the AOVs `names`."""
    chans: list[str] = []
    fmts: list[str] = []
    parts = []
    for n in names:
        a = arrays.exr[n]
        names_n = CHANNELS.get(n, [n])
        k = len(names_n)
        parts.append(a[..., :k])
        chans += names_n
        fmts += ["float" if is_data(n) else "half"] * k
    dt = np.float16 if all(f == "half" for f in fmts) else np.float32
    if len(parts) == 1 and parts[0].dtype == dt and parts[0].flags.c_contiguous:
        return parts[0], chans, fmts  # beauty alone: the readback array itself, no copy
    return np.concatenate([p.astype(dt, copy=False) for p in parts], axis=2), chans, fmts


def pixel_hash(px: np.ndarray) -> str:
    """SHA-256 of the pixels' bytes in C order, hashed in place (no copy)."""
    # ndarray is a buffer; numpy's stub does not say so to Python 3.10's typeshed
    buf = memoryview(np.ascontiguousarray(px))  # type: ignore[arg-type]
    return hashlib.sha256(buf.cast("B")).hexdigest()


def write_frame(
    arrays: FrameArrays,
    names: Iterable[str],
    base: Path,
    meta: dict,
    want_exr: bool,
    compression: str,
    png_pool: Executor,
) -> dict:
    """Write one frame as `base`.exr (the AOVs `names`, EXR `compression`) and `base`.png
    (when `arrays.png` is there), atomically, with the attributes `meta` (the PNG without
    `tsuya:job`). Returns {"files": {"exr", "png"}, "pixel_sha256": {...}, "encode_ms"}.

    The PNG is encoded in `png_pool` while this thread writes the EXR: the two encoders
    are independent, and the frame is done when both are."""
    t0 = time.perf_counter()
    files, hashes = {}, {}

    def png_part(png: np.ndarray) -> tuple[str, str]:
        if png.dtype != np.uint8:
            png = np.round(np.clip(png, 0.0, 1.0) * 65535.0).astype(np.uint16)
        p = base.parent / (base.name + ".png")
        write_png(p, png, {k: v for k, v in meta.items() if k != "tsuya:job"})
        return p.name, pixel_hash(png)

    png_job = png_pool.submit(png_part, arrays.png) if arrays.png is not None else None
    try:
        if want_exr:
            px, chans, fmts = exr_pixels(arrays, names)
            p = base.parent / (base.name + ".exr")
            # An empty DateTime keeps OpenImageIO from stamping the write time (capDate): a
            # rerun of a frame rewrites the same bytes.
            write_exr(p, px, chans, fmts, {**meta, "DateTime": ""}, compression=compression)
            files["exr"], hashes["exr"] = p.name, pixel_hash(px)
    finally:
        if png_job is not None:  # never left running, even when the EXR failed
            files["png"], hashes["png"] = png_job.result()
    return {
        "files": files,
        "pixel_sha256": hashes,
        "encode_ms": round((time.perf_counter() - t0) * 1e3, 3),
    }

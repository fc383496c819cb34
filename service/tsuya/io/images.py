"""Image I/O through OpenImageIO.

Reading (``read_image``) always yields (H, W, 4) float32 in *linear* colour with
*premultiplied* alpha, row 0 being the top row of the file:

* integer files (8/16-bit PNG, JPEG, TIFF) are sRGB-encoded unless told
  otherwise and are decoded with the exact piecewise sRGB curve (in float64);
* float files (EXR, Radiance HDR, float TIFF) are linear;
* PNG/TIFF are opened with ``oiio:UnassociatedAlpha=1`` so OpenImageIO does not
  premultiply the *encoded* values on read; we decode first and premultiply in
  linear. EXR is premultiplied by convention and is kept as is.

Writing (``write_exr``, ``write_png``) is atomic, through ``io.atomic`` (a hidden
temporary file in the target folder, fsync, rename; the umask's normal mode). On
failure the temporary file is removed and the target is left untouched.

``read_pixels_raw`` reads any image as stored (for tests and comparisons).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from functools import cache
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from tsuya.constants import HALF_MAX
from tsuya.errors import ImageError, RenderError
from tsuya.io import atomic
from tsuya.io.color import srgb_decode

__all__ = [
    "HALF_MAX",
    "read_image",
    "read_pixels_raw",
    "write_exr",
    "write_png",
]


# PNG writer settings: zlib level 1 and the fixed "Up" filter (libpng
# PNG_FILTER_UP = 0x20; OIIO passes "png:filter" straight to png_set_filter).
# OIIO's defaults are level 6 and PNG_NO_FILTERS (0).
_PNG_COMPRESSION_LEVEL = 1
_PNG_FILTER_UP = 0x20

_INT_TYPES = {"uint8": 255.0, "uint16": 65535.0}
_FLOAT_BASETYPES = {"half", "float", "double"}


@cache
def _lut(basetype: str, srgb: bool) -> np.ndarray:
    """float32 value of every code of an integer type: normalized, or sRGB-decoded."""
    x = np.arange(int(_INT_TYPES[basetype]) + 1, dtype=np.float64) / _INT_TYPES[basetype]
    return (srgb_decode(x) if srgb else x).astype(np.float32)


# ---------------------------------------------------------------------- reading


def _oiio_error(obj=None) -> str:
    msg = ""
    if obj is not None:
        try:
            msg = obj.geterror()
        except Exception:
            msg = ""
    if not msg:
        msg = oiio.geterror()
    msg = " ".join(str(msg).split())
    return msg or "unknown OpenImageIO error"


def _unassoc_config() -> oiio.ImageSpec:
    cfg = oiio.ImageSpec()
    cfg.attribute("oiio:UnassociatedAlpha", 1)
    return cfg


def _open_input(path: Path, field: str) -> oiio.ImageInput:
    if not path.exists():
        raise ImageError(field, f"file not found: {path}")
    if not path.is_file():
        raise ImageError(field, f"not a regular file: {path}")
    if not os.access(path, os.R_OK):
        raise ImageError(field, f"file is not readable: {path}")
    inp = oiio.ImageInput.open(str(path), _unassoc_config())
    if inp is None:
        raise ImageError(field, f"cannot read image {path}: {_oiio_error()}")
    return inp


def _channel_formats(spec: oiio.ImageSpec) -> list[str]:
    fmts = list(spec.channelformats) if len(spec.channelformats) else []
    if fmts:
        return [str(f) for f in fmts]
    return [str(spec.format)] * spec.nchannels


def _read_pixels(inp: oiio.ImageInput, spec: oiio.ImageSpec, fmt, path: Path, field: str):
    pixels = inp.read_image(0, 0, 0, spec.nchannels, fmt)
    if pixels is None:
        raise ImageError(field, f"cannot decode pixels of {path}: {_oiio_error(inp)}")
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    if pixels.ndim == 4:  # volume images: depth 1 only
        pixels = pixels[0]
    expected = (spec.height, spec.width, spec.nchannels)
    if pixels.shape != expected:
        raise ImageError(field, f"unexpected pixel layout {pixels.shape} in {path}")
    return pixels


def _find_channel(names: list[str], wanted: str) -> int | None:
    for i, n in enumerate(names):
        if n == wanted:
            return i
    for i, n in enumerate(names):
        if n.lower() == wanted.lower():
            return i
    return None


def read_image(
    path, *, field: str, max_pixels: int = 8192 * 8192, colorspace: str = "auto"
) -> np.ndarray:
    """Read an image file as (H, W, 4) float32, linear colour, premultiplied alpha.

    Row 0 is the top row of the file. `colorspace`: "auto" (integer formats are
    sRGB, float formats linear), "srgb" or "linear". Grey becomes RGB, missing
    alpha becomes 1, >4 channels are picked by name (R, G, B, A). The size is
    checked against `max_pixels` from the header before any pixel is decoded.
    Every failure raises ImageError(field, reason).
    """
    if colorspace not in ("auto", "srgb", "linear"):
        raise ImageError(
            field, f"unknown colorspace {colorspace!r}; use 'auto', 'srgb' or 'linear'"
        )
    path = Path(path)
    inp = _open_input(path, field)
    try:
        spec = inp.spec()
        w, h, nch = int(spec.width), int(spec.height), int(spec.nchannels)
        if w <= 0 or h <= 0 or nch <= 0:
            raise ImageError(field, f"image {path} has zero size ({w}x{h}, {nch} channels)")
        if w * h > max_pixels:
            raise ImageError(
                field,
                f"image {path.name} is {w}x{h} = {w * h} pixels, over the limit of {max_pixels} pixels",
            )
        if int(spec.depth) > 1:
            raise ImageError(field, f"volume images are not supported ({path})")

        basetype = str(spec.format)
        is_int = basetype in _INT_TYPES
        is_float = basetype in _FLOAT_BASETYPES
        # integer files stay codes (one byte or two a value) until each channel is
        # looked up straight into the output: an 8192² RGBA8 texture touches 1.3 GB, not 3.5
        raw = data = None
        if is_int:
            raw = _read_pixels(inp, spec, oiio.UNKNOWN, path, field)
            if str(raw.dtype) != basetype:  # defensive: fall back to normalized float
                raw = None
        if raw is None:
            data = _read_pixels(inp, spec, "float", path, field).astype(np.float32, copy=False)
        file_unassociated = bool(spec.get_int_attribute("oiio:UnassociatedAlpha", 0))
        fmt_name = inp.format_name()
        names = list(spec.channelnames)
        alpha_index = int(spec.alpha_channel)
    finally:
        inp.close()

    if data is not None and not np.all(np.isfinite(data)):
        bad = int(np.count_nonzero(~np.isfinite(data)))
        raise ImageError(field, f"image {path.name} has {bad} non-finite (NaN/Inf) values")

    # ---- channels -> RGBA (indices into the file's channels)
    if nch == 1:
        rgb_i, a_i = [0, 0, 0], None
    elif nch == 2:
        a_i = alpha_index if alpha_index in (0, 1) else 1
        rgb_i = [1 - a_i] * 3
    elif nch == 3:
        rgb_i, a_i = [0, 1, 2], None
    else:
        found = [_find_channel(names, c) for c in ("R", "G", "B")]
        rgb_i = [i for i in found if i is not None]
        if len(rgb_i) < 3:
            rgb_i = [0, 1, 2]
        a_i = _find_channel(names, "A")
        if a_i is None and 0 <= alpha_index < nch:
            a_i = alpha_index
        if a_i is None and nch == 4:
            a_i = 3

    # ---- colour
    if colorspace == "auto":
        srgb = is_int or not is_float
    else:
        srgb = colorspace == "srgb"

    def channel(i: int, decode: bool) -> np.ndarray:
        """File channel i as float32 (H, W), sRGB-decoded where `decode`. Integer codes
        decode through an exact lookup table (float64 curve, one entry per code): the
        same numbers as srgb_decode, without its cost."""
        if raw is not None:
            return _lut(basetype, decode)[raw[:, :, i]]
        assert data is not None
        v = data[:, :, i]
        return srgb_decode(v).astype(np.float32, copy=False) if decode else v

    out = np.empty((h, w, 4), np.float32)
    out[:, :, 3] = 1.0 if a_i is None else channel(a_i, False)
    # Unassociated files (PNG always, TIFF when flagged) were read as stored;
    # others (EXR, associated TIFF) are premultiplied in their own encoding.
    unassociated = file_unassociated or fmt_name == "png"
    if a_i is not None and not unassociated and srgb:
        # premultiplied in encoded space: unpremultiply, decode, premultiply in linear
        alpha = out[:, :, 3]
        safe = np.where(alpha > 0, alpha, 1.0)
        for k, i in enumerate(rgb_i):
            out[:, :, k] = srgb_decode(channel(i, False).astype(np.float64) / safe) * alpha
        return out
    for k, i in enumerate(rgb_i):
        out[:, :, k] = channel(i, srgb)
    if a_i is not None and unassociated:
        out[:, :, :3] *= out[:, :, 3:4]
    return out


def read_pixels_raw(path) -> tuple[np.ndarray, dict]:
    """Read any image as stored: (H, W, C) float32 plus a description dict.

    No colour conversion and no alpha association (integer data are normalized
    to 0..1 by OpenImageIO). The dict holds "channels" (names), "formats" (one
    type name per channel), "attributes" (every header attribute, name -> value),
    "width", "height" and "format_name". Raises ImageError("image", ...) on failure.
    """
    path = Path(path)
    inp = _open_input(path, "image")
    try:
        spec = inp.spec()
        pixels = _read_pixels(inp, spec, "float", path, "image").astype(np.float32, copy=False)
        info = {
            "channels": list(spec.channelnames),
            "formats": _channel_formats(spec),
            "attributes": {p.name: p.value for p in spec.extra_attribs},
            "width": int(spec.width),
            "height": int(spec.height),
            "format_name": inp.format_name(),
        }
    finally:
        inp.close()
    return pixels, info


# ---------------------------------------------------------------------- writing


def _atomic_write(target: Path, field: str, write: Callable[[str], None]) -> None:
    """`write(tmp)` writes the image; `io.atomic` renames it over `target`."""
    target = Path(target)
    if not target.parent.is_dir():
        raise RenderError(field, f"output folder does not exist: {target.parent}")
    with atomic.replacing(target) as tmp:
        write(str(tmp))


def _apply_metadata(spec: oiio.ImageSpec, metadata: dict | None, field: str, *, strings_only: bool):
    for key, value in (metadata or {}).items():
        if not isinstance(key, str) or not key:
            raise RenderError(field, f"metadata key must be a non-empty string, got {key!r}")
        if isinstance(value, bool):
            value = int(value)
        if isinstance(value, np.generic):
            value = value.item()
        if not isinstance(value, (str, int, float)):
            raise RenderError(
                field, f"metadata {key!r} must be str, int or float, got {type(value).__name__}"
            )
        if strings_only:
            value = str(value)
        elif isinstance(value, float) and not np.isfinite(value):
            raise RenderError(field, f"metadata {key!r} is not finite")
        spec.attribute(key, value)


def _write_with(path: str, spec: oiio.ImageSpec, pixels: np.ndarray, field: str) -> None:
    out = oiio.ImageOutput.create(path)
    if out is None:
        raise RenderError(field, f"no image writer for {path}: {_oiio_error()}")
    ok = out.open(path, spec)
    if not ok:
        raise RenderError(field, f"cannot open {path} for writing: {_oiio_error(out)}")
    ok = out.write_image(pixels)
    err = "" if ok else _oiio_error(out)
    closed = out.close()
    if not ok:
        raise RenderError(field, f"writing {path} failed: {err}")
    if not closed:
        raise RenderError(field, f"closing {path} failed: {_oiio_error(out)}")


def _check_hwc(pixels, field: str) -> np.ndarray:
    arr = np.asarray(pixels)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[0] < 1 or arr.shape[1] < 1 or arr.shape[2] < 1:
        raise RenderError(field, f"pixels must be an (H, W, C) array, got shape {arr.shape}")
    return arr


def write_exr(
    path,
    pixels: np.ndarray,
    channel_names: list[str],
    channel_formats: list[str],
    metadata: dict[str, str | int | float] | None = None,
    compression: str = "zip",
    *,
    field: str = "output",
) -> None:
    """Write (H, W, C) `pixels` as an OpenEXR file, atomically.

    `channel_names` and `channel_formats` ('half' | 'float') have one entry per
    channel. Half channels are clamped to +-65504 (never Inf); NaN anywhere, or
    Inf in a float channel, raises RenderError(field, ...). `metadata` values
    (str/int/float) become header attributes under the caller's names.
    """
    arr = _check_hwc(pixels, field)
    h, w, c = arr.shape
    names = [str(n) for n in channel_names]
    fmts = [str(f).lower() for f in channel_formats]
    if len(names) != c or len(fmts) != c:
        raise RenderError(
            field,
            f"{c} channels but {len(names)} channel names and {len(fmts)} formats",
        )
    if len(set(names)) != c or any(not n for n in names):
        raise RenderError(field, f"channel names must be unique and non-empty: {names}")
    bad = [f for f in fmts if f not in ("half", "float")]
    if bad:
        raise RenderError(field, f"channel formats must be 'half' or 'float', got {bad}")
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise RenderError(field, f"pixels must be real numbers, got dtype {arr.dtype}")

    half = np.array([f == "half" for f in fmts])
    if arr.dtype == np.float16:
        # The renderer's own frames: check NaN/Inf on the bit patterns (exponent all
        # ones), much cheaper than float16 arithmetic; clamp only if Inf is present.
        bits = arr.view(np.uint16)
        special = (bits & 0x7C00) == 0x7C00
        if special.any():
            nan = int(np.count_nonzero(special & ((bits & 0x03FF) != 0)))
            if nan:
                raise RenderError(
                    field, f"pixels contain {nan} NaN values; refusing to write {Path(path).name}"
                )
            arr = np.clip(arr, -HALF_MAX, HALF_MAX)
    elif np.issubdtype(arr.dtype, np.floating) and np.isnan(arr).any():
        raise RenderError(
            field,
            f"pixels contain {int(np.isnan(arr).sum())} NaN values; refusing to write {Path(path).name}",
        )

    if half.all():
        data = (
            arr if arr.dtype == np.float16 else np.clip(arr, -HALF_MAX, HALF_MAX).astype(np.float16)
        )
        spec = oiio.ImageSpec(w, h, c, "half")
    else:
        data = np.array(arr, dtype=np.float32, copy=True)
        if not np.isfinite(data[:, :, ~half]).all():
            raise RenderError(field, "pixels contain Inf values in float channels")
        spec = oiio.ImageSpec(w, h, c, "float")
        if half.any():  # mixed: per-channel formats, half channels clamped first
            data[:, :, half] = np.clip(data[:, :, half], -HALF_MAX, HALF_MAX)
            spec.channelformats = tuple(oiio.TypeDesc(f) for f in fmts)
    data = np.ascontiguousarray(data)
    spec.channelnames = tuple(names)
    spec.alpha_channel = names.index("A") if "A" in names else -1
    spec.attribute("compression", str(compression))
    _apply_metadata(spec, metadata, field, strings_only=False)

    _atomic_write(Path(path), field, lambda tmp: _write_with(tmp, spec, data, field))


def write_png(
    path, pixels: np.ndarray, metadata: dict | None = None, *, field: str = "output"
) -> None:
    """Write (H, W, C) uint8 or uint16 `pixels` (C = 1..4) as PNG, atomically.

    8 or 16 bit by dtype; values are written exactly as given (alpha is straight,
    OIIO does not un-premultiply). zlib level 1 with the fixed Up filter.
    `metadata` values are stored as PNG text chunks (as strings).
    """
    arr = _check_hwc(pixels, field)
    h, w, c = arr.shape
    if arr.dtype not in (np.uint8, np.uint16):
        raise RenderError(field, f"PNG pixels must be uint8 or uint16, got {arr.dtype}")
    if c > 4:
        raise RenderError(field, f"PNG takes 1 to 4 channels, got {c}")
    fmt = "uint8" if arr.dtype == np.uint8 else "uint16"
    spec = oiio.ImageSpec(w, h, c, fmt)
    names = {1: ("Y",), 2: ("Y", "A"), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}[c]
    spec.channelnames = names
    spec.alpha_channel = names.index("A") if "A" in names else -1
    spec.attribute("oiio:UnassociatedAlpha", 1)  # data are straight alpha: no deassociation
    spec.attribute("png:compressionLevel", _PNG_COMPRESSION_LEVEL)
    spec.attribute("png:filter", _PNG_FILTER_UP)
    _apply_metadata(spec, metadata, field, strings_only=True)
    data = np.ascontiguousarray(arr)
    _atomic_write(Path(path), field, lambda tmp: _write_with(tmp, spec, data, field))

"""sRGB transfer functions, exact (IEC 61966-2-1), and 8-bit lookup tables.

Linear colour everywhere else in Tsuya: images are decoded on reading, PNG output is
encoded on writing (the shaders do the same in shaders/color.glsl).
"""

from __future__ import annotations

from functools import cache

import numpy as np


def _as_float(x) -> np.ndarray:
    arr = np.asarray(x)
    if np.issubdtype(arr.dtype, np.floating):
        return arr
    return arr.astype(np.float64)


def srgb_decode(x) -> np.ndarray:
    """sRGB-encoded -> linear, exact piecewise curve.

    Computed in float64; the result has the input's float dtype (float64 for integer or
    other inputs). Values <= 0.04045 (negatives included) use the linear segment
    x / 12.92. Any shape.
    """
    arr = _as_float(x)
    v = arr.astype(np.float64, copy=False)
    lin = np.where(v <= 0.04045, v / 12.92, np.power((np.maximum(v, 0.04045) + 0.055) / 1.055, 2.4))
    return lin.astype(arr.dtype, copy=False)


def srgb_encode(x) -> np.ndarray:
    """Linear -> sRGB-encoded, exact piecewise curve.

    Computed in float64; the result has the input's float dtype (float64 for integer or
    other inputs). Values <= 0.0031308 use 12.92 x. Any shape.
    """
    arr = _as_float(x)
    v = arr.astype(np.float64, copy=False)
    enc = np.where(
        v <= 0.0031308, v * 12.92, 1.055 * np.power(np.maximum(v, 0.0031308), 1.0 / 2.4) - 0.055
    )
    return enc.astype(arr.dtype, copy=False)


@cache
def decode_lut(levels: int) -> np.ndarray:
    """(levels,) float32: the linear value of every code of an integer sRGB channel with
    `levels` codes (256 for 8 bit, 65536 for 16 bit)."""
    return srgb_decode(np.arange(levels, dtype=np.float64) / (levels - 1)).astype(np.float32)


def to_srgb8(rgb) -> np.ndarray:
    """Linear (..., C) float -> sRGB-encoded uint8, clipped to [0, 1] first."""
    return np.round(srgb_encode(np.clip(np.asarray(rgb, np.float64), 0.0, 1.0)) * 255.0).astype(
        np.uint8
    )

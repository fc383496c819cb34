"""Images to GL textures: half float, rows flipped once on upload, mipmapped.

Images arrive as (H, W, C) float32 linear arrays with row 0 at the top (io.images);
GL's row 0 is the bottom, so rows are flipped here and nowhere else. Values beyond the
half-float range are clamped to +-65504 (never Inf).
"""

from __future__ import annotations

import moderngl
import numpy as np

from ..constants import HALF_MAX


def to_half(img: np.ndarray) -> np.ndarray:
    """float16 copy, clamped to the half range, rows flipped for GL: one pass, the clip
    written straight into the half array (rounded as astype rounds)."""
    out = np.empty(img.shape, np.float16)
    np.clip(img[::-1], -HALF_MAX, HALF_MAX, out=out)
    return out


def upload(
    ctx: moderngl.Context, img: np.ndarray, repeat_x: bool = False, mipmaps: bool = True
) -> moderngl.Texture:
    """A half-float texture of img (H, W, C), C in 1..4."""
    h, w, c = img.shape
    tex = ctx.texture((w, h), c, to_half(img), dtype="f2")  # the array is the buffer
    tex.repeat_x = repeat_x
    tex.repeat_y = False
    if mipmaps:
        tex.build_mipmaps()
        tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
    else:
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
    return tex


def upload_highlight(ctx: moderngl.Context, img: np.ndarray) -> moderngl.Texture:
    """The highlight texture H, mipmapped and clamped to its edge texels: METHOD.md makes H
    clamped bilinear inside [0, 1]^2 and transparent outside, and shaders/latlong.glsl
    applies the outside (as the footprint's coverage of each pixel)."""
    return upload(ctx, img)


def constant(ctx: moderngl.Context, rgba) -> moderngl.Texture:
    """A 1x1 texture of a constant colour (stands in for an absent image)."""
    tex = ctx.texture((1, 1), 4, np.asarray(rgba, dtype=np.float16).tobytes(), dtype="f2")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    return tex

"""A material's shading in float64: base colour, alpha, and the cel diffuse per material.

The frame pass (shaders/shade.frag, shaders/cel.glsl) and the reference
(method/reference.py) evaluate the same terms, from the same `MaterialShade`:

- base = factor.rgb * texture(uv).rgb (when `use_texture`) * vertex colour (when
  `use_vertex`); alpha = factor.a * texture(uv).a * vertex alpha (the same terms).
- MASK: the fragment is cut where alpha < cutoff (glTF 2.0 "Alpha Coverage").
- cel: t = dot(N, L); s = cel.weight(t) (smoothstep of the job's cel, or MToon's linear
  ramp); diffuse = shade_term + (lit * base - shade_term) * s, with
  shade_term = shade * base ("base", the job's cel: today's `mix(shade, lit, s) * base`),
  shade alone ("flat": MToon without a shade texture) or shade * shade_texture(uv)
  ("texture").
- unlit (KHR_materials_unlit): lit = shade = 1 and the base as it is.

Textures are sampled as GL does at magnification: bilinear between texel centres (or
nearest), with the sampler's wrap, v = 0 at the bottom row (OpenGL UVs) and row 0 of the
pixel array at the top of the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frame import Cel


@dataclass
class Texture:
    """pixels (H, W, 4) float (linear, straight alpha, row 0 = top); wrap (s, t) in
    "repeat" | "clamp" | "mirror"; nearest: nearest-texel lookup instead of bilinear."""

    pixels: np.ndarray
    wrap: tuple[str, str] = ("repeat", "repeat")
    nearest: bool = False
    mipmaps: bool = True  # the frame pass minifies through mipmaps (the reference never)


@dataclass
class Outline:
    """An inverted-hull outline (method/outline.py): mode "world" | "screen"; rule "0.x"
    (UniVRM's clip-space offset) or "1.0" (three-vrm's); width (see io/mtoon.py);
    color (3,) linear; lighting_mix; max_distance (0.x _OutlineScaledMaxDistance)."""

    mode: str
    rule: str
    width: float
    color: tuple[float, float, float]
    lighting_mix: float = 0.0
    max_distance: float = 1e30


@dataclass
class MaterialShade:
    """Everything the shading of one material depends on (see the module docstring)."""

    cel: Cel
    factor: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    use_texture: bool = False
    use_vertex: bool = False
    texture: Texture | None = None
    shade_from: str = "base"  # "base" | "flat" | "texture"
    shade_texture: Texture | None = None
    alpha_mode: str = "OPAQUE"
    alpha_cutoff: float = 0.5
    double_sided: bool = True
    outline: Outline | None = None
    z_write: bool = False  # BLEND: writes depth (MToon transparentWithZWrite)
    render_order: int = 0  # BLEND: drawn in ascending order, then back to front


def _wrap(x: np.ndarray, n: int, mode: str) -> np.ndarray:
    # MIRRORED_REPEAT is sampled as REPEAT, as the frame pass does (moderngl has no mirror)
    out: np.ndarray = np.clip(x, 0, n - 1) if mode == "clamp" else np.mod(x, n)
    return out


def sample(tex: Texture, uv: np.ndarray) -> np.ndarray:
    """(k, 4) float64 texture values at (k, 2) OpenGL UVs (see the module docstring)."""
    px = np.asarray(tex.pixels, dtype=np.float64)
    h, w = px.shape[:2]
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    x = uv[:, 0] * w - 0.5
    y = (1.0 - uv[:, 1]) * h - 0.5  # row coordinate, 0 = top row's centre
    if tex.nearest:
        xi = _wrap(np.floor(x + 0.5).astype(np.int64), w, tex.wrap[0])
        yi = _wrap(np.floor(y + 0.5).astype(np.int64), h, tex.wrap[1])
        texels: np.ndarray = px[yi, xi]
        return texels
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    xa, xb = _wrap(x0, w, tex.wrap[0]), _wrap(x0 + 1, w, tex.wrap[0])
    ya, yb = _wrap(y0, h, tex.wrap[1]), _wrap(y0 + 1, h, tex.wrap[1])
    top = px[ya, xa] * (1.0 - fx) + px[ya, xb] * fx
    bot = px[yb, xa] * (1.0 - fx) + px[yb, xb] * fx
    out: np.ndarray = top * (1.0 - fy) + bot * fy
    return out


def base_and_alpha(
    mat: MaterialShade, uv: np.ndarray | None, vcol: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """((k, 3) base colour, (k,) alpha) of k samples of one material."""
    k = len(uv) if uv is not None else (len(vcol) if vcol is not None else 1)
    f = np.asarray(mat.factor, dtype=np.float64)
    base = np.broadcast_to(f[:3], (k, 3)).copy()
    alpha = np.full(k, f[3])
    if (
        mat.texture is not None
        and uv is not None
        and (mat.use_texture or mat.alpha_mode != "OPAQUE")
    ):
        t = sample(mat.texture, uv)
        if mat.use_texture:
            base *= t[:, :3]
        alpha *= t[:, 3]
    if mat.use_vertex and vcol is not None:
        v = np.asarray(vcol, dtype=np.float64)
        base *= v[:, :3]
        alpha *= v[:, 3]
    return base, alpha


def diffuse(
    mat: MaterialShade, n_dot_l: np.ndarray, base: np.ndarray, uv: np.ndarray | None
) -> np.ndarray:
    """(k, 3) cel diffuse of k samples (see the module docstring)."""
    s = mat.cel.weight(n_dot_l)[:, None]
    lit = np.asarray(mat.cel.lit, dtype=np.float64) * base
    shade = np.broadcast_to(np.asarray(mat.cel.shade, dtype=np.float64), base.shape).copy()
    if mat.shade_from == "base":
        shade = shade * base
    elif mat.shade_from == "texture" and mat.shade_texture is not None and uv is not None:
        shade = shade * sample(mat.shade_texture, uv)[:, :3]
    out: np.ndarray = shade + (lit - shade) * s
    return out

"""How many boxes the direct lookup filters a frame's pixels through: the cost of
`env.mode: direct`, counted from a frame drawn once.

The direct lookup (shaders/latlong.glsl, env_eval) splits a pixel's footprint near the
highlight into boxes TAP_TEXELS texels of the highlight long along each of its edges, at
most MAX_ANISO in all, and near a pole first into POLE_SPLIT x POLE_SPLIT parts. On a
CPU rasteriser each box is two filtered texture reads: at small frames and sharp textures
they cost more than the frame's own shading (a 128 px sphere: 17 ms a frame at SSAA 2,
where a cube lookup at SSAA 4 takes 11). The count here is that of env_eval, read from
the lookup AOVs (u', v' and mask per layer) of a frame drawn without supersampling:
their differences to the neighbours are the pixel's footprint, a sample's at SSAA k is
that over k. What the pilot's cost order weighs (rendering.pilot, quality.choose.Cost).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..constants import MAX_ANISO, POLE_REACH, POLE_SPLIT, TAP_TEXELS


def lookup_aovs(layers: Sequence[str]) -> list[str]:
    """The EXR AOVs `direct_boxes` reads for layers named `layers`."""
    return [f"{n}.{c}" for n in layers for c in ("u", "v", "mask")]


def direct_boxes(
    arrays: dict[str, np.ndarray],
    layers: Sequence[str],
    rects: Sequence[tuple[float, float, float, float]],
    sizes: Sequence[tuple[int, int]],
    ssaas: Sequence[int],
    backgrounds: Sequence[tuple[int, int] | None] | None = None,
) -> dict[int, float]:
    """Per SSAA factor in `ssaas`: the boxes a shaded sample filters, summed over the
    layers and averaged over the frame's samples (a sample outside every mask: 0; inside
    a mask, far from the highlight: 1 for that layer). arrays: (H, W, C) by AOV name
    (`lookup_aovs`) of a frame drawn at SSAA 1; rects: each layer's (u, v, w, h) in that
    frame; sizes: each layer's highlight texture (width, height) in texels; backgrounds:
    each layer's background image (width, height) where it has one that shows (its
    texels split every footprint), else None."""
    total, frame_px = dict.fromkeys(ssaas, 0.0), 1
    bgs = list(backgrounds) if backgrounds is not None else [None] * len(layers)
    for name, rect, size, bg in zip(layers, rects, sizes, bgs):
        m = arrays[f"{name}.mask"][..., 0] > 0.0
        frame_px = m.size
        if not m.any():
            continue
        u, v = arrays[f"{name}.u"][..., 0], arrays[f"{name}.v"][..., 0]
        jx = _difference(u, v, m, axis=1)[:, m]  # (2, n): d(u', v') per pixel along x
        jy = _difference(u, v, m, axis=0)[:, m]
        for k in ssaas:
            total[k] += float(np.sum(_boxes(u[m], v[m], jx / k, jy / k, rect, size, bg)))
    return {k: t / float(frame_px) for k, t in total.items()}


def _difference(u: np.ndarray, v: np.ndarray, m: np.ndarray, axis: int) -> np.ndarray:
    """(2, H, W): (u', v') to the next pixel along `axis` inside the mask, or from the
    previous one where the next is outside (u' wrapped at the seam); 0 where neither is."""
    du, dv = np.diff(u, axis=axis), np.diff(v, axis=axis)
    du -= np.round(du)
    ok = m.take(range(1, m.shape[axis]), axis=axis) & m.take(range(m.shape[axis] - 1), axis=axis)
    pad_next = [(0, 1) if a == axis else (0, 0) for a in (0, 1)]
    pad_prev = [(1, 0) if a == axis else (0, 0) for a in (0, 1)]
    out = np.zeros((2, *u.shape))
    for k, d in enumerate((du, dv)):
        d = np.where(ok, d, 0.0)
        nxt, prev = np.pad(d, pad_next), np.pad(d, pad_prev)
        out[k] = np.where(np.pad(ok, pad_next), nxt, prev)
    return out


def _boxes(u, v, jx, jy, rect, size, bg) -> np.ndarray:
    """(n,) env_eval's boxes (times the pole parts) at lookups (u, v) with footprint edges
    jx, jy (2, n) in (u', v'), of a highlight `size` texels and a background image `bg`
    texels (None: none)."""
    ru, rv, w, h = rect
    # near a pole: the pixel's extent in direction space against its distance to the pole
    sin_p = np.sin(np.pi * v)
    ext = np.hypot(2 * np.pi * sin_p * jx[0], np.pi * jx[1]) + np.hypot(
        2 * np.pi * sin_p * jy[0], np.pi * jy[1]
    )
    pole = (sin_p < POLE_REACH * ext) & (np.abs(v - 0.5) > 0.25)
    parts = np.where(pole, POLE_SPLIT, 1.0)
    jx, jy = jx / parts, jy / parts
    reach_u, reach_v = np.abs(jx[0]) + np.abs(jy[0]), np.abs(jx[1]) + np.abs(jy[1])
    du = u - ru
    du -= np.round(du)
    near = ((w >= 1.0) | (np.abs(du) <= w / 2 + reach_u)) & (np.abs(v - rv) <= h / 2 + reach_v)
    scale = np.array([size[0] / w, size[1] / h])[:, None]
    nx = np.where(near, np.ceil(np.linalg.norm(jx * scale, axis=0) / TAP_TEXELS), 1.0)
    ny = np.where(near, np.ceil(np.linalg.norm(jy * scale, axis=0) / TAP_TEXELS), 1.0)
    if bg is not None:
        texels = np.array(bg, float)[:, None]
        nx = np.maximum(nx, np.ceil(np.linalg.norm(jx * texels, axis=0) / TAP_TEXELS))
        ny = np.maximum(ny, np.ceil(np.linalg.norm(jy * texels, axis=0) / TAP_TEXELS))
    side = np.floor(np.sqrt(MAX_ANISO))
    over = nx * ny > MAX_ANISO
    nx, ny = np.maximum(nx, 1.0), np.maximum(ny, 1.0)  # a footprint of no length: one
    cx = np.where(nx <= side, nx, np.where(ny <= side, np.floor(MAX_ANISO / ny), side))
    cy = np.where(nx <= side, np.floor(MAX_ANISO / nx), np.where(ny <= side, ny, side))
    nx = np.maximum(np.where(over, cx, nx), 1.0)
    ny = np.maximum(np.where(over, cy, ny), 1.0)
    return nx * ny * parts * parts

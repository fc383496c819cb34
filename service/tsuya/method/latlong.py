"""The lat-long environment: background B with the highlight H composited over it.

A direction d maps to `u' = 0.5 + atan2(d.x, d.z) / 2pi`, `v' = acos(d.y) / pi`
(v' = 0 straight up; (0.5, 0.5) faces +Z). Image coordinates have their origin at the
top-left of the image as stored (row 0 on top), texel centres at (i + 0.5) / W.
`Env(u', v') = H(s, t) over B(u', v')` with
`s = (u' - u - round(u' - u)) / w + 0.5`, `t = (v' - v) / h + 0.5`; H is clamped
bilinear inside [0, 1]^2 and transparent outside (so a footprint a whole turn wide,
w = 1, closes on itself with no seam); colours are linear and premultiplied. The GL
shaders in shaders/latlong.glsl mirror this module.

A shaped footprint (keys' rotation and opacity, `Environment.rotation`/`opacity`): the
offset from the centre is taken in the plane where a degree of u' and of v' have the same
length, `(x, y) = (2 du, dv)` with du wrapped as above, turned by -rotation into the
texture's frame (rotation counter-clockwise as the image is displayed, row 0 on top):
`xt = x cos r - y sin r`, `yt = x sin r + y cos r`, then `s = xt / 2w + 0.5`,
`t = yt / h + 0.5`; the highlight is multiplied by the opacity. Scale keys act on (w, h).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .vectors import FloatArray, IntArray, normalize


def to_latlong(d: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(u', v') of directions d (..., 3) (normalised here; a zero direction reads (0.5, 0.5))."""
    n = normalize(d)
    u = 0.5 + np.arctan2(n[..., 0], n[..., 2]) / (2.0 * np.pi)
    v = np.arccos(np.clip(n[..., 1], -1.0, 1.0)) / np.pi
    return u, v


def from_latlong(u: npt.ArrayLike, v: npt.ArrayLike) -> FloatArray:
    """Unit directions (..., 3) of lat-long coordinates (u', v')."""
    phi = (np.asarray(u, dtype=np.float64) - 0.5) * 2.0 * np.pi
    theta = np.asarray(v, dtype=np.float64) * np.pi
    st = np.sin(theta)
    return np.stack([st * np.sin(phi), np.cos(theta), st * np.cos(phi)], axis=-1)


def bilinear(img: npt.ArrayLike, s: npt.ArrayLike, t: npt.ArrayLike, wrap_s: bool) -> FloatArray:
    """Bilinear sample of img (H, W, C) at top-left-origin coordinates (s, t).

    wrap_s: repeat horizontally (a lat-long background); otherwise clamp to the edge
    column. Vertically the image clamps to its edge row (the background's poles, the
    highlight's top and bottom). Returns (..., C) float64.
    """
    im = np.asarray(img, dtype=np.float64)
    H, W = im.shape[:2]
    x = np.asarray(s, dtype=np.float64) * W - 0.5
    y = np.asarray(t, dtype=np.float64) * H - 0.5
    xf = np.floor(x)
    yf = np.floor(y)
    fx = (x - xf)[..., None]
    fy = (y - yf)[..., None]
    x0 = xf.astype(np.int64)
    y0 = yf.astype(np.int64)

    def fetch(ix: IntArray, iy: IntArray) -> FloatArray:
        ix = np.mod(ix, W) if wrap_s else np.clip(ix, 0, W - 1)
        texels: FloatArray = im[np.clip(iy, 0, H - 1), ix]
        return texels

    top = fetch(x0, y0) * (1 - fx) + fetch(x0 + 1, y0) * fx
    bottom = fetch(x0, y0 + 1) * (1 - fx) + fetch(x0 + 1, y0 + 1) * fx
    out: FloatArray = top * (1 - fy) + bottom * fy
    return out


def highlight(img: npt.ArrayLike, s: npt.ArrayLike, t: npt.ArrayLike) -> FloatArray:
    """H(s, t) of the highlight image (h, w, 4): clamped bilinear inside [0, 1]^2 (edges
    included), transparent outside. Returns (..., 4) float64."""
    sa = np.asarray(s, dtype=np.float64)
    ta = np.asarray(t, dtype=np.float64)
    inside = (sa >= 0.0) & (sa <= 1.0) & (ta >= 0.0) & (ta <= 1.0)
    return bilinear(img, sa, ta, wrap_s=False) * inside[..., None]


def over(a: FloatArray, b: FloatArray) -> FloatArray:
    """Premultiplied `a over b` on (..., 4) arrays."""
    return a + (1.0 - a[..., 3:4]) * b


@dataclass
class Environment:
    """One highlight layer's lat-long environment.

    highlight: (h, w, 4) linear premultiplied RGBA. footprint: (w, h) in lat-long
    units. position: (u, v), the highlight's centre. background: (H, W, 4) image or
    a (4,) constant colour, linear premultiplied.
    """

    highlight: np.ndarray
    footprint: tuple[float, float]
    position: tuple[float, float]
    background: np.ndarray
    rotation: float = 0.0  # degrees, counter-clockwise as displayed (see the module doc)
    opacity: float = 1.0

    def highlight_coords(self, up: FloatArray, vp: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(s, t) of the highlight texture at lat-long (u', v'), with the horizontal wrap."""
        u, v = self.position
        w, h = self.footprint
        du = up - u
        du = du - np.round(du)
        dv = vp - v
        if self.rotation != 0.0:
            r = np.radians(self.rotation)
            c, sn = np.cos(r), np.sin(r)
            x = 2.0 * du
            return (c * x - sn * dv) / (2.0 * w) + 0.5, (sn * x + c * dv) / h + 0.5
        s = du / w + 0.5
        t = dv / h + 0.5
        return s, t

    def at_latlong(self, up: npt.ArrayLike, vp: npt.ArrayLike) -> FloatArray:
        """Env(u', v'), (..., 4) float64."""
        ua = np.asarray(up, dtype=np.float64)
        va = np.asarray(vp, dtype=np.float64)
        s, t = self.highlight_coords(ua, va)
        hl = highlight(self.highlight, s, t)
        if self.opacity != 1.0:
            hl = hl * float(self.opacity)
        bg = np.asarray(self.background, dtype=np.float64)
        if bg.ndim == 1:
            bg = np.broadcast_to(bg, ua.shape + (4,))
        else:
            bg = bilinear(bg, ua, va, wrap_s=True)
        return over(hl, bg)

    def at(self, d: npt.ArrayLike) -> FloatArray:
        """Env(latlong(d)) for directions d (..., 3)."""
        return self.at_latlong(*to_latlong(d))

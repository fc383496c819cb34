"""The cel diffuse's share of the error model: its terminator, where the ramp from shade
to lit is narrower on screen than a pixel, aliases as a step does.

A material's lit weight s(t), t = dot(N, L), ramps over `softness` in t (method.frame.Cel):
on screen over softness / |grad t| pixels, the ramp width r. Where r is under a pixel, a
k x k supersampled pixel differs from the box the reference averages by up to
(lit - shade) / 2k; a ramp several pixels wide is resolved. `ramp_error` is that error
for a unit step in contrast: the 90th percentile, over the pixels a straight ramp of width
r touches (every orientation and offset), of |mean of the k x k points - the box's mean|.

The scene side (`cel_input`) is read from the mesh: per sampled frame, every face in
view that the ramp crosses gives r from the screen gradient of t over it (front faces,
two-sided ones flipped as the frame pass flips them, none steeper than the interior's
rim); per material the ramp width of its sharpest terminator long enough to hold the
p99.9's share of the frame's pixels. The predicted error is a_cel * contrast *
ramp_error(k, r), the worst over frames and materials (quality.model.Coefficients.a_cel,
fitted by `tsuya bench --fit-model` on the sphere with step and narrow ramps).

Base and shade textures are taken at 1 (their factors alone set the contrast).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from ..method.vectors import normalize

RAMPS = np.array([0.0, 0.125, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 32.0])
SHARE = 1e-3  # the p99.9's share of the frame: a terminator shorter than this is not seen
EDGE_ON = 1e-9  # a face whose screen area (px²) is below this has no screen gradient
_ORIENT = 2048  # orientations and offsets `ramp_error` draws
_QUAD = 96  # Gauss-Legendre nodes along a ramp for the box's mean


def _ramp(x: np.ndarray, r: float, kind: str) -> np.ndarray:
    """Lit weight across a ramp of width r centred at 0 (a step where r is 0)."""
    if r <= 0.0:
        return (x > 0.0).astype(np.float64)
    u = np.clip(x / r + 0.5, 0.0, 1.0)
    return u if kind == "linear" else u * u * (3.0 - 2.0 * u)


def _tail(x: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """P(fx c + fy s > x) for (fx, fy) uniform over the unit pixel centred at 0, c, s >= 0:
    one minus the CDF of the sum of two uniforms of widths c and s (a trapezoid)."""
    a = np.maximum(np.minimum(c, s), 1e-12)
    b = np.maximum(c, s)
    lo, m1 = -(a + b) / 2.0, -(b - a) / 2.0
    m2, hi = (b - a) / 2.0, (a + b) / 2.0
    cdf = np.where(
        x <= m1,
        np.square(np.clip(x - lo, 0.0, None)) / (2.0 * a * b),
        np.where(
            x <= m2,
            a / (2.0 * b) + (x - m1) / b,
            1.0 - np.square(np.clip(hi - x, 0.0, None)) / (2.0 * a * b),
        ),
    )
    return 1.0 - np.clip(cdf, 0.0, 1.0)


_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(_QUAD)
_U = 0.5 * (_NODES + 1.0)  # Gauss-Legendre on [0, 1]
_W = 0.5 * _WEIGHTS


@cache
def _boxes(kind: str):
    """The drawn orientations (cos, sin), offsets (per ramp width) and the box's mean of
    each, in closed form along the ramp (the box's mean of a lit weight s is the integral
    of s' times the tail above): what every k shares."""
    rng = np.random.default_rng(0)
    phi = rng.uniform(0.0, 0.5 * np.pi, _ORIENT)
    unit = rng.uniform(-1.0, 1.0, _ORIENT)
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    slope = np.ones_like(_U) if kind == "linear" else 6.0 * _U * (1.0 - _U)  # d lit / du
    offs, boxes = [], []
    for r in RAMPS:
        off = (unit * (0.5 * r + np.sqrt(0.5)))[:, None]  # every pixel the ramp touches
        offs.append(off)
        if r <= 0.0:
            boxes.append(_tail(off, c, s)[:, 0])
        else:
            tail = _tail(r * (_U[None] - 0.5) + off, c, s)
            boxes.append(tail @ (_W * slope))
    return c, s, offs, boxes


@cache
def _table(k: int, kind: str) -> np.ndarray:
    c, s, offs, boxes = _boxes(kind)
    g = (np.arange(k) + 0.5) / k - 0.5
    gx, gy = (a.ravel()[None] for a in np.meshgrid(g, g))
    out = []
    for r, off, box in zip(RAMPS, offs, boxes):
        pts = _ramp(gx * c + gy * s - off, r, kind).mean(axis=1)
        touched = (box > 1e-6) & (box < 1.0 - 1e-6)  # pixels the ramp really crosses
        out.append(np.percentile(np.abs(pts - box)[touched], 90) if touched.any() else 0.0)
    return np.minimum.accumulate(np.array(out))  # a wider ramp never errs more


def ramp_error(k: int, r, kind: str = "smooth") -> np.ndarray:
    """The error of k x k points per pixel on a unit-contrast ramp r pixels wide (arrays;
    infinite r: no terminator in view, 0)."""
    r = np.asarray(r, dtype=np.float64)
    e = np.interp(np.minimum(r, RAMPS[-1]), RAMPS, _table(int(k), kind))
    return np.where(np.isfinite(r), e, 0.0)


@dataclass(frozen=True)
class CelInput:
    """The cel terminators as the model sees them: per material its contrast (the largest
    channel of |lit - shade|, with the base factor), its ramp kind, and per sampled
    frame the ramp width in pixels of its sharpest terminator (inf: none in view)."""

    contrast: np.ndarray  # (M,)
    kinds: tuple[str, ...]  # (M,) "smooth" | "linear"
    widths: np.ndarray  # (F, M)


def contrast(shade) -> float:
    """A material's (method.material.MaterialShade) largest channel of |lit - shade|."""
    lit = np.asarray(shade.cel.lit, np.float64)
    dark = np.asarray(shade.cel.shade, np.float64)
    base = np.asarray(shade.factor[:3], np.float64)
    if shade.shade_from == "base":
        return float(np.max(np.abs(lit - dark) * base))
    return float(np.max(np.abs(lit * base - dark)))


def cel_input(
    positions,
    normals,
    faces,
    face_material,
    shading,
    cameras,
    lights,
    radius_px: float,
    closed: bool = False,
    visible: float = 1.0,
) -> CelInput | None:
    """The terminators of a mesh (positions, normals (V, 3), faces (m, 3), face_material
    (m,), shading: MaterialShade per material) seen by `cameras` (method.frame.Camera)
    with the light from `lights` (F, 3) world unit vectors; radius_px: the mesh's bounding
    radius in pixels (the interior stops 2 px inside its silhouette); closed: every piece
    closed and wound outward (its back faces are never seen); visible: the share of the
    diffuse no highlight layer's environment covers everywhere (an opaque background
    hides it). None where no material has any contrast. Faces hidden behind others are
    counted as seen."""
    con = np.array([contrast(s) for s in shading]) * float(np.clip(visible, 0.0, 1.0))
    if not (con > 0.0).any():
        return None
    p = np.asarray(positions, np.float64)
    n = np.asarray(normals, np.float64)
    n = normalize(n)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    mat = np.asarray(face_material, np.int64)
    lit = con[mat] > 0.0
    f, mat = f[lit], mat[lit]
    two_sided = np.array([s.double_sided for s in shading])[mat]
    thr = np.array([s.cel.threshold for s in shading])[mat]
    soft = np.array([0.0 if s.cel.is_step else s.cel.softness for s in shading])[mat]
    rim = max(1.0 - 2.0 / max(radius_px, 2.0), 0.0)
    cos_min = np.sqrt(1.0 - rim * rim)
    ng = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    ng = normalize(ng)
    centre = p[f].mean(axis=1)
    widths = np.full((len(cameras), len(shading)), np.inf)
    for i, (cam, light) in enumerate(zip(cameras, lights)):
        xy, to_cam = _screen(cam, p, centre)
        facing = np.sum(ng * to_cam, axis=1)
        sign = np.where(facing >= 0.0, 1.0, -1.0)
        seen = (sign > 0.0) | (two_sided & (not closed))
        seen &= np.abs(facing) >= cos_min  # steeper faces are the silhouette's pixels
        t = (n @ np.asarray(light, np.float64))[f] * sign[:, None]  # (m, 3), flipped
        a, b, c = (xy[f[:, j]] for j in range(3))
        e1, e2 = b - a, c - a
        det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        ok = seen & (np.abs(det) > EDGE_ON)
        d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
        safe = np.where(ok, det, 1.0)
        grad = np.hypot(d1 * e2[:, 1] - d2 * e1[:, 1], d2 * e1[:, 0] - d1 * e2[:, 0]) / np.abs(safe)
        lo, hi = t.min(axis=1), t.max(axis=1)
        crosses = ok & (lo <= thr + 0.5 * soft) & (hi >= thr - 0.5 * soft)
        area = 0.5 * np.abs(det)
        need = SHARE * area[seen].sum()  # pixels in view (overlaps counted)
        r = np.where(grad > 0.0, soft / np.maximum(grad, 1e-300), np.inf)  # (guarded: grad > 0)
        for m in np.unique(mat[crosses]):
            sel = crosses & (mat == m)
            order = np.argsort(r[sel])
            length = np.cumsum(np.sqrt(2.0 * area[sel][order]))  # the terminator through each
            at = np.searchsorted(length, need)
            if at < len(order):
                widths[i, m] = r[sel][order][at]
    kinds = tuple(s.cel.ramp for s in shading)
    return CelInput(con, kinds, widths)


def _screen(cam, p: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (V, 2) of the points p, and the unit vectors (m, 3) from the
    face centres toward the camera."""
    rot = cam.rot
    v = (p - cam.position) @ rot  # view space: camera at 0 looking down -z
    half = cam.height / 2.0
    if cam.projection == "perspective":
        k = half / np.tan(np.radians(cam.fov) / 2.0)
        xy = k * v[:, :2] / np.maximum(-v[:, 2:3], 1e-12)  # a point on the eye plane: far out
        to_cam = cam.position - centre
        to_cam = normalize(to_cam)
    else:
        xy = v[:, :2] * (half / (cam.ortho_height / 2.0))
        to_cam = np.broadcast_to(cam.view_vector, centre.shape)
    return xy, to_cam


def cel_error(d: CelInput | None, k: int, a_cel: float) -> tuple[float, int]:
    """The predicted p99.9 of the diffuse at SSAA k, and the sampled frame it is worst at
    (-1: no terminator in view)."""
    if d is None:
        return 0.0, -1
    e = np.zeros(d.widths.shape)
    for m, kind in enumerate(d.kinds):
        e[:, m] = a_cel * d.contrast[m] * ramp_error(k, d.widths[:, m], kind)
    if not (e > 0.0).any():
        return 0.0, -1
    f = int(np.argmax(e.max(axis=1)))
    return float(e[f].max()), f

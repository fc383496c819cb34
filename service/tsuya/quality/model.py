"""The error model: how far a highlight layer's pixels may stray from the float64
reference, for one choice of env mode, cube face size and supersampling.

It predicts the 99.9th percentile of |GL - reference| (linear premultiplied RGBA) over
the interior pixels the layer's highlight touches, as a bound:

    err = a0 + a1 * sampling + a2 * filtering

- sampling: the pixel is shaded at k x k points (SSAA k, or 1) where the reference
  averages its whole footprint: the texture's `point` detail (quality.sharpness) at the
  pixel's footprint sigma, in texels along s and t; in direct mode each point's lookup
  is itself split into boxes of about a texel, which count as more points;
- filtering: the lookup's own blur on top of the pixel's box: the cube's texels (face
  size S: 2 / S radians, times phi_cube for the texel's box and the bilinear tent), or in
  direct mode the mip level beyond the split (phi_mip); the texture's `blur` detail;
- and the border's step (a highlight whose edge texels are not transparent) where the
  cube blurs it (the direct lookup filters it exactly, up to COVER_REL).

The footprint sigma comes from the scene (quality.scene): the lookup turns by
kappa * (world units per pixel) radians per pixel where the surface faces the camera,
times 2 for `reflect`, and by 1 / cos(theta) more toward the silhouette along the
radial direction (theta: the normal's angle from the view axis, no more than the
interior pixels reach); in perspective the view ray turns too (reflect only). A
direction at polar angle theta' is stretched 1 / sin(theta') in u' (the poles), and
the footprint (w, h) turns radians into texels. Every frame's position (and, in world
space, camera) is looked at, over a grid of points across the footprint; the worst
point counts. The coefficients are fitted by `tsuya bench --fit-model`
(quality/model.json): the fit scales them until no fit point lies above its
prediction.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from ..method.latlong import from_latlong
from .sharpness import Detail, step_err

MODEL_FILE = Path(__file__).with_name("model.json")
COVER_REL = 0.02  # the direct lookup's coverage of a border step, off by this much of it
GRID = 9  # points across the footprint, each way
TERMS = ("total", "floor", "sampling", "cube", "mip", "border")


@dataclass(frozen=True)
class Coefficients:
    """a0: the floor (half floats, the mesh against the analytic surface); a1: the
    texture's detail to the error; phi_cube, phi_mip: blur widths of a cube texel and of
    a mip level, in units of their size."""

    a0: float
    a1: float
    phi_cube: float
    phi_mip: float
    fitted_on: str = ""

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("a0", "a1", "phi_cube", "phi_mip")}


@cache
def load(path: str | None = None) -> Coefficients:
    """The fitted coefficients (quality/model.json)."""
    data = json.loads(Path(path or MODEL_FILE).read_text())
    return Coefficients(**data["coefficients"], fitted_on=str(data.get("fitted_on", "")))


@dataclass(frozen=True)
class Settings:
    """What the model is asked about: env mode, cube face size (cube mode), SSAA factor
    per side (1: none; MSAA shades once per pixel, so it is 1 here)."""

    mode: str  # "cube" | "direct"
    face_size: int | None
    ssaa: int


@dataclass(frozen=True)
class LayerScene:
    """One highlight layer as the model sees it. positions: (F, 2) (u, v) per frame
    looked at; kappa: radians the lookup normal turns per world unit of surface."""

    name: str
    detail: Detail
    background: Detail | None
    footprint: tuple[float, float]
    intensity: float
    lookup: str  # "reflect" | "normal"
    space: str  # "view" | "world"
    kappa: float
    positions: np.ndarray


@dataclass(frozen=True)
class ViewScene:
    """The camera side. rotations: (F, 3, 3) camera-to-world per frame (matching the
    layers' positions); world_per_px: world units per pixel at the target; radius_px:
    the mesh's bounding radius in pixels; ray_per_px: radians the view ray turns per
    pixel (0 for orthographic); short: the short side in pixels."""

    rotations: np.ndarray
    world_per_px: float
    radius_px: float
    ray_per_px: float
    short: int


@dataclass(frozen=True)
class Prediction:
    """The predicted bound, its terms at the worst point, and where that point was."""

    error: float
    terms: dict
    frame: int

    @property
    def deciding(self) -> str:
        """The largest part: what would have to change for a smaller error (more
        supersampling, a larger cube or the direct lookup, anti-aliasing of the border)."""
        parts = {k: v for k, v in self.terms.items() if k != "total"}
        return max(parts, key=parts.get)


@dataclass(frozen=True)
class Footprints:
    """The pixel footprints the model reads, for every frame and point: frame index (n,),
    the footprint's extent along u' and v' in radians and sin of the polar angle (n,),
    for the highlight's points and (None without a background image) the background's."""

    frame: np.ndarray
    ext_u: np.ndarray
    ext_v: np.ndarray
    sin_p: np.ndarray
    background: Footprints | None = None


def footprints(layer: LayerScene, view: ViewScene) -> Footprints:
    """The layer's footprints over its frames (they do not depend on the settings)."""
    parts = []
    for dirs in (None, _SPHERE) if layer.background is not None else (None,):
        cols = [[], [], [], []]
        for f in range(len(layer.positions)):
            ext_u, ext_v, sin_p = _footprints(layer, view, f, dirs)
            for col, v in zip(cols, (np.full(ext_u.shape, f), ext_u, ext_v, sin_p)):
                col.append(v)
        parts.append(Footprints(*(np.concatenate(c) for c in cols)))
    return Footprints(
        parts[0].frame,
        parts[0].ext_u,
        parts[0].ext_v,
        parts[0].sin_p,
        parts[1] if len(parts) > 1 else None,
    )


def predict(
    layer: LayerScene, view: ViewScene, s: Settings, c: Coefficients, fp: Footprints | None = None
) -> Prediction:
    """The layer's predicted p99.9 error under settings s, at its worst frame and point
    (fp: its `footprints`, when already at hand)."""
    fp = fp or footprints(layer, view)
    n_frames = len(layer.positions)
    per_frame = np.full(n_frames, -np.inf)
    parts = []
    for det, size, f in (
        (layer.detail, layer.footprint, fp),
        (layer.background, (1.0, 1.0), fp.background),
    ):
        if det is None or f is None or f.frame.size == 0:
            parts.append(None)
            continue
        t = _terms(det, size, f.ext_u, f.ext_v, f.sin_p, s, c)
        best = np.full(n_frames, -1)  # each frame's worst point
        tot = t["total"]
        order = np.lexsort((tot, f.frame))  # by frame, then total: last of a frame is its worst
        last = np.r_[f.frame[order][1:] != f.frame[order][:-1], True]
        best[f.frame[order][last]] = order[last]
        parts.append((t, best))
        seen = best >= 0
        per_frame = np.where(
            seen, np.maximum(per_frame, 0.0) + np.where(seen, tot[best], 0.0), per_frame
        )
    if not np.isfinite(per_frame).any():
        return Prediction(0.0, dict.fromkeys(TERMS, 0.0), -1)
    frame = int(np.argmax(per_frame))
    terms = dict.fromkeys(TERMS, 0.0)
    terms["floor"] = c.a0
    for part, gain in zip(parts, (layer.intensity, 1.0)):  # the background has its own
        if part is None or part[1][frame] < 0:
            continue
        t, best = part
        for k, v in t.items():
            terms[k] += float(v[best[frame]]) * gain
    terms["total"] += c.a0
    return Prediction(terms["total"], terms, frame)


def _footprints(layer: LayerScene, view: ViewScene, f: int, dirs: np.ndarray | None = None):
    """At frame f, over a grid across the layer's footprint (or the directions `dirs`,
    (n, 3) in the layer's space): the pixel's lookup footprint along u' and v', in
    radians, and sin of the polar angle, for the points interior pixels can show.
    Returns (ext_u, ext_v, sin_polar) arrays, empty where none is visible."""
    if dirs is None:
        u, v = layer.positions[f]
        w, h = layer.footprint
        uu, vv = np.meshgrid(
            u + w * np.linspace(-0.5, 0.5, GRID),
            np.clip(v + h * np.linspace(-0.5, 0.5, GRID), 0, 1),
        )
        dirs = from_latlong(uu.ravel(), vv.ravel())
    rot = view.rotations[min(f, len(view.rotations) - 1)]
    d_view = dirs @ rot if layer.space == "world" else dirs  # (rot.T d)^T
    z = np.array([0.0, 0.0, 1.0])
    if layer.lookup == "reflect":
        n = d_view + z  # the normal that reflects the view ray (0, 0, -1) into d
        nl = np.linalg.norm(n, axis=-1)
        cos_t = np.where(nl > 1e-9, n[:, 2] / np.maximum(nl, 1e-9), 0.0)
    else:
        cos_t = d_view[:, 2]
    # interior pixels stop about two pixels inside the silhouette
    rim = max(1.0 - 2.0 / max(view.radius_px, 2.0), 0.0)
    cos_min = np.sqrt(1.0 - rim * rim)
    ok = cos_t >= cos_min
    if not ok.any():
        return np.zeros(0), np.zeros(0), np.zeros(0)
    d_view, cos_t, dirs = d_view[ok], cos_t[ok], dirs[ok]
    base = layer.kappa * view.world_per_px  # the normal's turn per pixel, facing the camera
    ray = view.ray_per_px if layer.lookup == "reflect" else 0.0
    k = 2.0 if layer.lookup == "reflect" else 1.0
    radial = k * base / cos_t + ray
    tangential = (k * base * cos_t if layer.lookup == "reflect" else base) + ray
    # the screen's radial and tangential directions at d, in the layer's space
    r_hat = z - d_view[:, 2:3] * d_view
    rl = np.linalg.norm(r_hat, axis=-1, keepdims=True)
    r_hat = np.where(rl > 1e-9, r_hat / np.maximum(rl, 1e-9), [1.0, 0.0, 0.0])
    t_hat = np.cross(d_view, r_hat)
    if layer.space == "world":
        r_hat, t_hat = r_hat @ rot.T, t_hat @ rot.T
    sin_p = np.hypot(dirs[:, 0], dirs[:, 2])
    e_u = (
        np.stack([dirs[:, 2], np.zeros(len(dirs)), -dirs[:, 0]], -1)
        / np.maximum(sin_p, 1e-9)[:, None]
    )
    e_v = (
        np.stack([dirs[:, 1] * dirs[:, 0], -(sin_p**2), dirs[:, 1] * dirs[:, 2]], -1)
        / np.maximum(sin_p, 1e-9)[:, None]
    )
    pole = sin_p < 1e-9
    e_u[pole], e_v[pole] = [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]
    ext_u = radial * np.abs(np.sum(r_hat * e_u, -1)) + tangential * np.abs(np.sum(t_hat * e_u, -1))
    ext_v = radial * np.abs(np.sum(r_hat * e_v, -1)) + tangential * np.abs(np.sum(t_hat * e_v, -1))
    return ext_u, ext_v, sin_p


def _to_texels(detail: Detail, footprint, ext_u, ext_v, sin_p):
    """Radians along u', v' to texels along s, t. Near a pole u' spans up to a turn."""
    h_tex, w_tex = detail.shape
    w, h = footprint
    turns = np.minimum(ext_u / (2.0 * np.pi * np.maximum(sin_p, ext_u / np.pi)), 1.0)
    return turns * w_tex / w, ext_v / np.pi * h_tex / h


def _terms(detail: Detail, footprint, ext_u, ext_v, sin_p, s: Settings, c: Coefficients):
    """At each point (arrays): the error ("total") and, apart, what the points alone
    ("sampling"), the lookup's blur alone ("cube" or "mip") and the border's step
    ("border") would make of it."""
    sig_s, sig_t = _to_texels(detail, footprint, ext_u, ext_v, sin_p)
    k = float(s.ssaa)
    if s.mode == "cube":
        tau = 2.0 / float(s.face_size)  # a cube texel, radians (its largest, at a face centre)
        tau_u, tau_v = np.full_like(ext_u, tau), np.full_like(ext_v, tau)
        b_s, b_t = (c.phi_cube * x for x in _to_texels(detail, footprint, tau_u, tau_v, sin_p))
        k_s = k_t = k
        blur, cover = "cube", 1.0
    else:
        # direct: each of the k x k points splits its footprint into boxes of about a
        # texel (at most 4 across its short axis, 16 in all: shaders/latlong.glsl);
        # boxes still wider than a texel are read from a mip level that wide
        rho_s, rho_t = sig_s / k, sig_t / k
        lo, hi = np.minimum(rho_s, rho_t), np.maximum(rho_s, rho_t)
        m = np.clip(np.ceil(lo), 1.0, 4.0)
        n = np.clip(np.ceil(hi / np.maximum(lo / m, 1.0)), 1.0, np.floor(16.0 / m))
        n_s = np.where(rho_s >= rho_t, n, m)
        n_t = np.where(rho_s >= rho_t, m, n)
        box_s, box_t = rho_s / n_s, rho_t / n_t
        b_s = c.phi_mip * np.where(box_s > 1.0, box_s, 0.0)
        b_t = c.phi_mip * np.where(box_t > 1.0, box_t, 0.0)
        k_s, k_t = k * n_s, k * n_t
        blur, cover = "mip", 0.0  # the direct lookup filters the border's step itself
    ds, dt = detail.s, detail.t
    total = ds.at(k_s, b_s, sig_s) + dt.at(k_t, b_t, sig_t)
    border = cover * (ds.step * step_err(k_s, b_s, sig_s) + dt.step * step_err(k_t, b_t, sig_t))
    border = border + (1.0 - cover) * COVER_REL * (ds.step + dt.step)
    return {
        "total": c.a1 * (total + border),
        "sampling": c.a1 * (ds.at(k_s, 0.0, sig_s) + dt.at(k_t, 0.0, sig_t)),
        blur: c.a1 * (ds.at(16.0, b_s, sig_s) + dt.at(16.0, b_t, sig_t)),
        "border": c.a1 * border,
    }


_SPHERE = from_latlong(*np.meshgrid(np.linspace(0, 1, 25)[:-1], np.linspace(0.02, 0.98, 13)))
_SPHERE = _SPHERE.reshape(-1, 3)

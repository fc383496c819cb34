"""The error model: how far a highlight layer's pixels may stray from the float64
reference, for one choice of env mode, cube face size and supersampling.

It predicts the 99.9th percentile of |GL - reference| (linear premultiplied RGBA) over
the interior pixels the layer's highlight touches, as a bound:

    err = a0 + a1 * sampling + a2 * filtering

- sampling: the pixel is shaded at k x k points (SSAA k, or 1) where the reference
  averages its whole footprint: the texture's `point` detail (quality.sharpness) at the
  pixel's footprint sigma, in texels along s and t; in direct mode each point's lookup
  is itself split into boxes of about a texel (near a pole into POLE_SPLIT x POLE_SPLIT
  parts first), which count as more points;
- filtering: the lookup's own blur on top of the pixel's box: the cube's texels (face
  size S: 2 / S radians, times phi_cube for the texel's box and the bilinear tent), or in
  direct mode the mip level beyond the split (phi_mip); the texture's `blur` detail;
- and the border's step (a highlight whose edge texels are not transparent) where the
  cube blurs it (the direct lookup filters it exactly, up to COVER_REL).

The footprint sigma comes from the scene (quality.inputs): the lookup turns by
kappa * (world units per pixel) radians per pixel where the surface faces the camera,
times 2 for `reflect`, and by 1 / cos(theta) more toward the silhouette along the
radial direction (theta: the normal's angle from the view axis, no more than the
interior pixels reach); in perspective the view ray turns too (reflect only). A
direction at polar angle theta' is stretched 1 / sin(theta') in u' (the poles), and
the footprint (w, h) turns radians into texels. Every frame's position (and, in world
space, camera) is looked at, over a grid of points across the footprint; the worst
point counts. The coefficients are fitted by `tsuya bench --fit-model`
(quality/model.json) on the settings `auto` may take: the fit scales them until no fit
point below CAP lies above its prediction.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import numpy as np

from ..constants import MAX_ANISO, POLE_REACH, POLE_SPLIT, TAP_TEXELS, TOLERANCE_CAP
from ..method.latlong import from_latlong, to_latlong
from ..method.vectors import normalize
from .sharpness import Detail, step_err

MODEL_FILE = Path(__file__).with_name("model.json")
COVER_REL = 0.01  # the direct lookup's coverage of a border step, off by this much of it
GRID = 9  # points across the footprint, each way
CAP = TOLERANCE_CAP  # the largest p99.9 the model is a bound for (constants)
TERMS = ("total", "floor", "sampling", "cube", "mip", "border")


@dataclass(frozen=True)
class Coefficients:
    """a0: the floor (half floats, the mesh against the analytic surface); a_cube,
    a_direct: the texture's detail to the error, through the cube or the direct lookup;
    a_border: the border's step to the error; phi_cube, phi_mip: blur widths of a cube
    texel and of a mip level, in units of their size; a_cel: the cel terminator's
    `ramp_error` to the error (quality.cel)."""

    a0: float
    a_cube: float
    a_direct: float
    a_border: float
    phi_cube: float
    phi_mip: float
    a_cel: float = 1.0
    fitted_on: str = ""

    def as_dict(self) -> dict:
        return {
            k: getattr(self, k)
            for k in ("a0", "a_cube", "a_direct", "a_border", "phi_cube", "phi_mip", "a_cel")
        }


@cache
def load(path: str | None = None) -> Coefficients:
    """The fitted coefficients (quality/model.json)."""
    data = json.loads(Path(path or MODEL_FILE).read_text())
    return Coefficients(**data["coefficients"], fitted_on=str(data.get("fitted_on", "")))


@dataclass(frozen=True)
class Candidate:
    """What the model is asked about: env mode, cube face size (cube mode), SSAA factor
    per side (1: none; MSAA shades once per pixel, so it is 1 here)."""

    mode: str  # "cube" | "direct"
    face_size: int | None
    ssaa: int


@dataclass(frozen=True)
class LayerInput:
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
class ViewInput:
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
        return max(parts, key=parts.__getitem__)


@dataclass(frozen=True)
class Footprints:
    """The pixel footprints the model reads, for every frame and point: frame index (n,),
    the footprint's extent along u' and v' in radians, sin of the polar angle and the
    texture coordinates (s, t) there (n,), for the highlight's points and (None without
    a background image) the background's."""

    frame: np.ndarray
    ext_u: np.ndarray
    ext_v: np.ndarray
    sin_p: np.ndarray
    s: np.ndarray  # where in the texture, [0, 1]
    t: np.ndarray
    background: Footprints | None = None


def footprints(layer: LayerInput, view: ViewInput) -> Footprints:
    """The layer's footprints over its frames (they do not depend on the settings)."""
    parts = []
    for bg in (False, True) if layer.background is not None else (False,):
        cols: list[list[np.ndarray]] = [[], [], [], [], [], []]
        for f in range(len(layer.positions)):
            got = _footprints(layer, view, f, bg)
            for col, v in zip(cols, (np.full(got[0].shape, f), *got)):
                col.append(v)
        fr, ext_u, ext_v, sin_p, s, t = (np.concatenate(c) for c in cols)
        parts.append(Footprints(fr, ext_u, ext_v, sin_p, s, t))
    if len(parts) > 1:
        parts[0] = replace(parts[0], background=parts[1])
    return parts[0]


def predict(
    layer: LayerInput, view: ViewInput, s: Candidate, c: Coefficients, fp: Footprints | None = None
) -> Prediction:
    """The layer's predicted p99.9 error under settings s, at its worst frame and point
    (fp: its `footprints`, when already at hand)."""
    fp = fp or footprints(layer, view)
    n_frames = len(layer.positions)
    per_frame = np.full(n_frames, -np.inf)
    parts: list[tuple[dict[str, np.ndarray], np.ndarray] | None] = []
    for det, size, f in (
        (layer.detail, layer.footprint, fp),
        (layer.background, (1.0, 1.0), fp.background),
    ):
        if det is None or f is None or f.frame.size == 0:
            parts.append(None)
            continue
        t = _terms(det, size, f, s, c)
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


def _footprints(layer: LayerInput, view: ViewInput, f: int, background: bool = False):
    """At frame f, over a grid across the layer's footprint and the interior's rim where it
    crosses it (or, for the background, every part of the sphere in view): the pixel's
    lookup footprint along u' and v' in radians, and sin of the polar angle, for the
    points interior pixels can show. Returns (ext_u, ext_v, sin_polar, s, t), empty where
    none is visible."""
    rot = view.rotations[min(f, len(view.rotations) - 1)]
    # interior pixels stop about two pixels inside the silhouette
    rim = max(1.0 - 2.0 / max(view.radius_px, 2.0), 0.0)
    cos_min = np.sqrt(1.0 - rim * rim)
    seen = _seen_directions(layer.lookup, cos_min)
    if layer.space == "world":
        seen = seen @ rot.T
    if background:
        dirs = seen
    else:
        u, v = layer.positions[f]
        w, h = layer.footprint
        uu, vv = np.meshgrid(
            u + w * np.linspace(-0.5, 0.5, GRID),
            np.clip(v + h * np.linspace(-0.5, 0.5, GRID), 0, 1),
        )
        su, sv = to_latlong(seen)
        du = su - u
        du -= np.round(du)
        inside = (np.abs(du) <= w / 2) & (np.abs(sv - v) <= h / 2)
        dirs = np.concatenate([from_latlong(uu.ravel(), vv.ravel()), seen[inside]])
    d_view = dirs @ rot if layer.space == "world" else dirs  # (rot.T d)^T
    z = np.array([0.0, 0.0, 1.0])
    if layer.lookup == "reflect":
        n = d_view + z  # the normal that reflects the view ray (0, 0, -1) into d
        n = normalize(n)
    else:
        n = d_view
    ok = n[:, 2] >= cos_min * (1.0 - 1e-9)  # rounding: the rim's own normals count as seen
    if not ok.any():
        return (np.zeros(0),) * 5
    n, dirs = n[ok], dirs[ok]
    # a pixel's step along the screen's x and y turns the normal (a sphere of curvature
    # kappa seen from the front: its screen position is n.xy / kappa)
    base = layer.kappa * view.world_per_px
    nz = n[:, 2:3]
    dn = [base * (e - (n[:, i : i + 1] / nz) * z) for i, e in enumerate(np.eye(3)[:2])]
    if layer.lookup == "reflect":
        # R = I - 2 (n . I) n with I = (0, 0, -1): dR = 2 (dn_z n + n_z dn), and in
        # perspective the view ray turns by ray_per_px a pixel: dR = dI - 2 (n . dI) n
        jac = [2.0 * (d[:, 2:3] * n + nz * d) for d in dn]
        if view.ray_per_px:
            for i, e in enumerate(np.eye(3)[:2]):
                di = view.ray_per_px * e
                jac[i] = jac[i] + di - 2.0 * (n @ di)[:, None] * n
    else:
        jac = dn
    if layer.space == "world":
        jac = [j @ rot.T for j in jac]
    sin_p = np.hypot(dirs[:, 0], dirs[:, 2])
    inv = 1.0 / np.maximum(sin_p, 1e-9)[:, None]  # (at a pole e_u, e_v are set below)
    e_u = np.stack([dirs[:, 2], np.zeros(len(dirs)), -dirs[:, 0]], -1) * inv
    e_v = np.stack([dirs[:, 1] * dirs[:, 0], -(sin_p**2), dirs[:, 1] * dirs[:, 2]], -1) * inv
    pole = sin_p < 1e-9  # on the axis: u' has no direction there
    e_u[pole], e_v[pole] = [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]
    # the pixel square's extent along u' and v' (radians): its two edges projected
    ext_u = sum(np.abs(np.sum(j * e_u, -1)) for j in jac)
    ext_v = sum(np.abs(np.sum(j * e_v, -1)) for j in jac)
    # where in the texture: the background spans the lat-long image, the highlight its rect
    up, vp = to_latlong(dirs)
    if background:
        return ext_u, ext_v, sin_p, up, vp
    (u, v), (w, h) = layer.positions[f], layer.footprint
    du = up - u
    return ext_u, ext_v, sin_p, (du - np.round(du)) / w + 0.5, (vp - v) / h + 0.5


@cache
def _seen_directions_cached(lookup: str, cos_min: float) -> np.ndarray:
    # normals facing the camera on rings out to the interior's rim (view space), and the
    # directions they look up
    cos = np.unique(np.concatenate([[1.0], np.linspace(1.0, cos_min, 7)[1:]]))
    az = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    c, a = np.meshgrid(cos, az)
    sn = np.sqrt(np.maximum(1.0 - c * c, 0.0))
    n = np.stack([sn * np.cos(a), sn * np.sin(a), c], -1).reshape(-1, 3)
    if lookup == "reflect":
        return 2.0 * n[:, 2:3] * n - np.array([0.0, 0.0, 1.0])  # reflect((0, 0, -1), n)
    return n


def _seen_directions(lookup: str, cos_min: float) -> np.ndarray:
    """Directions (n, 3) the lookup takes over the interior, in view space."""
    return _seen_directions_cached(lookup, round(float(cos_min), 6))


def direct_taps(layer: LayerInput, view: ViewInput, fp: Footprints, ssaa: int) -> float:
    """The direct lookup's boxes per shaded pixel, averaged over the frame: the share of
    the frame the highlight covers times the boxes each of its points splits into (the
    rest of the frame takes one), less the one every pixel takes anyway."""
    if fp.frame.size == 0:
        return 0.0
    sig_s, sig_t = _to_texels(layer.detail, layer.footprint, fp.ext_u, fp.ext_v, fp.sin_p)
    n_s, n_t = _splits(sig_s / ssaa, sig_t / ssaa)
    return float(np.median(n_s * n_t) - 1.0) * _screen_share(layer, view)


def _screen_share(layer: LayerInput, view: ViewInput) -> float:
    """The share of the sphere's pixels whose lookup lands in the footprint, over frames."""
    rng = np.random.default_rng(0)
    r, a = np.sqrt(rng.uniform(size=256)), rng.uniform(0, 2 * np.pi, 256)
    n = np.stack([r * np.cos(a), r * np.sin(a), np.sqrt(1 - r * r)], -1)
    d = 2.0 * n[:, 2:3] * n - [0.0, 0.0, 1.0] if layer.lookup == "reflect" else n
    share = []
    for f in range(len(layer.positions)):
        rot = view.rotations[min(f, len(view.rotations) - 1)]
        up, vp = to_latlong(d @ rot.T if layer.space == "world" else d)
        (u, v), (w, h) = layer.positions[f], layer.footprint
        du = up - u
        du -= np.round(du)
        share.append(np.mean((np.abs(du) <= w / 2) & (np.abs(vp - v) <= h / 2)))
    return float(np.mean(share))


def _to_texels(detail: Detail, footprint, ext_u, ext_v, sin_p):
    """Radians along u', v' to texels along s, t. Near a pole u' spans up to a turn."""
    h_tex, w_tex = detail.shape
    w, h = footprint
    turns = np.minimum(ext_u / (2.0 * np.pi * np.maximum(sin_p, ext_u / np.pi)), 1.0)
    return turns * w_tex / w, ext_v / np.pi * h_tex / h


def _splits(rho_s: np.ndarray, rho_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How many boxes the direct lookup splits a footprint rho_s x rho_t texels into along
    each side (env_eval in shaders/latlong.glsl)."""
    side = np.floor(np.sqrt(MAX_ANISO))
    # a footprint of no length still takes one tap
    nx = np.ceil(np.maximum(rho_s, 1e-9) / TAP_TEXELS)
    ny = np.ceil(np.maximum(rho_t, 1e-9) / TAP_TEXELS)
    over = nx * ny > MAX_ANISO
    nx2 = np.where(nx <= side, nx, np.where(ny <= side, np.floor(MAX_ANISO / ny), side))
    ny2 = np.where(nx <= side, np.floor(MAX_ANISO / nx), np.where(ny <= side, ny, side))
    return np.maximum(np.where(over, nx2, nx), 1.0), np.maximum(np.where(over, ny2, ny), 1.0)


def _terms(detail: Detail, footprint, fp: Footprints, s: Candidate, c: Coefficients):
    """At each point (arrays): the error ("total") and, apart, what the points alone
    ("sampling"), the lookup's blur alone ("cube" or "mip") and the border's step
    ("border") would make of it."""
    ext_u, ext_v, sin_p, ps, pt = fp.ext_u, fp.ext_v, fp.sin_p, fp.s, fp.t
    sig_s, sig_t = _to_texels(detail, footprint, ext_u, ext_v, sin_p)
    # a footprint that holds a pole holds a whole turn of u' (a whole row of H)
    ring = 0.5 * np.maximum(ext_u, ext_v) >= np.arcsin(np.clip(sin_p, 0.0, 1.0))
    sig_s = np.where(ring, detail.shape[1] / footprint[0], sig_s)
    k = float(s.ssaa)
    if s.mode == "cube":
        assert s.face_size is not None  # a cube has a face size
        tau = 2.0 / float(s.face_size)  # a cube texel, radians (its largest, at a face centre)
        tau_u, tau_v = np.full_like(ext_u, tau), np.full_like(ext_v, tau)
        b_s, b_t = (c.phi_cube * x for x in _to_texels(detail, footprint, tau_u, tau_v, sin_p))
        # the texels at a pole are averaged from POLE_SPLIT x POLE_SPLIT parts, each split
        # further: many points around the ring, no blur along it
        k_s = np.where(ring, POLE_SPLIT**2 * k, k)
        k_t = np.full_like(k_s, k)
        b_s = np.where(ring, 0.0, b_s)
        blur, cover = "cube", 1.0
    else:
        # direct: each of the k x k points splits its footprint along its edges into boxes
        # TAP_TEXELS long, at most MAX_ANISO in all (shaders/latlong.glsl); boxes still
        # longer than a texel are read from a mip level as long as their longer side (the
        # mip level is isotropic: it blurs the short side as much). Within POLE_REACH
        # footprints of a pole each point is first split into POLE_SPLIT x POLE_SPLIT
        # parts; along the ring a part on the pole averages what the reference averages
        # (and it is 1 / (k POLE_SPLIT)^2 of the pixel: its long box's blur across is left out)
        near = (sin_p < POLE_REACH * (ext_u + ext_v)) & (sin_p < np.sqrt(0.5))
        kp = k * np.where(near, POLE_SPLIT, 1.0)
        n_s, n_t = _splits(sig_s / kp, sig_t / kp)
        box = np.maximum(sig_s / (kp * n_s), sig_t / (kp * n_t))
        b_t = c.phi_mip * np.where(box > 1.0, box, 0.0)
        b_s = np.where(ring, 0.0, b_t)
        k_s, k_t = kp * n_s, kp * n_t
        blur, cover = "mip", 0.0  # the direct lookup filters the border's step itself
    ds, dt = detail.s, detail.t
    at_s = lambda kk, bb: ds.at(kk, bb, sig_s, pt, ps)  # the s axis: across is t
    at_t = lambda kk, bb: dt.at(kk, bb, sig_t, ps, pt)
    step_s, step_t = ds.step_at(pt, ps), dt.step_at(ps, pt)
    border = cover * (step_s * step_err(k_s, b_s, sig_s) + step_t * step_err(k_t, b_t, sig_t))
    border = border + (1.0 - cover) * COVER_REL * (step_s + step_t)
    a = c.a_cube if s.mode == "cube" else c.a_direct
    return {
        "total": a * (at_s(k_s, b_s) + at_t(k_t, b_t)) + c.a_border * border,
        "sampling": a * (at_s(k_s, 0.0) + at_t(k_t, 0.0)),
        blur: a * (at_s(16.0, b_s) + at_t(16.0, b_t)),
        "border": c.a_border * border,
    }

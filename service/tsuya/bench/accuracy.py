"""The error model's fit and its held-out verification: highlight textures and scenes on
the analytic sphere, rendered through the batch and measured against the float64
reference (bench.measure).

Two sets, kept apart. FIT_CASES (soft and sharp blobs, rings, noise, the hair band, an
opaque square, a gradient background) fit the coefficients of quality.model over a grid
of settings; VERIFY_CASES (a glyph, a checker, a one-pixel line, a tiny sparkle, a
full-width band, highlights on both poles and on the seam, a smooth bump at 256 and 512
px; reflect and normal lookup, view and world space, both projections) are never fitted
on: the automatic settings are chosen for them and measured. The metric is
env.tolerance's: p99.9 of |GL - reference| over the interior pixels a highlight touches
(linear premultiplied RGBA).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont
from scipy.ndimage import gaussian_filter
from scipy.optimize import least_squares

from ..demo import band_texture, sparkle_texture
from ..io.images import write_exr
from ..quality import auto
from ..quality.choose import auto_faces, candidates
from ..quality.measured import p999
from ..quality.model import CAP, Candidate, Coefficients, predict
from ..rendering.engine import Engine
from ..rendering.frame import model_frames
from ..spec import parse_spec
from . import cost_fit, measure, workloads

FLAT_CEL = {"threshold": 0.0, "softness": 0.5, "lit": [0.2, 0.2, 0.25], "shade": [0.2, 0.2, 0.25]}


# ---------------------------------------------------------------- textures


def _premul(a: np.ndarray, rgb=(1.0, 0.95, 0.85)) -> np.ndarray:
    a = np.clip(a, 0.0, 1.0).astype(np.float32)
    return np.concatenate([a[..., None] * np.asarray(rgb, np.float32), a[..., None]], -1)


def _grid(n: int, m: int | None = None):
    m = m or n
    y, x = np.mgrid[0:n, 0:m]
    return (x + 0.5) / m * 2 - 1, (y + 0.5) / n * 2 - 1  # [-1, 1], y down


def gauss(n: int = 64) -> np.ndarray:
    x, y = _grid(n)
    return _premul(np.exp(-(x * x + y * y) / (2 * 0.3**2)))


def disc(n: int = 64) -> np.ndarray:
    """A disc with a one-texel edge."""
    x, y = _grid(n)
    return _premul((0.8 - np.hypot(x, y)) * n / 2 + 0.5)


def rings(n: int = 128) -> np.ndarray:
    x, y = _grid(n)
    r = np.hypot(x, y)
    return _premul((0.5 + 0.5 * np.cos(2 * np.pi * 5 * r)) * (r < 0.9))


def noise(n: int = 64, seed: int = 5) -> np.ndarray:

    g = gaussian_filter(np.random.default_rng(seed).normal(size=(n, n)), 1.5)
    g = 0.5 + g / (4 * g.std())
    x, y = _grid(n)
    return _premul(g * np.clip((0.95 - np.hypot(x, y)) * 8, 0, 1), (0.9, 0.9, 1.0))


def square(n: int = 8) -> np.ndarray:
    """Opaque to its border: the footprint's edge is a step."""
    return np.broadcast_to(np.array([0.9, 0.8, 0.6, 1.0], np.float32), (n, n, 4)).copy()


def glyph(n: int = 64, letter: str = "G") -> np.ndarray:
    """A sharp letter, drawn 4x larger and box-filtered down: anti-aliased edges a texel wide."""

    big = Image.new("L", (4 * n, 4 * n), 0)
    font = ImageFont.load_default(size=int(3.4 * n))
    ImageDraw.Draw(big).text((2 * n, 2 * n), letter, fill=255, font=font, anchor="mm")
    a = np.asarray(big, np.float32).reshape(n, 4, n, 4).mean(axis=(1, 3)) / 255.0
    return _premul(a, (1.0, 1.0, 1.0))


def checker(n: int = 128, m: int = 256) -> np.ndarray:
    """A hard-edged ellipse, checkered inside (8-texel squares)."""
    x, y = _grid(n, m)
    yy, xx = np.mgrid[0:n, 0:m]
    a = (np.hypot(x, y) < 0.9).astype(np.float32)
    a[(xx // 8 + yy // 8) % 2 == 0] *= 0.3
    return _premul(a)


def line(n: int = 64) -> np.ndarray:
    """One row lit: a line one texel high."""
    a = np.zeros((n, n), np.float32)
    a[n // 2, 4:-4] = 1.0
    return _premul(a, (1.0, 1.0, 1.0))


def band_full(n: int = 32, m: int = 128) -> np.ndarray:
    """A band the same in every column (for w = 1: its edges meet with no seam), soft at
    the top, a texel sharp at the bottom, with a thin line inside."""
    t = (np.arange(n) + 0.5) / n
    a = np.clip((t - 0.2) / 0.15, 0, 1) * (t < 0.75)
    a = np.where(np.abs(t - 0.5) < 0.5 / n, 0.4, a)
    return _premul(np.broadcast_to(a[:, None], (n, m)), (1.0, 0.95, 1.0))


def bump(n: int = 64) -> np.ndarray:
    """A smooth raised-cosine bump (no edge: it and its slope fall to 0 at its rim)."""
    x, y = _grid(n)
    r = np.hypot(x, y)
    return _premul(np.where(r < 1.0, np.cos(0.5 * np.pi * np.minimum(r, 1.0)) ** 2, 0.0))


def sparkle() -> np.ndarray:

    return sparkle_texture()


def hair_band() -> np.ndarray:

    return band_texture()


TEXTURES: dict[str, Callable[[], np.ndarray]] = {
    "ellipse": workloads.ellipse_texture,
    "gauss": gauss,
    "disc": disc,
    "rings": rings,
    "noise": noise,
    "square": square,
    "hair_band": hair_band,
    "glyph": glyph,
    "checker": checker,
    "line": line,
    "band_full": band_full,
    "sparkle": sparkle,
    "bump": bump,
}


# ---------------------------------------------------------------- cases


@dataclass(frozen=True)
class Case:
    """One highlight on the analytic sphere, a still."""

    name: str
    texture: str
    footprint: tuple[float, float]
    position: tuple[float, float] = (0.5, 0.5)
    lookup: str = "reflect"
    space: str = "view"
    projection: str = "perspective"
    view: tuple[float, float] = (-10.0, 20.0)  # camera rx, ry
    background: bool = False  # the bench's gradient background behind it
    res: int = 128
    # reference samples per pixel side: 8 x 8 leave about 1.5/255 of the reference's own
    # sampling error on a sharp edge (glyph at direct SSAA 4 measured 1.61, 1.11 and 0.95
    # against 8, 16 and 24), as much as the renderer's; 16 x 16 leave a third of that
    ss: int = 16
    level: int = 6  # the sphere mesh's subdivisions (7: its facets stay under the floor at 1024 px)


FIT_CASES = [
    Case("ellipse", "ellipse", (0.3, 0.3)),
    Case("ellipse_normal_ortho", "ellipse", (0.2, 0.2), lookup="normal", projection="orthographic"),
    Case("gauss", "gauss", (0.25, 0.25), background=True),
    Case("gauss_world", "gauss", (0.3, 0.2), (0.62, 0.4), space="world", view=(5.0, 30.0)),
    Case("disc", "disc", (0.15, 0.15), (0.55, 0.45)),
    Case("disc_normal", "disc", (0.3, 0.3), lookup="normal"),
    Case("disc_rim", "disc", (0.2, 0.2), (0.22, 0.5)),
    Case("rings_ortho", "rings", (0.25, 0.25), projection="orthographic"),
    Case("rings_normal", "rings", (0.4, 0.4), lookup="normal", space="world", view=(-20.0, -15.0)),
    Case("noise", "noise", (0.3, 0.3), (0.45, 0.55)),
    Case("noise_small", "noise", (0.05, 0.05), lookup="normal"),
    Case("square", "square", (0.2, 0.2), (0.52, 0.48), ss=24),  # a step: resolve it
    Case("square_normal", "square", (0.3, 0.15), lookup="normal", projection="orthographic", ss=24),
    Case("hair_band", "hair_band", (0.55, 0.12), (0.5, 0.42)),
    Case(
        "hair_band_world", "hair_band", (0.55, 0.12), (0.4, 0.45), space="world", view=(0.0, 35.0)
    ),
    Case("ellipse_pole", "ellipse", (1.0, 0.3), (0.37, 1.0), view=(0.0, 20.0)),
    Case("res256", "disc", (0.2, 0.2), res=256, ss=6),
    # frames as large as users render: the pixel's footprint shrinks, the cube's texel not
    Case("disc_512", "disc", (0.2, 0.2), (0.55, 0.45), res=512, ss=8),
    Case("gauss_512", "gauss", (0.3, 0.3), res=512, ss=4),
    Case("gauss_512_normal", "gauss", (0.3, 0.25), lookup="normal", res=512, ss=4),
    Case("ellipse_512_world", "ellipse", (0.3, 0.3), (0.6, 0.45), space="world", res=512, ss=4),
    Case("noise_1024", "noise", (0.3, 0.3), (0.45, 0.55), lookup="normal", res=1024, ss=3, level=7),
]

VERIFY_CASES = [
    Case("glyph", "glyph", (0.25, 0.25)),
    Case("glyph_normal_ortho", "glyph", (0.3, 0.3), lookup="normal", projection="orthographic"),
    Case("checker_world", "checker", (0.3, 0.3), (0.6, 0.45), space="world", view=(-10.0, 25.0)),
    Case(
        "checker_normal_ortho", "checker", (0.35, 0.3), lookup="normal", projection="orthographic"
    ),
    Case("line_ortho", "line", (0.3, 0.3), (0.48, 0.52), projection="orthographic"),
    Case("line_normal_world", "line", (0.25, 0.25), (0.55, 0.5), lookup="normal", space="world"),
    Case("sparkle", "sparkle", (0.0035, 0.0035), lookup="normal", view=(0.0, 0.0)),
    # off the image centre: there the sparkle (a third of a pixel) sits on a pixel corner,
    # between the reference's symmetric samples, which all miss its arms
    Case(
        "sparkle_reflect_ortho",
        "sparkle",
        (0.0035, 0.0035),
        (0.503, 0.497),
        projection="orthographic",
    ),
    Case("band_full", "band_full", (1.0, 0.2), (0.0, 0.45)),
    Case(
        "band_full_world",
        "band_full",
        (1.0, 0.25),
        (0.2, 0.5),
        lookup="normal",
        space="world",
        projection="orthographic",
    ),
    Case("south_pole", "glyph", (1.0, 0.3), (0.37, 1.0), view=(0.0, 20.0)),
    Case(
        "north_pole_ortho",
        "glyph",
        (1.0, 0.3),
        (0.37, 0.0),
        view=(0.0, 20.0),
        projection="orthographic",
    ),
    Case(
        "seam_world",
        "checker",
        (0.3, 0.3),
        (0.0, 0.5),
        lookup="normal",
        space="world",
        view=(0.0, 180.0),
    ),
    Case("seam_reflect", "glyph", (0.3, 0.3), (0.0, 0.5), space="world", view=(5.0, 180.0)),
    # smooth: nothing to anti-alias, so no SSAA and about today's cost
    Case("bump_256", "bump", (0.3, 0.3), (0.52, 0.48), res=256),
    Case(
        "bump_512_world",
        "bump",
        (0.35, 0.3),
        (0.55, 0.5),
        lookup="normal",
        space="world",
        res=512,
        ss=8,  # smooth, at 16x the pixels of 128²: 8 x 8 samples
    ),
]


def case_spec(
    folder: Path, case: Case, env: dict, aa: dict, tolerance: float | None = None, frames: int = 1
) -> dict:
    """The job of one case (its texture written into `folder`). frames > 1: a turntable a
    degree a frame whose keys move the highlight a little (as in a keyed sequence; along u
    over a constant background the cube is turned at lookup, not redrawn: gl/envmap.py),
    frame 0 at the case's own camera and position."""
    folder.mkdir(parents=True, exist_ok=True)
    workloads.write_assets(folder)
    tex = folder / f"{case.texture}.exr"
    if not tex.exists():
        write_exr(tex, TEXTURES[case.texture](), list("RGBA"), ["float"] * 4)
    env = dict(env)
    if tolerance is not None:
        env["tolerance"] = tolerance
    cam = {
        "rx": case.view[0],
        "ry": case.view[1],
        "fov": workloads.FOV,
        "projection": case.projection,
    }
    if case.projection == "perspective":
        cam["distance"] = workloads.CAMERA_DISTANCE
    layer = {
        "texture": tex.name,
        "footprint": list(case.footprint),
        "position": list(case.position),
        "gamma": 1.0,
        "lookup": case.lookup,
        "space": case.space,
    }
    if case.background:
        layer["background"] = {"image": "bg.exr"}
    sequence: dict[str, object] = {"kind": "still"}
    if frames > 1:
        sequence = {"kind": "turntable", "frames": frames, "start": case.view[1], "degrees": frames}
        # the default light (rx -30, ry 30): frame 0's relative rotation, then a degree less a frame
        dry0 = (30.0 - case.view[1] + 180.0) % 360.0 - 180.0
        u, v = case.position
        layer["keys"] = {
            "interpolation": "linear",
            "keys": [
                {"view": {"rx": 0, "ry": 0}, "light": {"rx": 0, "ry": dry0}, "u": u, "v": v},
                {
                    "view": {"rx": 0, "ry": 0},
                    "light": {"rx": 0, "ry": dry0 - 20},
                    "u": u + 0.01,
                    "v": v,
                },
            ],
        }
    return {
        "name": "accuracy",
        "mesh": {"path": workloads.mesh_file(folder, "sphere", case.level)},
        "resolution": [case.res, case.res],
        "camera": cam,
        "cel": {**FLAT_CEL, "base": "color"},
        "highlights": [layer],
        "sequence": sequence,
        "env": env,
        "aa": aa,
        # the highlight AOV: what env.tolerance bounds (measure.bounded_errors)
        "outputs": {"dir": "out", "name": "f", "exr": {"aovs": ["highlight"]}, "png": None},
    }


def measure_case(
    engine: Engine, folder: Path, case: Case, env: dict, aa: dict, tolerance=None, frames: int = 1
) -> dict:
    """Render the case with these settings; its errors (x 255: steps of 8 bits, linear):
    `p999_hl` and `max_hl` what env.tolerance bounds (the highlight AOV over every
    frame, measure.bounded_errors), the others frame 0's beauty; the settings used, the
    frame time (frames > 1: steady state) and, for automatic settings, what the pilot or
    the model predicted."""
    spec = case_spec(folder, case, env, aa, tolerance, frames)
    r = measure.run_job(engine, folder, spec)
    e = measure.errors(folder, r, "sphere", case.ss)
    hl = measure.bounded_errors(folder, r, case.ss)
    m = r["manifest"]["env"]
    row = {
        "case": case.name,
        "texture": case.texture,
        "mode": m["mode"],
        "face_size": m.get("face_size"),
        "ssaa": m["aa"]["samples"] if m["aa"]["mode"] == "ssaa" else 1,
        "frame_ms": round(r["frame_ms"], 2),
        "draw_ms": round(r["draw_ms"], 2),
        "env_ms": round(r["env_ms"], 2),
        "p999_hl": round(p999([hl]) * 255.0, 3),
        "max_hl": round(float(hl.max(initial=0.0)) * 255.0, 3),
        **{k: round(e[k] * 255.0, 3) for k in ("rmse_int", "max_int", "p999_int")},
        "hl_px": int(hl.size),
    }
    if "auto" in m:
        row["predicted"] = round(m["auto"]["predicted_p999"] * 255.0, 3)
        row["tolerance"] = round(m["auto"]["tolerance"] * 255.0, 3)
        row["deciding"] = m["auto"].get("deciding", {}).get("term")
        row["pilot"] = cost_fit.inputs(m["auto"], (case.res, case.res))
    return row


# ---------------------------------------------------------------- fit


def settings_grid(case: Case) -> list[tuple[dict, dict]]:
    """The (env, aa) settings each fit case is measured at: cube faces 32 .. 512 that
    `auto` may take (`usable`), and the direct lookup, each at SSAA 1, 2 and 4."""
    out = []
    for k in (1, 2, 4):
        aa = {"mode": "ssaa", "samples": k} if k > 1 else {"mode": "none"}
        out += [
            ({"mode": "cube", "face_size": s}, aa)
            for s in (32, 64, 128, 256, 512)
            if usable(case.res, s, k)
        ]
        out.append(({"mode": "direct"}, aa))
    return out


def case_inputs(folder: Path, case: Case):
    """The error model's view of the case (quality.auto.model_inputs): (layers, view,
    moving)."""
    job = parse_spec(case_spec(folder, case, {"mode": "auto"}, {"mode": "auto"}), folder)
    scene = measure.job_scene(job)
    return auto.model_inputs(scene, model_frames(job, scene))


def predicted(rows: list[dict], inputs_: dict, coef) -> np.ndarray:
    """The model's prediction (x 255) for each measured row under coefficients coef."""

    out = []
    for r in rows:
        layers, view, _ = inputs_[r["case"]]
        s = Candidate(r["mode"], r["face_size"], r["ssaa"])
        out.append(max(predict(lay, view, s, coef).error for lay in layers) * 255.0)
    return np.array(out)


def usable(res: int, face_size: int | None, ssaa: int) -> bool:
    """Whether `auto` may take this setting on a res x res frame (the fit sees no other)."""

    return face_size is None or face_size in auto_faces(res, ssaa)


FLOOR = 0.25  # /255: measured errors below this are the floor's, not the terms'
UNDER = 3.0  # the fit weighs a prediction under the measurement this much more than over
AT_FLOOR = 1.2  # a row within this factor of its scene's best is at the scene's floor


def fit(rows: list[dict], inputs_: dict) -> dict:
    """Fit quality.model's coefficients to the measured rows `auto` may take (`usable`):
    least squares on log(predicted / measured) over (a_cube, a_direct, a_border,
    phi_cube, phi_mip), a prediction under the measurement weighing UNDER times more than
    one over it, the floor a0 at FLOOR; then each mode's coefficients scaled so that none
    of its rows lies above its prediction (the tolerance is a bound), but for rows at
    their scene's own floor (within AT_FLOOR of the best any setting of it measured: what
    no setting changes, the model's terms do not hold). Both see errors only up to the
    model's CAP (quality.model): no setting predicted above it is ever chosen, so how far
    above does not matter, and rows far above (a 32-texel cube on a sharp texture) do not
    set the scale of the rows that decide."""

    res_of = {c.name: c.res for c in FIT_CASES}
    rows = [r for r in rows if usable(res_of[r["case"]], r["face_size"], r["ssaa"])]
    cap = CAP * 255.0
    meas = np.minimum([max(r["p999_hl"], FLOOR) for r in rows], cap)
    cube = np.array([r["mode"] == "cube" for r in rows])
    best: dict[str, float] = {}
    for r in rows:
        best[r["case"]] = min(best.get(r["case"], np.inf), r["p999_hl"])
    bounded = np.array([r["p999_hl"] > AT_FLOOR * best[r["case"]] for r in rows])

    def coef(x, sc=1.0, sd=1.0):
        ac, ad, ab, pc, pm = (float(v) for v in np.exp(x))
        return Coefficients(FLOOR / 255.0 * max(sc, sd), ac * sc, ad * sd, ab * max(sc, sd), pc, pm)

    def capped(c):
        return np.minimum(predicted(rows, inputs_, c), cap)

    def resid(x):
        r = np.log(capped(coef(x))) - np.log(meas)
        return np.where(r < 0.0, UNDER * r, r)

    # the fit's search box: each coefficient within a factor of 1000 (the exponents 4)
    lo, hi = np.log([1e-3, 1e-3, 1e-3, 0.25, 0.25]), np.log([10.0, 10.0, 10.0, 4.0, 4.0])
    x0 = np.log([0.5, 0.5, 0.5, 1.4, 1.2])
    sol = least_squares(resid, x0=x0, bounds=(lo, hi), diff_step=0.05)  # type: ignore[arg-type]  # a scalar is broadcast; the stub wants an array
    under = np.where(bounded, meas / predicted(rows, inputs_, coef(sol.x)), 0.0)
    # scale each mode's detail term until its rows are bounded (the shared floor and
    # border terms by the larger of the two), then check every row
    sc, sd = float(under[cube].max()), float(under[~cube].max())
    c = coef(sol.x, sc, sd)
    ratio = capped(c) / meas
    if ratio[bounded].min() < 1.0:
        low = ratio[bounded].min()
        c = coef(sol.x, sc / low, sd / low)
        ratio = capped(c) / meas
    res = {res_of[r["case"]] for r in rows}
    quoted = bounded & (meas < cap)  # the ratios quoted: rows the bound is for
    ratio, cube = ratio[quoted], cube[quoted]
    stats = lambda r: {
        "min": round(float(r.min()), 3),
        "median": round(float(np.median(r)), 3),
        "p90": round(float(np.percentile(r, 90)), 3),
        "max": round(float(r.max()), 3),
    }
    return {
        "coefficients": {k: round(v, 6) for k, v in c.as_dict().items()},
        "fitted_on": f"{len({r['case'] for r in rows})} scenes "
        f"({', '.join(sorted({r['texture'] for r in rows}))}) at {min(res)}-{max(res)} px, "
        f"{len(rows)} settings: the cube faces auto may take (32-512) and direct, at SSAA 1, 2, 4",
        "fit_ratio_predicted_over_measured": {
            **stats(ratio),
            "cube": stats(ratio[cube]),
            "direct": stats(ratio[~cube]),
        },
    }


# ---------------------------------------------------------------- held-out verification


def sweep_settings(res: int) -> list[tuple[dict, dict]]:
    """Every (env, aa) setting `auto` may take on a res x res frame at the defaults."""
    out = []
    for c in candidates("auto", "auto", "auto", None, res):
        env = (
            {"mode": "direct"} if c.mode == "direct" else {"mode": "cube", "face_size": c.face_size}
        )
        out.append((env, {"mode": "ssaa", "samples": c.ssaa} if c.ssaa > 1 else {"mode": "none"}))
    return out


def oracle_rows(rows: list[dict]) -> list[dict]:
    """Per case: auto's choice at the default tolerance against the oracle, the cheapest
    swept setting (measured frame time) within the tolerance, in the same run."""
    out = []
    for name in dict.fromkeys(r["case"] for r in rows if r["setting"] == "sweep"):
        sweep = [r for r in rows if r["case"] == name and r["setting"] == "sweep"]
        a = next(r for r in rows if r["case"] == name and r["setting"] == "auto")
        ok = [r for r in sweep if r["p999_hl"] <= r["tolerance"]]
        o = min(ok, key=lambda r: r["frame_ms"]) if ok else None
        key = lambda r: (r["mode"], r["face_size"], r["ssaa"])
        # auto's setting as the sweep timed it: both times from one pass of the sweep
        same = next((r for r in sweep if key(r) == key(a)), a)
        ratio = same["frame_ms"] / o["frame_ms"] if o else None
        out.append({"case": name, "auto": same, "oracle": o, "swept": len(sweep), "ratio": ratio})
    return out


TODAY = ({"mode": "cube", "face_size": 128}, {"mode": "none"})  # what the old defaults picked


def verify(
    engine: Engine,
    folder: Path,
    cases=None,
    tolerances=(None,),
    frames: int = 6,
    log=print,
    oracle: bool = False,
):
    """The automatic settings on the held-out cases, at each tolerance (None: the default),
    and today's defaults beside them; with `oracle`, every setting `auto` may take at the
    default tolerance too (`sweep`). Returns rows (see measure_case) with `setting`:
    "auto", "today" or "sweep"."""
    rows = []
    for case in cases or VERIFY_CASES:
        f = folder / case.name
        for tol in tolerances:
            r = measure_case(engine, f, case, {"mode": "auto"}, {"mode": "auto"}, tol, frames)
            rows.append({**r, "setting": "auto"})
            if oracle and tol is None:
                for env, aa in sweep_settings(case.res):
                    s = measure_case(engine, f, case, env, aa, None, frames)
                    rows.append({**s, "setting": "sweep", "tolerance": r["tolerance"]})
            log(
                f"  verify {case.name:<22} tol {r['tolerance']:5.2f}  {r['mode']:<6} {r['face_size'] or '-':>4} "
                f"k{r['ssaa']}  predicted {r['predicted']:6.2f}  measured {r['p999_hl']:6.2f}  "
                f"max {r['max_int']:5.2f}  {r['frame_ms']:7.1f} ms"
            )
        r = measure_case(engine, f, case, *TODAY, None, frames)
        rows.append({**r, "setting": "today"})
    return rows

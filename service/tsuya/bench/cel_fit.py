"""The cel terminator's coefficient (quality.cel, Coefficients.a_cel): the analytic
sphere with no highlight, a cel step and narrow ramps, at SSAA 1, 2 and 4, measured
against the float64 reference at 16 x 16 samples (a step's own sampling error at 8 x 8 is
as large as SSAA 4's). The bench's head mesh (bumps, its own curvature) is not fitted on:
its `auto` row checks the term."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..quality import auto
from ..quality.cel import cel_error
from ..rendering.engine import Engine
from ..rendering.frame import model_frames
from . import measure, workloads
from .accuracy import FLOOR

CONTRAST = {"lit": [1.0, 1.0, 1.0], "shade": [0.55, 0.55, 0.7]}  # the bench's cel


@dataclass(frozen=True)
class CelCase:
    """The sphere lit from the side, a still: the terminator crosses the frame."""

    name: str
    softness: float  # the ramp's width in dot(N, L); 0: a step
    res: int
    projection: str = "perspective"
    ss: int = 16


CEL_CASES = [
    CelCase("step_256", 0.0, 256),
    CelCase("step_512", 0.0, 512),
    CelCase("step_ortho_256", 0.0, 256, "orthographic"),
    CelCase("narrow_512", 0.005, 512),
    CelCase("ramp_512", 0.02, 512),
]


def cel_spec(folder: Path, case: CelCase, aa: dict) -> dict:
    """The case's job: the bench's sphere and cel, no highlight layer."""
    spec = workloads.job_spec(folder, "sphere", case.res, {"mode": "direct"}, aa, 1, png=False)
    spec["sequence"] = {"kind": "still"}
    spec["camera"]["projection"] = case.projection
    if case.projection == "orthographic":
        spec["camera"].pop("distance", None)
    spec["cel"].update(CONTRAST, softness=case.softness)
    spec["highlights"] = []
    return spec


def measure_cel(engine: Engine, folder: Path, case: CelCase, k: int) -> dict:
    """Render the case at SSAA k; its interior p99.9 (x 255) and the model's cel term
    (a_cel = 1) for it."""
    aa = {"mode": "ssaa", "samples": k} if k > 1 else {"mode": "none"}
    spec = cel_spec(folder, case, aa)
    shutil.rmtree(folder / "out", ignore_errors=True)
    r = measure.run_job(engine, folder, spec)
    e = measure.errors(folder, r, "sphere", case.ss)
    job = r["job"]  # as rendered; its mesh loaded once (measure's cache)
    scene = measure.job_scene(job)
    term, _ = cel_error(auto.cel_inputs(scene, model_frames(job, scene)), k, 1.0)
    return {
        "case": case.name,
        "softness": case.softness,
        "res": case.res,
        "ssaa": k,
        "p999_int": round(e["p999_int"] * 255.0, 3),
        "max_int": round(e["max_int"] * 255.0, 3),
        "term": round(term * 255.0, 3),
        "frame_ms": round(r["frame_ms"], 2),
    }


def fit_cel(rows: list[dict], a0: float) -> dict:
    """a_cel: the smallest scale of the term under which no row lies above its prediction
    (a0 + a_cel * term, x 255; rows within FLOOR of the floor are the floor's). Returns it
    and the predicted / measured ratios."""

    meas = np.array([r["p999_int"] for r in rows])
    term = np.array([r["term"] for r in rows])
    a0 = a0 * 255.0
    used = (meas > a0 + FLOOR) & (term > 0.0)
    a_cel = float(np.max((meas[used] - a0) / term[used])) if used.any() else 1.0
    for r in rows:
        r["predicted"] = round(a0 + a_cel * r["term"], 3)
    ratio = np.array([r["predicted"] / max(r["p999_int"], FLOOR) for r in rows])[used]
    return {
        "a_cel": round(a_cel, 6),
        "ratio": {
            "min": round(float(ratio.min()), 3) if ratio.size else None,
            "median": round(float(np.median(ratio)), 3) if ratio.size else None,
            "max": round(float(ratio.max()), 3) if ratio.size else None,
        },
    }


def run(engine: Engine, folder: Path, a0: float, log=print) -> tuple[dict, list[dict]]:
    """Measure every case at SSAA 1, 2, 4 and fit a_cel."""
    rows = []
    for case in CEL_CASES:
        for k in (1, 2, 4):
            rows.append(measure_cel(engine, folder / case.name, case, k))
            r = rows[-1]
            log(f"  cel {case.name:<15} k{k}  term {r['term']:7.3f}  measured {r['p999_int']:7.3f}")
    return fit_cel(rows, a0), rows


def markdown(cel: dict | None, rows: list[dict] | None) -> list[str]:
    """The report's section on the cel term."""
    if not cel or not rows:
        return []
    L = [
        "### The cel terminator (`quality.cel`)",
        "",
        "Where a material's ramp from shade to lit is narrower on screen than a pixel, its "
        "terminator aliases like a step: the model adds `a_cel · contrast · R(k, r)`, r "
        "the ramp's width in pixels at the sharpest terminator in view (from the mesh "
        "normals' screen gradient of N·L over each face the ramp crosses, long enough to "
        "hold the p99.9's share of the frame), R the 90th percentile of a k × k "
        "supersampled pixel's error on a unit ramp over the pixels it touches. Fitted on "
        "the sphere without a highlight against 16 × 16 reference samples: "
        f"a_cel = {cel['a_cel']:.4g} (predicted / measured min {cel['ratio']['min']}, median "
        f"{cel['ratio']['median']}, max {cel['ratio']['max']}). The bench's head mesh is "
        "not fitted on: its `auto` row above checks the term.",
        "",
        "| scene | softness | px | SSAA | predicted (/255) | measured p99.9 (/255) | max (/255) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        L.append(
            f"| {r['case']} | {r['softness']} | {r['res']} | {r['ssaa']} | {r['predicted']:.2f} | "
            f"{r['p999_int']:.2f} | {r['max_int']:.2f} |"
        )
    return L + [""]

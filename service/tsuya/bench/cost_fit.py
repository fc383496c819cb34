"""The frame-time model the pilot orders its candidates by (quality.choose.Cost,
`quality/model.json` "cost"), fitted to the bench's own sweeps.

Rows: every setting the held-out sweep and the sample jobs' oracle sweep rendered, its
steady-state ms/frame, and what the pilot's record of that scene says of its cost (the
layers' pixel share, the direct lookup's boxes per sample at each SSAA, the cubes redrawn:
`inputs`). Each scene has its own fixed cost (mesh, outlines, encode:
the same for every setting of it, so it decides no order) and the coefficients are shared,
fitted non-negative on the relative error (scipy.optimize.nnls). `tsuya bench --fit-cost`
writes them into model.json; the report shows both fits' error on this run's rows.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import nnls

from ..quality.choose import Candidate, Cost

NAMES = ("px_ns", "direct_px_ns", "cube_px_ns", "tap_ns", "texel_ns", "rebuild_ms")


def inputs(record: dict, res: tuple[int, int]) -> dict | None:
    """What a pilot's record (manifest `env.auto`) says of its scene's frame cost: the
    frame's (width, height), the layers' pixel share, the direct lookup's boxes per
    sample at each SSAA, the cubes redrawn a frame (None: no pilot measured)."""
    p = record.get("pilot")
    if not p:
        return None
    return {"res": list(res), "shown": p["shown"], "boxes": p["boxes"], "redrawn": p["redrawn"]}


def rows(verify: list[dict], oracle: list[dict]) -> list[dict[str, Any]]:
    """(scene, mode, face_size, ssaa, frame_ms, inputs) of every swept setting whose
    scene has the pilot's inputs (from its auto row at the default tolerance)."""
    inputs: dict[str, dict] = {}
    for r in verify:
        if r.get("setting") == "auto" and r.get("pilot") and r["case"] not in inputs:
            inputs[r["case"]] = r["pilot"]
    for r in oracle:
        if r.get("pilot"):
            inputs.setdefault(r["scene"], r["pilot"])
    out = []
    for r in [*(v for v in verify if v.get("setting") == "sweep"), *oracle]:
        name = r.get("case") or r.get("scene")
        if name in inputs:
            out.append(
                {
                    **{k: r[k] for k in ("mode", "face_size", "ssaa", "frame_ms")},
                    "scene": name,
                    "inputs": inputs[name],
                }
            )
    return out


def _features(r: dict) -> list[float]:
    """The row's terms in Cost.ms, per coefficient of NAMES (ms per unit): Cost.ms is
    linear in them, so each is Cost.ms with that coefficient 1 and the others 0."""
    p = r["inputs"]
    w, h = p["res"]
    c = Candidate(r["mode"], r["face_size"], r["ssaa"])
    taps = max(p["boxes"][str(c.ssaa)] - p["shown"], 0.0) if c.mode == "direct" else 0.0
    units = (Cost(**{n: float(n == m) for n in NAMES}) for m in NAMES)
    return [u.ms(c, w, h, p["redrawn"], p["redrawn"] > 0, taps, p["shown"]) for u in units]


def _design(rs: list[dict]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    scenes = list(dict.fromkeys(r["scene"] for r in rs))
    x = np.array([_features(r) + [float(r["scene"] == s) for s in scenes] for r in rs])
    return x, np.array([r["frame_ms"] for r in rs], float), scenes


def fit(rs: list[dict]) -> dict[str, Any] | None:
    """The fitted coefficients (NAMES) and their median relative error over `rs`, or
    None with too few rows."""
    if len(rs) < 2 * len(NAMES):
        return None
    x, y, scenes = _design(rs)
    c, _ = nnls(x / y[:, None], np.ones_like(y))  # relative residuals: a 7 ms row counts
    cost = {n: round(float(v), 3) for n, v in zip(NAMES, c)}
    return {"cost": cost, "error": _error(x, y, c), "rows": len(rs), "scenes": len(scenes)}


def error(rs: list[dict], cost: Cost) -> float | None:
    """Median |predicted / measured - 1| of `cost` over `rs`, each scene's fixed cost
    fitted to it (the median of its rows' remainders)."""
    if not rs:
        return None
    x, y, scenes = _design(rs)
    c = np.array([getattr(cost, n) for n in NAMES])
    rest = y - x[:, : len(NAMES)] @ c
    fixed = np.array([np.median(rest[x[:, len(NAMES) + i] > 0]) for i in range(len(scenes))])
    return _error(x, y, np.concatenate([c, fixed]))


def _error(x: np.ndarray, y: np.ndarray, c: np.ndarray) -> float:
    return round(float(np.median(np.abs(x @ c / y - 1.0))), 4)


def markdown(
    rs: list[dict], used: dict | None, fitted: dict[str, Any] | None, written: bool
) -> list[str]:
    """The report's section on the frame-time model: `used`, the coefficients this run's
    pilots ordered by, and `fitted`, this run's fit."""
    if not rs or fitted is None or used is None:
        return []
    err = error(rs, Cost(**used)) or 0.0
    cells = lambda c: ", ".join(f"{n} {c[n]:g}" for n in NAMES)
    return [
        "## The pilot's frame-time model (`quality/model.json` cost)",
        "",
        f"What orders the pilot's candidates (quality.choose.Cost: ns per shaded sample, per "
        f"sample and layer looked up directly or in a cube, per further box of the direct "
        f"lookup (quality.boxes), per cube texel redrawn, ms per redraw), against "
        f"{len(rs)} swept settings' ms/frame of {fitted['scenes']} scenes of this run, each "
        f"scene's fixed cost its own. In use: {cells(used)}: median error "
        f"**{err * 100:.1f} %**. Fitted on this run: {cells(fitted['cost'])}: "
        f"{fitted['error'] * 100:.1f} % (the fit minimises the squares of the relative "
        "errors, not their median)"
        + (" (written into model.json: `--fit-cost`)." if written else "."),
        "",
    ]

"""The bench report's accuracy part: the error model's fit, the held-out verification
(predicted against measured, where the model is loose) and what the automatic defaults
cost against today's (speed against error, with each case's Pareto front)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..constants import TOLERANCE
from ..quality.model import CAP
from . import cel_fit
from .accuracy import AT_FLOOR, FIT_CASES, VERIFY_CASES, oracle_rows
from .pareto import pareto


def _setting(r: dict) -> str:
    env = f"cube {r['face_size']}" if r["mode"] == "cube" else "direct"
    return env + (f", SSAA {r['ssaa']}" if r["ssaa"] > 1 else "")


def tol_of(r: dict) -> str:
    """The row's tolerance (1/255), blank for a fixed setting (no tolerance asked)."""
    return f"{r['tolerance']:.2f}" if r.get("tolerance") is not None else ""


def _case(name: str):
    return next(c for c in FIT_CASES + VERIFY_CASES if c.name == name)


def markdown(result: dict, has_plot: bool) -> list[str]:
    """The accuracy sections of the report (lines of Markdown)."""
    L: list[str] = []
    mod = result.get("model")
    if mod:
        c = mod["coefficients"]
        fr = mod.get("fit_ratio_predicted_over_measured", {})
        L += [
            "## Error model (`env: auto`, `aa: auto`)",
            "",
            "`tsuya.quality` predicts, for a scene and a setting (env mode, cube face size, "
            "SSAA factor), the p99.9 of |GL − reference| over the interior pixels a highlight "
            "touches (all of them where the layer has a background image): `a0 + a · (E_s + "
            "E_t) + a_border · B`, plus the cel terminator's term where a material's lit and "
            "shade differ (below). E along each texture axis is the texture's own detail "
            "(`quality.sharpness`, measured once per texture and block of it: the largest "
            "difference between K point lookups, each blurred by b texels, and the box the "
            "reference averages, over σ texels), read where the footprint lies in the texture "
            "and at the pixel's footprint σ; B is the same for the border's step to "
            "transparent (a highlight whose edge texels are not). σ comes from the scene: the "
            "mesh's lookup curvature times the world size of a pixel, both screen axes "
            "carried through the lookup (×2 for `reflect`, growing toward the silhouette, the "
            "view ray's turn in perspective), the lat-long stretch near a pole (a footprint "
            "holding a pole holds a whole row), the footprint (w, h), for every frame's keyed "
            "position (and camera, in world space), at the worst of a grid across the "
            "footprint and the interior's rim. K is the SSAA factor, times the boxes a direct "
            "lookup splits its footprint into (and near a pole the parts it splits the "
            "pixel into first, as the cube's pole texels are); b the cube texel "
            "(`phi_cube` · 2/S rad) or the mip level read beyond the split (`phi_mip`). "
            "Coefficients: "
            + ", ".join(f"{k} = {v:.4g}" for k, v in c.items())
            + f". Fitted on: {mod.get('fitted_on', '?')}, in log space with an under-"
            "prediction weighed 3× an over-prediction, then each mode's coefficient scaled "
            f"until no fit point under the model's cap ({CAP * 255:.0f}/255: a looser "
            "tolerance is taken as the cap) lies above its prediction, but for points at their "
            f"scene's own floor (within {AT_FLOOR}× of the best any setting of it measured: "
            "what no setting changes); only the settings `auto` may take are fitted (cube "
            "faces from a quarter of the frame's short side: below that a texel spans several "
            "pixels and its blur is the whole error)"
            + (
                f" (predicted / measured over the fit points: min {fr['min']}, median "
                f"{fr['median']}, 90th percentile {fr['p90']}, max {fr['max']}; cube median "
                f"{fr['cube']['median']}, direct median {fr['direct']['median']})."
                if fr and "cube" in fr
                else "."
            )
            + " The model chooses where nothing can be measured: a preview's draft (the "
            "cheapest cube predicted within 12/255), and a job whose highlights show in none "
            "of the pilot frames. Everywhere else the pilot (rendering.pilot) measures the "
            "settings in the order of their cost (`quality/model.json`'s) and takes the first "
            f"within `env.tolerance` (default {TOLERANCE * 255:.1f}/255): the held-out table "
            "below shows its bound against the float64 reference.",
            "",
        ]
    fit_rows = result.get("fit_rows")
    if fit_rows:
        by: dict[str, list[float]] = {}
        for r in fit_rows:
            by.setdefault(r["case"], []).append(r["predicted"] / max(r["p999_hl"], 0.25))
        L += [
            "### Fit points (predicted / measured, per scene over its settings grid)",
            "",
            "| scene | texture | settings | min | median | max |",
            "|---|---|---|---|---|---|",
        ]
        for name, ratios in by.items():
            ratios = sorted(ratios)
            L.append(
                f"| {name} | {_case(name).texture} | {len(ratios)} | {ratios[0]:.2f} | "
                f"{ratios[len(ratios) // 2]:.2f} | {ratios[-1]:.2f} |"
            )
        L.append("")
    if mod and mod.get("cel_fit"):
        fit_c = mod["cel_fit"]
        cel = {
            "a_cel": mod["coefficients"]["a_cel"],
            "ratio": fit_c["ratio_predicted_over_measured"],
        }
        L += cel_fit.markdown(cel, fit_c["rows"])
    ver = result.get("verify")
    if ver:
        L += _verification(ver, has_plot)
    return L


def _verification(ver: list[dict], has_plot: bool) -> list[str]:
    L = [
        "## Held-out verification: the automatic settings on scenes the model never saw",
        "",
        "Each case is the analytic sphere (γ 1, a uniform diffuse, so the error is the "
        "highlight's) at 128² (the smooth bumps at 256² and 512²), a 6-frame keyed sequence "
        "(the keys move the highlight: along u over a constant background a cube turns "
        "at lookup instead of being redrawn), "
        "measured against the float64 reference (16×16 samples per pixel, 8×8 "
        "for the smooth 512² bump: at 8×8 the reference's own sampling error on a sharp edge "
        "is about 1.5/255). Errors in 1/255 of linear RGBA: **p99.9** what `env.tolerance` "
        "bounds, the highlight AOV's error over the interior pixels a highlight touches in "
        "all 6 frames, pooled, a pixel's error its largest channel's (as the pilot measures: "
        "about 1.25× the beauty's error here, where the highlight's alpha over the "
        "diffuse cancels part of it); **max** and **RMSE** of frame 0's beauty over all "
        "interior pixels (the accuracy goal). *today*: the old defaults (cube 128, what the old model chose for "
        "all of these, no AA). ★: on the case's Pareto front (no other row of the case both "
        "faster and more accurate).",
        "",
        "| case | lookup, space, projection | tolerance | setting | predicted | p99.9 | max | RMSE | within | decided by | ms/frame | × today |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    cases: dict[str, list[dict]] = {}
    for r in ver:
        if r["setting"] != "sweep":
            cases.setdefault(r["case"], []).append(r)
    loose, seen = [], set()
    for name, rs in cases.items():
        c = _case(name)
        front = pareto(rs, x="frame_ms", y="p999_hl")
        today = next((r for r in rs if r["setting"] == "today"), None)
        for i, r in enumerate(rs):
            auto = r["setting"] == "auto"
            within = (
                "yes" if auto and r["p999_hl"] <= r["tolerance"] else ("**no**" if auto else "")
            )
            x_today = f"{r['frame_ms'] / today['frame_ms']:.2f}" if today and auto else ""
            L.append(
                f"| {name} | {c.lookup}, {c.space}, {c.projection[:5]} | "
                f"{tol_of(r)} | {'★ ' if i in front else ''}{'auto: ' if auto else 'today: '}{_setting(r)} | "
                f"{r.get('predicted', float('nan')):.2f} | {r['p999_hl']:.2f} | {r['max_int']:.2f} | "
                f"{r['rmse_int']:.3f} | {within} | {r.get('deciding') or ('pilot' if auto else '')} | {r['frame_ms']:.1f} | {x_today} |"
            )
            if auto and r["p999_hl"] > 0 and (name, _setting(r)) not in seen:
                seen.add((name, _setting(r)))  # one row per case and setting
                loose.append((r["predicted"] / r["p999_hl"], name, r))
    L.append("")
    if has_plot:
        L += ["![accuracy: time against error](accuracy.png)", ""]
    if loose:
        loose.sort(key=lambda t: t[0])
        med = loose[len(loose) // 2][0]
        under = [t for t in loose if t[0] < 1.0]
        L += [
            "### The bound against the measurement",
            "",
            "`predicted` is the pilot's (rendering.pilot): its candidates measured on three of "
            "the frames against the renderer converged at 8×8 samples a pixel, plus that "
            "render's own error (what SSAA 4 measures against it); `p99.9` is against the "
            "float64 reference. "
            f"Predicted / measured over the automatic rows: median **{med:.2f}** (target ≤ 1.5), "
            f"from {loose[0][0]:.2f} ({loose[0][1]}) to {loose[-1][0]:.2f} ({loose[-1][1]}); "
            f"{len(under)} of {len(loose)} under the measurement"
            + (
                f", by at most {max(t[2]['p999_hl'] - t[2]['predicted'] for t in under):.2f}/255"
                if under
                else ""
            )
            + ". The loosest rows:",
            "",
        ]
        for ratio, name, r in loose[::-1][:3]:
            L.append(
                f"- **{name}** ({_setting(r)}): predicted {r['predicted']:.2f}, measured "
                f"{r['p999_hl']:.2f} (×{ratio:.2f})."
            )
        L.append("")
    L += _oracle(ver)
    return L


def _oracle(ver: list[dict]) -> list[str]:
    """The table of auto's choice against the oracle (accuracy.oracle_rows)."""
    rows = oracle_rows(ver)
    if not rows:
        return []
    L = [
        "### Auto against the oracle (default tolerance)",
        "",
        "Every setting `auto` may take, rendered in the same run (the same 6-frame job, "
        "steady-state ms/frame) and measured as above (the highlight AOV over all 6 frames "
        "against the float64 reference); the oracle is the cheapest of them within the tolerance. Auto's time is its setting's "
        "row of the same sweep, so the ratio compares two times of one pass.",
        "",
        "| case | auto | auto p99.9 | auto ms | oracle | oracle p99.9 | oracle ms | auto / oracle |",
        "|---|---|---|---|---|---|---|---|",
    ]
    ratios = []
    for o in rows:
        a, b = o["auto"], o["oracle"]
        if b is None:
            L.append(
                f"| {o['case']} | {_setting(a)} | {a['p999_hl']:.2f} | {a['frame_ms']:.1f} | "
                f"none of {o['swept']} within | | | |"
            )
            continue
        ratios.append(o["ratio"])
        L.append(
            f"| {o['case']} | {_setting(a)} | {a['p999_hl']:.2f} | {a['frame_ms']:.1f} | "
            f"{_setting(b)} | {b['p999_hl']:.2f} | {b['frame_ms']:.1f} | {o['ratio']:.2f} |"
        )
    if ratios:
        within = sum(r <= 1.2 for r in ratios)
        L += [
            "",
            f"Auto / oracle: median {float(np.median(ratios)):.2f}, max {max(ratios):.2f}; "
            f"{within} of {len(ratios)} cases within 1.2× (target: all).",
        ]
    return [*L, ""]


def plot(path: Path, ver: list[dict]) -> bool:
    """Frame time against p99.9 for every verification row, today's and auto's."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(8, 5.5), dpi=110)
    for setting, mk in (("today", "x"), ("auto", "o")):
        pts = [r for r in ver if r["setting"] == setting]
        ax.scatter(
            [r["frame_ms"] for r in pts],
            [max(r["p999_hl"], 0.05) for r in pts],
            marker=mk,
            label=setting,
            alpha=0.8,
        )
    rows_by: dict[str, list[dict[str, Any]]] = {}
    for r in ver:
        rows_by.setdefault(r["case"], []).append(r)
    for rs in rows_by.values():
        rs = sorted(rs, key=lambda r: r["frame_ms"])
        ax.plot(
            [r["frame_ms"] for r in rs], [max(r["p999_hl"], 0.05) for r in rs], lw=0.5, color="grey"
        )
    ax.axhline(4.0, color="crimson", lw=1, ls="--", label="4/255")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("frame time, ms (128², steady state)")
    ax.set_ylabel("p99.9 of the highlight's error, 1/255 (linear)")
    ax.set_title("Held-out cases: automatic settings against today's defaults")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True

"""The bench report: Markdown, CSV and a time-against-error plot with the Pareto front."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from . import accuracy_report, character, compare_speed, cost_fit, editor_live, oracle, previews
from .pareto import pareto
from .tolerances import TOLERANCE_MIN_FACE, TOLERANCES, TOLERANCES_HEAD

COLUMNS = [
    "group",
    "scene",
    "triangles",
    "res",
    "env",
    "face_size",
    "aa",
    "frames",
    "frame_ms",
    "fps",
    "env_ms",
    "draw_ms",
    "readback_ms",
    "encode_ms",
    "cube_rebuilds",
    "rmse_int",
    "p999_int",
    "max_int",
    "rmse_sil",
    "p999_sil",
    "max_sil",
    "rmse8_int",
    "p999_8_int",
    "max8_int",
    "rmse8_sil",
    "p999_8_sil",
    "max8_sil",
    "interior_px",
    "ref_ss",
    "peer",
    "round",
    "p95_ms",
    "rss_mb_after",
    "rss_growth_mb",
]


def _f(v, nd=1):
    if v is None or v == "":
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _table(rows, cols, heads, fmt):
    out = ["| " + " | ".join(heads) + " |", "|" + "|".join("---" for _ in heads) + "|"]
    for r in rows:
        out.append("| " + " | ".join(_f(r.get(c), fmt.get(c, 1)) for c in cols) + " |")
    return "\n".join(out)


ERR_FMT = {
    "p999_int": 4,
    "rmse_int": 5,
    "max_int": 3,
    "rmse_sil": 4,
    "p999_sil": 3,
    "p999_8_int": 1,
    "max8_int": 1,
    "p999_8_sil": 1,
    "rmse8_int": 2,
}
SPEED_COLS = [
    "triangles",
    "res",
    "env",
    "aa",
    "frame_ms",
    "fps",
    "env_ms",
    "draw_ms",
    "readback_ms",
    "encode_ms",
]
SPEED_HEADS = ["tris", "res", "env", "AA", "ms/frame", "fps", "env", "draw", "readback", "encode"]
ERR_COLS = [
    "rmse_int",
    "p999_int",
    "max_int",
    "rmse_sil",
    "p999_sil",
    "p999_8_int",
    "max8_int",
    "p999_8_sil",
]
ERR_HEADS = [
    "RMSE int",
    "p99.9 int",
    "max int",
    "RMSE sil",
    "p99.9 sil",
    "p99.9 int (8-bit)",
    "max int (8-bit)",
    "p99.9 sil (8-bit)",
]


def plot(path: Path, rows: list[dict]) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    sweep = [r for r in rows if r["group"] == "sweep"]
    fig, ax = plt.subplots(figsize=(8, 5.5), dpi=110)
    markers = {"none": "o", "msaa4": "s", "ssaa2": "^"}
    for aa, mk in markers.items():
        pts = [r for r in sweep if r["aa"] == aa]
        if not pts:
            continue
        ax.scatter(
            [r["frame_ms"] for r in pts],
            [r["p999_int"] for r in pts],
            marker=mk,
            s=40,
            label=f"AA {aa}",
            alpha=0.8,
        )
        for r in pts:
            ax.annotate(
                r["env"].replace("cube", "c"),
                (r["frame_ms"], r["p999_int"]),
                fontsize=7,
                xytext=(3, 3),
                textcoords="offset points",
            )
    front = sorted((sweep[i] for i in pareto(sweep)), key=lambda r: r["frame_ms"])
    if front:
        ax.step(
            [r["frame_ms"] for r in front],
            [r["p999_int"] for r in front],
            where="post",
            color="crimson",
            lw=1.5,
            label="Pareto front",
        )
        ax.scatter(
            [r["frame_ms"] for r in front],
            [r["p999_int"] for r in front],
            s=120,
            facecolors="none",
            edgecolors="crimson",
        )
    res = sweep[0]["res"] if sweep else "?"
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("frame time, ms (steady state, EXR half ZIP + PNG written)")
    ax.set_ylabel("error p99.9, interior pixels (linear RGBA)")
    ax.set_title(f"Tsuya, sphere scene {res}²: time against error vs the float64 reference")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def write(out: Path, result: dict) -> None:
    rows = result["rows"]
    name = "benchmarks" if not result["quick"] else "bench-quick"
    with open(out / f"{name}.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
    has_plot = plot(out / f"{name}.png", rows)
    has_acc = bool(result.get("verify")) and accuracy_report.plot(
        out / "accuracy.png", result["verify"]
    )
    (out / f"{name}.json").write_text(json.dumps(result, indent=1, default=str) + "\n")
    (out / f"{name}.md").write_text(markdown(result, name, has_plot, has_acc))


def _median_row(rows: list[dict]) -> dict | None:
    """The row of median frame time (the lower middle of an even count), or None."""
    if not rows:
        return None
    return sorted(rows, key=lambda r: r["frame_ms"])[(len(rows) - 1) // 2]


def _group(rows, g):
    return [r for r in rows if r["group"] == g]


def markdown(result: dict, name: str, has_plot: bool, has_acc_plot: bool = False) -> str:
    m = result["machine"]
    rows = result["rows"]
    gl = m["gl"]
    L = [
        f"# Benchmarks{' (quick)' if result['quick'] else ''}",
        "",
        f"Generated by `tsuya bench{' --quick' if result['quick'] else ''}` on {m['date']} in "
        f"{result['seconds']:.0f} s. **Machine:** {m['cpu']}, {m['cores']} cores, Python {m['python']}, "
        f"{m['os']}. **GL:** `{gl.get('GL_RENDERER')}`, `{gl.get('GL_VERSION')}` ({gl.get('backend')}), "
        f"moderngl {gl.get('moderngl')}, LP_NUM_THREADS {m['LP_NUM_THREADS']}.",
        "",
        *([result["note"], ""] if result.get("note") else []),
        *(
            [
                "**GPU:** none. Mesa llvmpipe rasterises on the CPU cores above; no GPU "
                "machine was lent to the sessions that ran this bench, so no GPU figures "
                "stand beside these yet.",
                "",
            ]
            if "llvmpipe" in str(gl.get("GL_RENDERER"))
            else []
        ),
        "Every row renders a turntable job through the real batch (`render_job`: the keys move "
        "the highlight every frame; a move along u over a constant background turns the cube "
        "at lookup, any other redraws it, as `cube_rebuilds` in the CSV counts; half EXR ZIP "
        "beauty + 8-bit PNG written by the writer thread, SHA-256 and manifest included). "
        "**ms/frame** is the steady-state "
        "wall time per frame (the first frame, which compiles shaders and uploads, is excluded); "
        "env / draw / readback / encode are per-frame medians of the parts (encode runs in the "
        "writer thread, overlapped with the next frame's render, so the parts add up to more "
        "than ms/frame). Errors are of frame 0's files against the float64 reference "
        "(`method.reference`: the analytic sphere, or ray casting for the head mesh, "
        "`ref_ss`² samples per pixel): |Δ| over all RGBA channels, linear premultiplied from "
        "the EXR, and in 8-bit sRGB steps (the PNG over black); **int** = interior pixels (fully "
        "covered, not next to a partly covered one), **sil** = silhouette (the other covered "
        "pixels). Run-to-run noise of the times is ±15-30 %: compare ratios within one run.",
        "",
    ]
    prs = _group(rows, "peers")
    # each peer's median row (absent: no rows of it)
    medians = {
        k: _median_row([r for r in prs if r.get("peer") == k])
        for k in ("tsuya", "floor", "pyrender")
    }
    pe = {k: m for k, m in medians.items() if m is not None}
    if pe.get("tsuya"):
        t = pe["tsuya"]
        n_rounds = len({r.get("round", 0) for r in prs})
        L += [
            "## Peers, same mesh, resolution and camera path",
            "",
            f"Sphere, {t['triangles']} triangles, {t['res']}², {t['frames']} frames. Tsuya runs the full "
            "method (cel + one highlight layer + dynamic cube 256, "
            f"{t.get('cube_rebuilds', '?')} redraw(s) in {t['frames']} frames, EXR half ZIP "
            "beauty + PNG). The floor draws the same mesh with a constant-colour shader, reads it back "
            "(half + RGBA8) and encodes it exactly as Tsuya does (`io.frames.write_frame`, writer "
            "thread, two slots). pyrender: `OffscreenRenderer` (EGL, 4× MSAA, PBR, colour + depth "
            "readback), PNG with the same writer settings, one frame after another, in a child process. "
            f"The three ran in {n_rounds} interleaved round(s); the table shows each one's median round.",
            "",
            "| renderer | ms/frame | fps | draw | encode |",
            "|---|---|---|---|---|",
        ]
        for k in ("tsuya", "floor", "pyrender"):
            if pe.get(k):
                r = pe[k]
                L.append(
                    f"| {k} | {r['frame_ms']:.1f} | {r['fps']:.2f} | {_f(r.get('draw_ms'))} | "
                    f"{_f(r.get('encode_ms'))} |"
                )
        L.append("")

        def per_round(other, f):
            by = {r.get("round", 0): r for r in prs if r.get("peer") == other}
            xs = [
                f(r, by[r.get("round", 0)])
                for r in prs
                if r.get("peer") == "tsuya" and r.get("round", 0) in by
            ]
            return f" (rounds: {', '.join(f'{x:.2f}' for x in xs)})" if len(xs) > 1 else ""

        if pe.get("floor"):
            L.append(
                f"- Tsuya / floor frame time: **{t['frame_ms'] / pe['floor']['frame_ms']:.2f}×** "
                "(target ≤ 1.3×)" + per_round("floor", lambda a, b: a["frame_ms"] / b["frame_ms"])
            )
        if pe.get("pyrender"):
            L.append(
                f"- Tsuya fps / pyrender fps: **{t['fps'] / pe['pyrender']['fps']:.2f}×** (target ≥ 3×)"
                + per_round("pyrender", lambda a, b: a["fps"] / b["fps"])
            )
        else:
            L.append("- pyrender: not installed or failed, no ratio")
        L.append("")
    L += character.markdown(rows)
    for pv in _group(rows, "preview"):
        L += [
            "## Warm preview (256², cached mesh)",
            "",
            f"The service's preview path in process (`rendering.live.LiveRenderer.frame` + `encode_png`, "
            f"what `POST /v1/preview` runs; the HTTP layer is measured under load by "
            f"tests/api/test_load.py): the {pv['triangles']}-triangle sphere, face size {pv['env']}, "
            f"{pv['frames']} requests with new angles each, the first (build, {pv['first_ms']:.0f} ms) "
            f"excluded. From request to PNG bytes: **p50 {pv['frame_ms']:.1f} ms**, p95 "
            f"{pv['p95_ms']:.1f} ms (target p50 ≤ 30 ms).",
            "",
        ]
    L += previews.markdown(rows)
    L += editor_live.markdown(rows)
    sweep = _group(rows, "sweep")
    if sweep:
        front = pareto(sweep)
        if has_plot:
            L += [f"![time against error]({name}.png)", ""]
        L += [
            f"## Sphere sweep ({sweep[0]['res']}², {sweep[0]['triangles']} triangles)",
            "",
            "Pareto-optimal rows (no other row is both faster and more accurate) are marked ★.",
            "",
            _table(
                [dict(r, env=("★ " if i in front else "") + r["env"]) for i, r in enumerate(sweep)],
                SPEED_COLS + ERR_COLS,
                SPEED_HEADS + ERR_HEADS,
                ERR_FMT,
            ),
            "",
        ]
    for g, title in (
        ("tess", "Tessellation (512², cube 256, AA none)"),
        ("res", "Resolution"),
        ("head", "Head mesh (bumpy hair cap, γ 0.9; ray-cast reference)"),
        ("auto", "The defaults on the bench scenes (`env` and `aa` auto)"),
    ):
        gr = _group(rows, g)
        if gr:
            L += [
                f"## {title}",
                "",
                _table(gr, SPEED_COLS + ERR_COLS, SPEED_HEADS + ERR_HEADS, ERR_FMT),
                "",
            ]
    L += oracle.markdown(result.get("oracle") or [], result.get("startup"))
    cf = result.get("cost_fit") or {}
    L += cost_fit.markdown(
        cf.get("rows") or [], cf.get("used"), cf.get("fitted"), bool(cf.get("written"))
    )
    L += accuracy_report.markdown(result, has_acc_plot)
    sc = [r for r in rows if r["group"] in ("frames", "tris", "scale_res")]
    if sc:
        L += [
            "## Scaling (cube 256, AA none, no error measured)",
            "",
            _table(
                sc,
                [
                    "group",
                    "triangles",
                    "res",
                    "frames",
                    "frame_ms",
                    "fps",
                    "draw_ms",
                    "encode_ms",
                    "rss_mb_after",
                    "rss_growth_mb",
                ],
                [
                    "sweep",
                    "tris",
                    "res",
                    "frames",
                    "ms/frame",
                    "fps",
                    "draw",
                    "encode",
                    "RSS MB after",
                    "RSS growth MB",
                ],
                {},
            ),
            "",
        ]
    L += compare_speed.markdown(rows)
    L += [
        "## Tolerances checked by `tsuya bench --quick` (tests/test_bench.py)",
        "",
        f"Interior pixels, linear RGBA (RMSE, p99.9); cube faces ≥ {TOLERANCE_MIN_FACE}. Speed is reported, "
        "never asserted.",
        "",
        "| env | AA | RMSE | p99.9 |",
        "|---|---|---|---|",
    ]
    for (mode, aa), (r_, p_) in TOLERANCES.items():
        L.append(f"| {mode} (sphere) | {aa} | {r_} | {p_} |")
    for aa, (r_, p_) in TOLERANCES_HEAD.items():
        L.append(f"| any (head mesh) | {aa} | {r_} | {p_} |")
    L.append("")
    return "\n".join(L)

"""The key editor's live update on a real avatar: Godette at 384², her hair band dragged.

Measured as the editor serves a drag, less HTTP: `web.editor.Editor.render` from the
page's state to PNG bytes (state -> job spec -> `spec.parse_spec` -> the built scene from
the live cache -> cube update and draw -> readback -> PNG), the band's position new on
every request (so the cube is redrawn every time), the first request (the build)
excluded; and the click that picks a piece (`Editor.pick`: a CPU ray cast). Godette is
read in place (`../shared/assets` beside the checkout, or `TSUYA_GODETTE`); without her
the row is left out and the report says why.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np

from ..rendering.live import LiveRenderer

HAIR, EYE = [2, 34, 35, 36], [41]  # her hair cap and bangs, the buns; one eye (tsuya inspect)
RES = 384
TARGET_MS = 60


def godette_path() -> Path:
    env = os.environ.get("TSUYA_GODETTE")
    if env:
        return Path(env)
    root = Path(__file__).resolve().parents[3]  # the checkout
    return root.parent / "shared" / "assets" / "godette_vrm" / "Godette_vrm_v4.vrm"


def _state(sc: dict, override=None) -> dict:
    layers = []
    for sl, pieces in zip(sc["layers"], (HAIR, EYE)):
        pick = ("name", "gamma", "center", "proxy", "footprint", "intensity", "interpolation")
        lay = {k: sl[k] for k in pick} | {"v_range": sl["v_range"], "keys": sl["keys"]}
        layers.append(lay | {"position": sl["position"], "mask": {"pieces": pieces}})
    return {
        "view": sc["view"],
        "light": sc["light"],
        "camera": sc["camera"],
        "turn": "auto",
        "resolution": RES,
        "aa": "none",
        "env": {"mode": "cube", "face_size": "auto"},
        "layers": layers,
        "override": override,
    }


def measure(bench) -> dict | None:
    """Append the `editor` row to `bench.rows` (None, logged, where Godette is absent)."""
    # lazy: the editor and the service's settings need FastAPI and pydantic-settings (the
    # service extra), which `tsuya[bench]` does not install
    from ..settings import Settings
    from ..web.editor import Editor

    path = godette_path()
    if not path.is_file():
        bench.log(f"editor live: {path} not found (no ../shared beside the checkout); row left out")
        return None
    n = 12 if bench.quick else 60
    bench.log(f"editor live: Godette {RES}², {n} drag steps")
    folder = bench.work / "editor"
    ed = Editor(Settings(storage=folder), LiveRenderer(bench.engine))
    try:
        with open(path, "rb") as fh:
            sc = ed.create_upload("bench", {"mesh": (fh, path.name)})
        u0, v0 = sc["layers"][0]["position"]
        ms, infos = [], []
        for k in range(n + 1):
            t = k / n * 2 * math.pi
            ov = {"layer": 0, "u": u0 + 0.06 * math.sin(t), "v": v0 + 0.03 * math.cos(t)}
            t0 = time.perf_counter()
            _, info = ed.render(sc, _state(sc, ov))
            ms.append((time.perf_counter() - t0) * 1e3)
            infos.append(info)
        picks = []
        for x in np.linspace(0.3, 0.7, 5) * RES:
            t0 = time.perf_counter()
            ed.pick(sc, _state(sc), float(x), 0.3 * RES)
            picks.append((time.perf_counter() - t0) * 1e3)
    finally:
        ed.live.release()
    warm, parts = np.array(ms[1:]), infos[1:]
    med = lambda key: round(float(np.median([p[key] for p in parts])), 3)
    row = {
        "group": "editor",
        "scene": "godette",
        "triangles": sc["mesh_info"]["faces"],
        "res": RES,
        "env": f"auto{infos[-1]['face_size']}",
        "face_size": infos[-1]["face_size"],
        "aa": "none",
        "frames": n,
        "frame_ms": round(float(np.median(warm)), 3),
        "fps": round(1e3 / float(np.median(warm)), 2),
        "p95_ms": round(float(np.percentile(warm, 95)), 3),
        "first_ms": round(ms[0], 1),
        "env_ms": med("env_ms"),
        "draw_ms": med("draw_ms"),
        "readback_ms": med("readback_ms"),
        "encode_ms": med("encode_ms"),
        "cube_rebuilds": int(sum(p["cube_rebuilds"] for p in parts)),
        "rebuilds": int(sum(p["rebuilt"] for p in parts)),
        "pick_ms": round(float(np.median(picks)), 1),
    }
    bench.rows.append(row)
    bench.log(
        f"  editor live p50 {row['frame_ms']:.1f} ms, p95 {row['p95_ms']:.1f} ms, "
        f"pick {row['pick_ms']:.0f} ms"
    )
    return row


def markdown(rows: list[dict]) -> list[str]:
    """The report's section for the `editor` row (a line saying why where there is none)."""
    ed = [r for r in rows if r["group"] == "editor"]
    if not ed:
        return ["## Key editor, live (Godette)", "", "Not measured: Godette not found.", ""]
    r = ed[0]
    return [
        f"## Key editor, live (Godette, {r['res']}²)",
        "",
        f"A drag in the key editor on the shared Godette avatar ({r['triangles']} triangles, "
        f"MToon, outlines; a hair band on her hair and a sparkle in one eye, cube face "
        f"{r['env']}): `web.editor.Editor.render` from the page's state to PNG bytes, what "
        f"`POST /ui/api/scenes/ID/render` runs less HTTP, {r['frames']} steps with the band "
        f"moved each time (the cube redrawn each time), the first (build, "
        f"{r['first_ms']:.0f} ms) excluded, {r['rebuilds']} rebuilds after it. "
        f"**p50 {r['frame_ms']:.1f} ms**, p95 {r['p95_ms']:.1f} ms (target p50 ≤ "
        f"{TARGET_MS} ms); medians: cube {r['env_ms']:.1f}, draw {r['draw_ms']:.1f}, "
        f"readback {r['readback_ms']:.1f}, PNG {r['encode_ms']:.1f} ms. A click that picks "
        f"a piece (`Editor.pick`, a CPU ray cast): {r['pick_ms']:.0f} ms.",
        "",
    ]

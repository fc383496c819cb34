"""Auto against the oracle on the sample jobs, and what the choice costs at start-up.

Each sample job at its defaults (its `env` and `aa` taken out, at its own resolution; the
head and avatar jobs on the demo assets, Godette's where she is beside the checkout):
auto's choice (`rendering.pilot`, measured afresh), then every setting `auto` may take,
each rendered through the batch (FRAMES frames: steady-state ms/frame, the first apart)
and its highlight measured against the renderer converged at 8 x 8 samples a pixel on
CHECK_FRAMES frames (none the pilot measured but the first), the p99.9 over the interior pixels
the highlights touch, pooled (quality.measured). The oracle is the cheapest setting
within the tolerance; auto's time is its own setting's row of the same sweep.

Start-up: the choice on a cache miss (the pilot measures), a hit in a fresh process (cold:
the package's source digest and the scene's hashed for the key) and a hit again in the
same process (warm), on Godette (or the demo avatar); and a job with an 8192 x 8192
highlight texture at the defaults against the same job at a fixed setting, both through
the batch in fresh processes, first frame only, BIG_ROUNDS rounds, each pair in the
other order than the last (reading the 8192² PNG alone varies by seconds from one process
to the next): medians, and the median of the rounds' differences.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..demo import make_demo_assets, write_sample_jobs
from ..io.images import write_png
from ..quality.auto import RenderSettings, settings_for
from ..quality.choose import candidates
from ..quality.measured import aov_names, highlight_errors, interior, p999
from ..rendering import pilot
from ..rendering.frame import frame_inputs
from ..rendering.gpu_arrays import frame_arrays
from ..scene import build_scene
from ..sequence import frames as job_frames
from ..spec import Job, parse_spec
from . import character, cost_fit, measure

FRAMES = 4  # frames each swept setting renders (the first, which compiles, excluded)
CHECK_FRAMES = 8  # frames each setting is measured on, evenly spread (none of the pilot's but 0)
BIG_ROUNDS = 4  # rounds of the 8192² texture job at the defaults and fixed, alternating which first
JOBS = ("turntable", "light_sweep", "avatar_turntable", "godette_turntable")


def _sample_specs(folder: Path, jobs=JOBS) -> dict[str, dict]:
    """The sample jobs `jobs` at their defaults, by name, their files in `folder`."""
    make_demo_assets(folder / "assets")
    write_sample_jobs(folder)
    out = {}
    for name in jobs:
        p = folder / f"{name}.json"
        d = json.loads(p.read_text()) if p.is_file() else None
        if d is None and name.startswith("godette"):
            who, found = character.character_mesh(folder)
            if who != "godette":
                continue
            src = Path(__file__).resolve().parents[1] / "demo" / "jobs" / f"{name}.json"
            d = json.loads(src.read_text())
            d["mesh"]["path"] = str(found)
        if d is None:
            continue
        d.pop("env", None)
        d.pop("aa", None)
        out[name] = d
    return out


def check_frames(n: int, piloted: list[int]) -> list[int]:
    """CHECK_FRAMES of a job's n frames, evenly spread from the first, less those the pilot
    measured (but the first): a setting the pilot found within on its frames but over on
    others (a sparkle crossing an occlusion edge) counts as over."""
    spread = sorted({i * n // CHECK_FRAMES for i in range(min(n, CHECK_FRAMES))})
    return [f for f in spread if f == 0 or f not in piloted]


def _measure_setting(engine, job: Job, scene, st: RenderSettings, refs) -> float:
    """Pooled p99.9 (/255) of the setting's highlight against the converged frames."""
    fis = [frame_inputs(job, scene, job_frames(job.spec)[f]) for f in refs]
    got = frame_arrays(scene, engine, st, fis)
    return p999([highlight_errors(g, r, m) for g, (r, m) in zip(got, refs.values())])


def sweep(bench) -> list[dict[str, Any]]:
    """Per sample job: auto's choice and every setting it may take, timed and measured."""
    folder = bench.work / "oracle"
    specs = _sample_specs(folder)
    rows: list[dict[str, Any]] = []
    old = os.environ.get(pilot.CACHE_ENV)
    os.environ[pilot.CACHE_ENV] = "off"  # auto's choice measured afresh
    try:
        for name, own in specs.items():
            names = [h["name"] for h in own["highlights"]]
            d = {**own, "outputs": {"dir": "out", "exr": {"aovs": aov_names(names)}, "png": None}}
            job = parse_spec(d, folder, sandbox=False)
            scene = build_scene(job)
            t0 = time.perf_counter()
            with bench.engine.current():
                auto = pilot.choose(scene, bench.engine)
            miss_s = time.perf_counter() - t0
            conv = RenderSettings("direct", None, False, "ssaa", pilot.CONVERGED)
            n = len(job_frames(job.spec))
            check = check_frames(n, pilot.pilot_frames(scene))
            fis = [frame_inputs(job, scene, job_frames(job.spec)[f]) for f in check]
            conv_arrays = frame_arrays(scene, bench.engine, conv, fis)
            refs = {f: (r, interior(r, names)) for f, r in zip(check, conv_arrays)}
            sp = job.spec
            opts = candidates(sp.env.mode, sp.env.face_size, sp.aa.mode, None, min(sp.resolution))
            rec: dict[str, Any] = auto.auto or {}
            bench.log(
                f"oracle: {name}: auto {rec.get('mode')} {rec.get('face_size') or '-'} "
                f"SSAA {rec.get('ssaa')} (pilot {miss_s:.1f} s), sweeping {len(opts)} settings"
            )
            for c in opts:
                st = settings_for(sp, c)
                env = {"mode": c.mode} | ({"face_size": c.face_size} if c.face_size else {})
                aa = {"mode": st.aa} | ({"samples": st.samples} if st.aa != "none" else {})
                # the job as it is written (its own outputs), its first FRAMES frames
                timed = {**own, "env": env, "aa": aa}
                first = job.spec.outputs.first_frame
                picked = list(range(first, first + min(FRAMES, n)))
                out = f"out-{name}"
                r = measure.run_job(bench.engine, folder, timed, out, picked, sandbox=False)
                err = _measure_setting(bench.engine, job, scene, st, refs)
                rows.append(
                    {
                        "group": "oracle",
                        "scene": name,
                        "mode": c.mode,
                        "face_size": c.face_size,
                        "ssaa": c.ssaa,
                        "frame_ms": round(r["frame_ms"], 2),
                        "p999_hl": round(err, 3),
                        "tolerance": round(sp.env.tolerance * 255.0, 3),
                        "auto": (c.mode, c.face_size, c.ssaa)
                        == (rec.get("mode"), rec.get("face_size"), rec.get("ssaa")),
                        "predicted": round(rec.get("predicted_p999", float("nan")) * 255.0, 3),
                        "met": rec.get("met"),
                        "pilot_s": round(miss_s, 2),
                        "pilot": cost_fit.inputs(rec, (sp.resolution[0], sp.resolution[1]))
                        if rec
                        else None,
                    }
                )
    finally:
        if old is None:
            os.environ.pop(pilot.CACHE_ENV, None)
        else:
            os.environ[pilot.CACHE_ENV] = old
    return rows


def table(rows: list[dict]) -> list[dict]:
    """Per scene: auto's row, the oracle's (None: nothing within) and their ratio."""
    out = []
    for name in dict.fromkeys(r["scene"] for r in rows):
        rs = [r for r in rows if r["scene"] == name]
        a = next((r for r in rs if r["auto"]), None)
        ok = [r for r in rs if r["p999_hl"] <= r["tolerance"]]
        o = min(ok, key=lambda r: r["frame_ms"]) if ok else None
        ratio = a["frame_ms"] / o["frame_ms"] if a and o else None
        out.append({"scene": name, "auto": a, "oracle": o, "ratio": ratio, "swept": len(rs)})
    return out


_CHOOSE = """
import json, sys, time
t0 = time.perf_counter()
from tsuya.rendering import pilot
from tsuya.rendering.engine import shared
from tsuya.scene import build_scene
from tsuya.spec import parse_spec
from pathlib import Path
spec, base = json.loads(sys.argv[1]), Path(sys.argv[2])
e = shared().open()
scene = build_scene(parse_spec(spec, base, sandbox=False))
times = []
for _ in range(2):
    t = time.perf_counter()
    with e.current():
        st = pilot.choose(scene, e)
    times.append(time.perf_counter() - t)
print(json.dumps({"cold_s": times[0], "warm_s": times[1], "cached": st.auto["pilot"]["cached"]}))
"""

_FIRST = """
import json, sys, time
t0 = time.perf_counter()
import tsuya
m = tsuya.render(tsuya.load_job(json.loads(sys.argv[1]), base=sys.argv[2]), frames=[1],
                 out=sys.argv[3])
e = m["env"]
ssaa = e["aa"]["samples"] if e["aa"]["mode"] == "ssaa" else 1
pl = e.get("auto", {}).get("pilot", {})
choice = pl["seconds"] - pl.get("handed_s", 0.0) if "seconds" in pl else None
print(json.dumps({"wall_s": time.perf_counter() - t0, "mode": e["mode"],
                  "face_size": e.get("face_size"), "ssaa": ssaa, "choice_s": choice}))
"""


def _child(code: str, *args: str, env: dict | None = None) -> dict:
    r = subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, **(env or {})},
    )
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return dict(json.loads(r.stdout.strip().splitlines()[-1]))


def startup(bench) -> dict[str, Any]:
    """The choice's start-up on the character job, and an 8192² texture's (module docstring)."""
    folder = bench.work / "startup"
    specs = _sample_specs(folder, ("turntable", "avatar_turntable", "godette_turntable"))
    name = "godette_turntable" if "godette_turntable" in specs else "avatar_turntable"
    cache = folder / "cache"
    env = {pilot.CACHE_ENV: str(cache)}
    spec = json.dumps(specs[name])
    miss = _child(_CHOOSE, spec, str(folder), env=env)  # cold cache: the pilot measures
    hit = _child(_CHOOSE, spec, str(folder), env=env)  # a fresh process, the entry on disk
    out: dict[str, Any] = {
        "scene": name,
        "miss_s": round(miss["cold_s"], 3),
        "hit_cold_s": round(hit["cold_s"], 3),
        "hit_warm_s": round(hit["warm_s"], 3),
        "hit": bool(hit["cached"]),
    }
    big = folder / "big.png"
    yy, xx = np.mgrid[0:8192, 0:8192].astype(np.float32) / 8192.0
    disc = (np.hypot(xx - 0.5, yy - 0.5) < 0.3).astype(np.uint8) * 255
    write_png(big, np.dstack([disc, disc, disc, disc]))
    del yy, xx
    d = json.loads((folder / "turntable.json").read_text())
    d["highlights"] = [{**d["highlights"][0], "texture": str(big)}]
    d["outputs"] = {"dir": "out", "exr": None, "png": {"bits": 8}}
    d.pop("env", None)
    d.pop("aa", None)
    fixed = {**d, "env": {"mode": "direct"}, "aa": {"mode": "ssaa", "samples": 4}}
    off = {pilot.CACHE_ENV: "off"}
    walls: dict[str, list[float]] = {"auto": [], "fixed": []}
    choice: list[float] = []  # the pilot's own time in each auto round (its record)
    for k in range(BIG_ROUNDS):  # the first of a pair runs on the memory the last left
        pair = (("auto", d), ("fixed", fixed))
        for name, sp in pair if k % 2 == 0 else pair[::-1]:
            r = _child(_FIRST, json.dumps(sp), str(folder), str(folder / f"o_{name}"), env=off)
            walls[name].append(r["wall_s"])
            out[f"big_{name}_setting"] = _setting(r)
            if name == "auto":
                choice.append(r["choice_s"])
    diffs = [a - b for a, b in zip(walls["auto"], walls["fixed"])]
    out.update(
        big_auto_s=round(float(np.median(walls["auto"])), 2),
        big_fixed_s=round(float(np.median(walls["fixed"])), 2),
        big_added_s=round(float(np.median(diffs)), 2),
        big_rounds=[round(x, 2) for x in diffs],
        big_choice_s=round(float(np.median(choice)), 2),
    )
    bench.log(f"start-up: {json.dumps(out)}")
    return out


def markdown(rows: list[dict], start: dict | None) -> list[str]:
    """The report's sections: auto against the oracle per sample job, and start-up."""
    L: list[str] = []
    if rows:
        L += [
            "## Auto against the oracle on the sample jobs (defaults)",
            "",
            f"Each sample job with its `env` and `aa` taken out, at its own resolution: "
            f"auto's choice (the pilot, measured afresh), and every setting `auto` may take "
            f"rendered through the batch ({FRAMES} frames, steady-state ms/frame) and "
            f"measured against the renderer converged at 8×8 on {CHECK_FRAMES} frames evenly "
            "spread (of 24: 0, 3, 6, … 21; none of the pilot's 0, 8, 16 but the first) "
            "(pooled p99.9 of the highlight over the interior pixels it touches, /255). "
            "The oracle is the cheapest within the tolerance (3/255); auto's time is its "
            "setting's row of the same sweep.",
            "",
            "| job | auto | auto p99.9 | pilot's bound | met | auto ms | oracle | oracle p99.9 | oracle ms | auto / oracle | pilot s |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for t in table(rows):
            a, o = t["auto"], t["oracle"]
            if a is None:
                continue
            L.append(
                f"| {t['scene']} | {_setting(a)} | {a['p999_hl']:.2f} | {a['predicted']:.2f} | "
                f"{'yes' if a['met'] else '**no**'} | {a['frame_ms']:.1f} | "
                + (
                    f"{_setting(o)} | {o['p999_hl']:.2f} | {o['frame_ms']:.1f} | {t['ratio']:.2f}"
                    if o
                    else f"none of {t['swept']} within | | | "
                )
                + f" | {a['pilot_s']:.1f} |"
            )
        L += ["", "Every setting swept, per job (ms/frame, p99.9 /255):", ""]
        for name in dict.fromkeys(r["scene"] for r in rows):
            cells = [
                f"{_setting(r)}: {r['frame_ms']:.0f} ms, {r['p999_hl']:.2f}"
                for r in rows
                if r["scene"] == name
            ]
            L.append(f"- **{name}**: " + "; ".join(cells))
        L.append("")
    if start:
        L += [
            "## Start-up of the automatic settings",
            "",
            f"`rendering.pilot.choose` on {start['scene']} (its defaults): a cache miss (the "
            f"pilot measures) **{start['miss_s'] * 1e3:.0f} ms**; a hit in a fresh process "
            f"**{start['hit_cold_s'] * 1e3:.0f} ms** (target ≤ 400), again in that process "
            f"**{start['hit_warm_s'] * 1e3:.0f} ms** (target ≤ 150). An 8192² highlight "
            f"texture (the head turntable, first frame, fresh processes, cache off, "
            f"{len(start['big_rounds'])} rounds alternating which runs first, medians): at "
            f"the defaults ({start['big_auto_setting']}) {start['big_auto_s']:.1f} s, at "
            f"direct SSAA 4 fixed {start['big_fixed_s']:.1f} s: "
            f"{start['big_added_s']:+.1f} s (rounds: "
            f"{', '.join(f'{x:+.1f}' for x in start['big_rounds'])}: reading the "
            f"8192² PNG varies by seconds from process to process); the choice itself, "
            f"timed in the process (the pilot's record, less the textures' upload it hands "
            f"to the renderer, which the fixed setting pays too): **"
            f"{start['big_choice_s']:.1f} s** (target ≤ 2 s).",
            "",
        ]
    return L


def _setting(r: dict) -> str:
    env = "direct" if r["mode"] == "direct" else f"cube {r['face_size']}"
    return f"{env}, SSAA {r['ssaa']}"

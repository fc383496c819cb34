"""Previews at the defaults: what `tsuya.preview(job, frame, size=256)` and
`POST /v1/preview` cost on the head and on the character, warm, a new angle each time.

The jobs are the bench's head scene and its character job (bench/character.py: Godette
where she is beside the checkout, else the demo avatar) at 256², with `env` and `aa` left
at their defaults (`auto`: a preview draws a draft, docs/accuracy.md: the cube at the face
the error model predicts within 12/255, no supersampling), drawn by `rendering.live.LiveRenderer.frame` + `encode_png` as a preview
is, frame k of a 24-frame turntable for the k-th request (no cache can help), the first
request (the build and the settings' choice) apart.
"""

from __future__ import annotations

import time

import numpy as np

from ..rendering.live import LiveRenderer, encode_png
from ..sequence import FrameAngles
from ..sequence import frames as job_frames
from ..spec import Job, parse_spec
from . import character, workloads

RES = 256
TARGET_MS = 25  # p50, issue 18's target for a preview at the defaults


def timed(engine, job: Job, angles: list[FrameAngles]) -> dict:
    """Preview `job` once per angle, as a preview is drawn (`LiveRenderer.frame` +
    `encode_png`, from request to PNG bytes) on a fresh live renderer: the p50, fps and
    p95 of every request but the first (the build), the first's time and the cube's face
    size (None: direct)."""
    live = LiveRenderer(engine)
    ms: list[float] = []
    info: dict = {}
    try:
        for a in angles:
            t = time.perf_counter()
            png, info = live.frame(job, a)
            encode_png(png)
            ms.append((time.perf_counter() - t) * 1e3)
    finally:
        live.release()
    warm = np.array(ms[1:])
    return {
        "frame_ms": round(float(np.median(warm)), 3),
        "fps": round(1e3 / float(np.median(warm)), 2),
        "p95_ms": round(float(np.percentile(warm, 95)), 3),
        "first_ms": round(ms[0], 1),
        "face_size": info.get("face_size"),
    }


def _jobs(bench) -> dict[str, Job]:
    """The two preview jobs (name -> job), each in its own bench folder."""
    folder = bench.work / "preview_head"
    head = workloads.job_spec(
        folder, "head", RES, {"mode": "auto"}, {"mode": "auto"}, 24, exr=False
    )
    jobs = {"head": parse_spec(head, folder)}
    folder = bench.work / "character"
    character.write_textures(folder)
    who, found = character.character_mesh(folder)
    spec = character.job_spec(found, who, RES, 24)
    spec["mesh"] = {"path": str(found)}
    spec.pop("env")
    spec.pop("aa")
    spec["outputs"] = {"dir": "out", "name": "f", "png": {"bits": 8}}
    jobs[who] = parse_spec(spec, folder, sandbox=False)
    return jobs


def measure(bench) -> None:
    """Append a `preview_defaults` row per job to `bench.rows`."""
    n = 8 if bench.quick else 40
    for scene, job in _jobs(bench).items():
        angles = job_frames(job.spec)
        r = timed(bench.engine, job, [angles[k % len(angles)] for k in range(n + 1)])
        face = r.pop("face_size")
        row = {"group": "preview_defaults", "scene": scene, "res": RES, "frames": n}
        bench.rows.append(row | {"env": f"auto{face or ' direct'}", "aa": "auto"} | r)
        bench.log(f"  preview {scene} at the defaults: p50 {r['frame_ms']:.1f} ms")


def markdown(rows: list[dict]) -> list[str]:
    """The report's section (empty without its rows)."""
    pv = [r for r in rows if r["group"] == "preview_defaults"]
    if not pv:
        return []
    L = [
        f"## Previews at the defaults ({RES}², warm, a new angle each)",
        "",
        "`tsuya.preview` and `POST /v1/preview` as they draw a job whose `env` and `aa` are "
        "left at `auto`, a draft (the cube at the face the error model predicts within 12/255, "
        "no supersampling; docs/accuracy.md) (bench/previews.py): the head scene and the "
        "character job, frame k of "
        "a 24-frame turntable for request k, from request to PNG bytes, the first (build and "
        f"the settings' choice) apart. Target: p50 ≤ {TARGET_MS} ms.",
        "",
        "| scene | env | p50 ms | p95 ms | first ms | within the target |",
        "|---|---|---|---|---|---|",
    ]
    for r in pv:
        ok = "yes" if r["frame_ms"] <= TARGET_MS else "no"
        L.append(
            f"| {r['scene']} | {r['env']} | {r['frame_ms']:.1f} | {r['p95_ms']:.1f} | "
            f"{r['first_ms']:.0f} | {ok} |"
        )
    L.append("")
    return L

"""A job's frames, written: `render_job` resolves the scene, uploads it, and per frame
runs the frame step, draws, reads back and hands the frame to the writer thread; then it
merges the manifest.

    spec -> scene (scene.build_scene) -> settings and upload (rendering.gpu) -> per frame:
    frame step (rendering.frame) -> draw and readback (gl.shade) -> writer (io.frames)
    -> manifest (io.manifest)

The CLI, workers, the farm plugin, the Python API and the bench call `render_job`; none of
them renders frames on its own. Frames are numbered as files are named: from
`outputs.first_frame`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

from ..gl.shade import FrameRenderer
from ..io import manifest as manifest_io
from ..io.frames import write_frame
from ..scene import Scene, build_scene
from ..sequence import FrameAngles, select
from ..spec import Job
from ..version import __version__
from .engine import Engine, shared
from .frame import FrameInputs, frame_inputs
from .gpu import upload


class Cancelled(Exception):
    """`render_job` stopped because its `cancelled` callback said so (frames done, total)."""

    def __init__(self, done: int, total: int):
        super().__init__(f"cancelled after {done} of {total} frames")
        self.done, self.total = done, total


def render_job(
    job: Job,
    frames: list[int] | None = None,
    out_dir: str | Path | None = None,
    engine: Engine | None = None,
    progress: Callable[[int, int], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> dict[str, Any]:
    """Render the job's frames (frame numbers, from `outputs.first_frame`; all by default)
    into `out_dir` (default `outputs.dir`) on `engine` (default the process's), and merge
    the manifest there; returns it.

    `progress(done, total)` is called after each frame is drawn. `cancelled` is asked
    before each frame; when it answers True the frames already started are finished,
    nothing more is rendered, no manifest is written, and `Cancelled` is raised."""
    engine = engine or shared()
    sp = job.spec
    picked = select(sp, frames)
    out = job.out_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    scene = build_scene(job)  # every check of the input, before the GPU
    with engine.current():  # one turn for the whole job
        fr = upload(scene, engine)
        try:
            records = _frames(job, fr, picked, out, engine.fingerprint, progress, cancelled)
            env = _env_record(fr)
            proxies = {lay.name: lay.pseudo.record() for lay in fr.layers}
        finally:
            fr.release()
    elapsed = time.perf_counter() - t_start
    for r in records:
        r["fingerprint"] = engine.fingerprint
    return manifest_io.update(
        out,
        {
            "tsuya": __version__,
            "job": json.loads(sp.model_dump_json()),
            "job_file_base": str(job.base),
            "renderer": engine.info,
            "fingerprint": engine.fingerprint,
            "mesh": {**scene.record(), "closed": fr.closed},
            "env": env,
            "proxies": proxies,
            **_aims_record(scene),
            "frames": records,
        },
        {
            "frames": len(records),
            "seconds": round(elapsed, 3),
            "cube_rebuilds": sum(r["cube_rebuilds"] for r in records),
        },
    )


def _frames(
    job: Job,
    fr: FrameRenderer,
    picked: list[FrameAngles],
    out: Path,
    fingerprint: str,
    progress: Callable[[int, int], None] | None,
    cancelled: Callable[[], bool] | None,
) -> list[dict[str, Any]]:
    """Draw the frames `picked` and write them; their manifest records. Two readback slots:
    the writer thread encodes one frame while the next renders; each frame's PNG is
    encoded beside its EXR (a second writer thread)."""
    sp = job.spec
    spec_json = sp.model_dump_json()
    pool = [fr.new_arrays(), fr.new_arrays()]
    inflight: list[tuple[Future[dict[str, Any]], dict[str, Any]] | None] = [None, None]
    records: list[dict[str, Any]] = []

    def finish(slot: int) -> None:
        entry = inflight[slot]
        if entry is not None:
            fut, rec = entry
            res = fut.result()
            rec["timings_ms"]["encode"] = res.pop("encode_ms")
            rec.update(res)
            inflight[slot] = None

    with (
        ThreadPoolExecutor(max_workers=1, thread_name_prefix="tsuya-writer") as writer,
        ThreadPoolExecutor(max_workers=1, thread_name_prefix="tsuya-png") as png_pool,
    ):
        try:
            for k, f in enumerate(picked):
                if cancelled is not None and cancelled():
                    raise Cancelled(k, len(picked))
                slot = k % 2
                finish(slot)
                inputs = frame_inputs(job, fr.scene, f)
                tm = fr.render(inputs.camera, inputs.light, inputs.placements, pool[slot])
                number = sp.outputs.first_frame + f.index
                rec, meta = _record(fr.scene, f, inputs, number, spec_json, fingerprint)
                rec.update(
                    timings_ms={
                        "env": round(tm.env_ms, 3),
                        "draw": round(tm.draw_ms, 3),
                        "readback": round(tm.readback_ms, 3),
                    },
                    cube_rebuilds=tm.cube_rebuilds,
                    back_faces_culled=tm.culled,
                )
                records.append(rec)
                fut = writer.submit(
                    write_frame,
                    pool[slot],
                    fr.exr_names,
                    out / f"{sp.outputs.name}.{number:04d}",
                    meta,
                    sp.outputs.exr is not None,
                    sp.outputs.exr.compression if sp.outputs.exr else "zip",
                    png_pool,
                )
                inflight[slot] = (fut, rec)
                if progress:
                    progress(k + 1, len(picked))
        finally:
            for slot in (0, 1):
                finish(slot)
    return records


def _record(
    scene: Scene, f: FrameAngles, inputs: FrameInputs, number: int, spec_json: str,
    fingerprint: str,
) -> tuple[dict[str, Any], dict[str, Any]]:  # fmt: skip
    """A frame's manifest record (less its timings and files) and its files' attributes."""
    names = [h.name for h in scene.job.spec.highlights]
    hl = {n: list(p.position) for n, p in zip(names, inputs.placements)}
    shapes = {n: p.record() for n, p in zip(names, inputs.placements)}
    meta = {
        "tsuya:job": spec_json,
        "tsuya:renderer": fingerprint,
        "tsuya:frame": number,
        "tsuya:view": json.dumps(f.view),
        "tsuya:light": json.dumps(f.light),
        "tsuya:highlights": json.dumps(hl),
        "Software": f"tsuya {__version__}",
    }
    if any(p.shaped or p.fades for p in scene.paths):
        meta["tsuya:shapes"] = json.dumps(shapes)
    rec = {
        "frame": number,
        "view": list(f.view),
        "light": list(f.light),
        "relative": list(inputs.relative),
        "highlights": hl,
        "shapes": shapes,
    }
    if any(inputs.pins):
        rec["pins"] = {n: p.record() for n, p in zip(names, inputs.pins) if p is not None}
    return rec, meta


def _aims_record(scene: Scene) -> dict[str, Any]:
    """The manifest's `aims` (only where a layer is pinned or has aimed keys): per such
    layer its pin's surface point and each aimed key's solve (tsuya.aim.resolve)."""
    rec = {sl.spec.name: a for sl, a in zip(scene.layers, scene.aims) if a is not None}
    return {"aims": rec} if rec else {}


def _env_record(fr: FrameRenderer) -> dict[str, Any]:
    """The manifest's `env`: the env mode, face size, mipmaps and anti-aliasing used and,
    where any was automatic, how they were chosen (`auto`: the model's record)."""
    st = fr.settings
    rec = {
        "mode": st.mode,
        "face_size": fr.cubes.size if fr.cubes is not None else None,
        "mipmaps": fr.cubes.mipmaps if fr.cubes is not None else None,
        "aa": {"mode": st.aa, "samples": st.samples},
    }
    if st.auto:
        rec["auto"] = st.auto
    return rec

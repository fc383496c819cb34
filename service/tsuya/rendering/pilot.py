"""The pilot: automatic settings by measurement (docs/accuracy.md, "What `env.tolerance`
bounds").

Where a job leaves `env` or `aa` to `auto` and has a highlight, the error model
(quality.auto) is a loose guess: its bound is the worst texel at the worst angle, some
2-100x above what a character measures, and it would buy the dearest setting there is.
The pilot measures instead:

1. PILOT_FRAMES of the job's frames (evenly spread, the first among them) are drawn once
   without supersampling to find where the highlights show (the frame renderer's
   `region`, a scissor: only there is anything drawn after this, so a setting costs
   about a frame of the job to measure);
2. there the renderer is drawn converged (direct lookup, CONVERGED x CONVERGED samples);
3. a setting is measured by the p99.9 of its highlight AOV against the converged one over
   the interior pixels the highlights touch in the pilot frames, pooled
   (quality.measured), and is within where that plus the converged render's own error
   (`noise`: what direct SSAA 4 measures against it, a bound where an error at least
   halves from 4 to 8 samples a side; `bound`) is within `env.tolerance`; a setting is
   drawn frame by frame and stops where its errors already put the pooled p99.9 over;
4. the settings are measured in the order of their estimated frame time
   (quality.choose.Cost: the samples shaded, each layer weighed by its share of the
   pixels, the direct lookup's boxes counted from the first step's lookups by
   quality.boxes, a cube's redraw only where the keys move it), and the first within is
   taken (the candidates share one upload of the layers' textures, and the cubes of a
   face size: an SSAA draws none its cheaper SSAA drew): the choice is the same
   wherever the pixels are (no clock decides it, so a golden made on one machine holds
   on another of the same GL renderer); nothing within: the most accurate one measured,
   `met: false`. A cube is tried even where the direct lookup at its SSAA is over: its
   texels average a sparkle smaller than a pixel that two samples a side miss
   (sparkle_reflect_ortho in docs/benchmarks.md).

The choice depends on the scene's pixels, the frames, the renderer and the source, and on
nothing else: it is kept in a disk cache (`TSUYA_CACHE`, default
`$XDG_CACHE_HOME/tsuya` or `~/.cache/tsuya`; `off` disables it) keyed by digests of them
(the spec less its outputs, the bytes of the files it reads, its keys, the pilot frames'
cameras, lights and placements, the GL fingerprint, the package source), one measurement
per entry under a lock, so a job rendered again, a concurrent farm chunk of it, or its
frames rendered one by one choose in milliseconds and choose the same.
"""

from __future__ import annotations

import copy
import dataclasses
import fcntl
import hashlib
import json
import os
import time
from collections.abc import Iterator, Sequence
from contextlib import closing, contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ..gl.envmap import CubeBuilder, LayerEnv
from ..gl.shade import CubeKey
from ..io.atomic import replacing
from ..io.digests import bytes_digest, source_digest
from ..quality import choose as quality_choose
from ..quality.auto import (
    RenderSettings,
    auto_fields,
    cel_inputs,
    choose_settings,
    edges_record,
    is_automatic,
    settings_for,
)
from ..quality.boxes import direct_boxes, lookup_aovs
from ..quality.cel import cel_error
from ..quality.measured import SHOWS, aov_names, highlight_errors, interior, p999
from ..quality.model import load as load_coefficients
from ..scene import Scene
from ..sequence import frames as job_frames
from ..spec import ExrOut, Outputs
from .engine import Engine
from .frame import FrameInputs, frame_inputs, model_frames
from .gpu_arrays import Region, each_frame, frame_arrays

PILOT_FRAMES = 3  # frames measured, evenly spread over the sequence, the first among them
CONVERGED = 8  # the converged render's SSAA factor per side
NOISE_SSAA = 4  # the setting whose distance to the converged one bounds the latter's error
MARGIN_PX = 2  # pixels around where a highlight shows without supersampling, drawn too
CACHE_ENV = "TSUYA_CACHE"
CACHE_VERSION = 2


def cache_folder() -> Path | None:
    """The pilot's cache folder (TSUYA_CACHE; None where it is `off`)."""
    v = os.environ.get(CACHE_ENV)
    if v is not None and v.strip().lower() in ("off", "0", "none", ""):
        return None
    if v:
        return Path(v) / "pilot"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tsuya" / "pilot"


def pilot_frames(scene: Scene) -> list[int]:
    """Indices of the job's frames the pilot measures: PILOT_FRAMES evenly spread, 0 first."""
    n = len(job_frames(scene.job.spec))
    return sorted({int(i * n // PILOT_FRAMES) for i in range(min(n, PILOT_FRAMES))})


def choose(scene: Scene, engine: Engine, envs: dict[int, LayerEnv] | None = None) -> RenderSettings:
    """The scene's render settings: its spec's where fixed; where `auto`, the cheapest
    setting measured within `env.tolerance` on the pilot frames (module docstring), the
    error model's where the job has no highlight or none shows in them. In a turn.
    envs: where given, the layers' environments the pilot uploads are left there for the
    caller's renderer (which then owns them), else released."""
    sp = scene.job.spec
    if not is_automatic(sp) or not scene.layers:
        return choose_settings(scene, model_frames(scene.job, scene))
    t0 = time.perf_counter()
    idx = pilot_frames(scene)
    frames_all = job_frames(sp)
    frames = [frame_inputs(scene.job, scene, frames_all[i]) for i in idx]
    key = _key(scene, frames, engine.fingerprint)
    folder = cache_folder()
    # the engine's turn first, then the entry's lock, always in this order: no deadlock
    with engine.current(), _locked(folder, key):  # concurrent chunks measure once, agree
        hit = _read(folder, key)
        if hit is not None:
            c = quality_choose.Candidate(hit["mode"], hit["face_size"], hit["ssaa"])
            hit["pilot"] = {**hit["pilot"], "cached": True, "seconds": _since(t0), "handed_s": 0.0}
            return settings_for(sp, c, hit)
        keep = envs is not None
        envs = {} if envs is None else envs
        cubes: dict[CubeKey, CubeBuilder] = {}  # a face size's cubes, drawn once for its SSAAs
        try:
            record = _measure(scene, engine, frames, idx, envs, cubes)
        finally:
            with engine.current():
                for builder in cubes.values():
                    builder.release()
                if not keep:
                    for env in envs.values():
                        env.release()
        if record is None:  # no highlight shows in the pilot frames: the model's choice
            return choose_settings(scene, model_frames(scene.job, scene))
        record["pilot"]["seconds"] = _since(t0)
        # the textures' upload, in `seconds`, that the caller's renderer is spared
        record["pilot"]["handed_s"] = (
            round(sum(e.upload_s for e in envs.values()), 6) if keep else 0.0
        )
        _write(folder, key, record)
    record["pilot"]["cached"] = False
    c = quality_choose.Candidate(record["mode"], record["face_size"], record["ssaa"])
    return settings_for(sp, c, record)


@contextmanager
def _locked(folder: Path | None, key: str) -> Iterator[None]:
    """An exclusive lock on the cache entry `key` (none without a cache, or where the
    folder cannot hold one: then each process measures for itself)."""
    if folder is None:
        yield
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / f"{key}.lock", os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _since(t0: float) -> float:
    return round(time.perf_counter() - t0, 3)


def _measure(
    scene: Scene,
    engine: Engine,
    frames: list[FrameInputs],
    idx: list[int],
    envs: dict[int, LayerEnv],
    cubes: dict[CubeKey, CubeBuilder],
) -> dict[str, Any] | None:
    """The pilot's record (module docstring), or None where no highlight shows; the
    candidates draw on the environments in `envs` and the cubes in `cubes`."""
    sp = scene.job.spec
    env, aa = sp.env, sp.aa
    w, h = sp.resolution
    names = [sl.spec.name for sl in scene.layers]
    pscene = _pilot_scene(scene, aov_names(names))  # what the measure reads
    hscene = _pilot_scene(scene, ["highlight"])  # what a candidate is measured by
    fscene = _pilot_scene(scene, list(dict.fromkeys([*aov_names(names), *lookup_aovs(names)])))
    first = frame_arrays(fscene, engine, _direct("none", 1), frames, None, envs)
    regions = [_region(a) for a in first]
    if all(r is None for r in regions):
        return None
    shown = _shown(first, names)
    boxes = _boxes(scene, first, frames, quality_choose.SSAA)
    refs = frame_arrays(pscene, engine, _direct("ssaa", CONVERGED), frames, regions, envs)
    where = [_interior(r, names) if r else np.zeros((0, 0), bool) for r in refs]
    px = int(sum(int(m.sum()) for m in where))
    if px == 0:
        return None

    # the pooled p99.9 is over `over` wherever this many of the px errors are: a setting
    # whose first frames hold that many is over, whatever the others measure
    over_count = px - int(np.floor(0.999 * (px - 1)))

    def measured(settings: RenderSettings, over: float | None = None) -> tuple[float, int]:
        """The setting's pooled p99.9 and the frames drawn: frame by frame, stopping where
        the errors over `over` already put the pooled p99.9 over it."""
        errors: list[np.ndarray] = []
        drawn = each_frame(hscene, engine, settings, frames, regions, envs, cubes)
        with closing(drawn):
            for got, ref, m in zip(drawn, refs, where):
                if not got:
                    continue
                errors.append(highlight_errors(got, ref, m))
                if over is not None and sum(int((e > over).sum()) for e in errors) >= over_count:
                    break
        return p999(errors), len(errors)

    noise_c = quality_choose.Candidate("direct", None, NOISE_SSAA)
    noise, noise_frames = measured(_direct("ssaa", NOISE_SSAA))
    cost = quality_choose.load_cost()
    redrawn = _redrawn(scene, frames)
    options = quality_choose.candidates(env.mode, env.face_size, aa.mode, aa.samples, min(w, h))
    est = {
        o: cost.ms(o, w, h, redrawn, redrawn > 0, max(boxes[o.ssaa] - shown, 0.0), shown)
        for o in options
    }
    tol = min(env.tolerance, quality_choose.CAP) * 255.0
    limit = max(tol - noise, 0.0)  # bound(err, noise) <= tol
    errs: dict[quality_choose.Candidate, float] = {}
    drawn: dict[quality_choose.Candidate, int] = {}
    if aa.mode == "auto":
        errs[noise_c], drawn[noise_c] = noise, noise_frames
    pick = None
    for o in sorted(options, key=lambda o: (est[o], -o.ssaa)):
        if o not in errs:
            errs[o], drawn[o] = measured(settings_for(sp, o), limit)
        if bound(errs[o], noise) <= tol:
            pick = (o, errs[o])
            break
    tried = sorted(
        ((o, e) for o, e in errs.items() if o in est), key=lambda t: (est[t[0]], -t[0].ssaa)
    )
    met = pick is not None
    if pick is None:  # the most accurate measured on every frame, the cheaper of equals
        while True:  # one stopped early is measured on every frame before it is taken
            o = min(tried, key=lambda t: errs[t[0]])[0]
            if drawn[o] >= noise_frames:
                break
            errs[o], drawn[o] = measured(settings_for(sp, o))
        pick = (o, errs[o])
        tried = [(c, errs[c]) for c, _ in tried]
    o, err = pick
    record: dict[str, Any] = {
        "bounds": quality_choose.BOUNDS,
        "by": "pilot",
        "mode": o.mode,
        "face_size": o.face_size,
        "ssaa": o.ssaa,
        "predicted_p999": round(bound(err, noise) / 255.0, 6),
        "measured_p999": round(err / 255.0, 6),
        "tolerance": float(env.tolerance),
        "met": met,
        "fallback": None if met else "most accurate measured",
        "estimated_ms": round(est[o], 2),
        "candidates": len(options),
        "auto": auto_fields(sp),
        "draft": False,
        "pilot": {
            "frames": idx,
            "converged": CONVERGED,
            "noise_p999": round(noise / 255.0, 6),
            "pixels": px,
            "region_px": int(sum(r[2] * r[3] for r in regions if r is not None)),
            "shown": round(shown, 4),
            "redrawn": redrawn,
            "boxes": {str(k): round(b, 4) for k, b in boxes.items()},
            "tried": [
                {
                    "setting": _name(c),
                    "p999": round(e / 255.0, 6),
                    "ms": round(est[c], 2),
                    "frames": drawn[c],
                }
                for c, e in tried
            ],
        },
    }
    st = settings_for(sp, o)
    record["edges"] = edges_record(sp, st, _cel(scene, frames, o.ssaa))
    return record


def bound(err: float, noise: float) -> float:
    """A setting's error against the float64 reference from its error against the
    converged render (`err`) and the latter's own (`noise`): their sum, the triangle
    inequality's bound pixel by pixel. (Tighter rules measured worse: in quadrature it
    took direct SSAA 2 for the posed Godette on 1.99 and 1.19/255 where her frames 4 and
    20 measure 10.6; the worst pilot frame instead of the pooled p99.9 found nothing within
    on the avatar, whose frame 16 has SSAA 4 at 4.8 against SSAA 8.)"""
    return err + noise


def _redrawn(scene: Scene, frames: list[FrameInputs]) -> int:
    """How many layers' cubes are redrawn from frame to frame: a layer whose keys move its
    v, scale or turn, or its u over a background image (over a constant one a cube turns
    at lookup instead: gl.envmap.LayerEnv.cube_placement)."""
    n = 0
    for i, sl in enumerate(scene.layers):
        ps = [f.placements[i] for f in frames]
        turnable = sl.background is None or sl.spec.background.intensity == 0.0
        shape = {(round(p.v, 6), tuple(p.scale), round(p.rotation, 6)) for p in ps}
        along_u = len({round(p.u, 6) for p in ps}) > 1
        n += len(shape) > 1 or (along_u and not turnable)
    return n


def _boxes(
    scene: Scene, first: list[dict[str, np.ndarray]], frames: list[FrameInputs], ks: Sequence[int]
) -> dict[int, float]:
    """The direct lookup's boxes per shaded sample at each SSAA in `ks` (quality.boxes),
    averaged over the pilot frames drawn at SSAA 1 (`first`)."""
    names = [sl.spec.name for sl in scene.layers]
    sizes = [(sl.highlight.shape[1], sl.highlight.shape[0]) for sl in scene.layers]
    bgs = [
        (sl.background.shape[1], sl.background.shape[0])
        if sl.background is not None and sl.spec.background.intensity > 0.0
        else None
        for sl in scene.layers
    ]
    per = []
    for a, f in zip(first, frames):
        rects = [
            (p.u, p.v, *p.footprint(sl.spec.footprint)) for p, sl in zip(f.placements, scene.layers)
        ]
        per.append(direct_boxes(a, names, rects, sizes, ks, bgs))
    return {k: float(np.mean([b[k] for b in per])) for k in ks}


def _direct(aa: str, samples: int) -> RenderSettings:
    """The direct lookup at anti-aliasing `aa` and `samples`: the pilot's own renders."""
    return RenderSettings("direct", None, False, aa, samples)


def _cel(scene: Scene, frames: list[FrameInputs], ssaa: int) -> float:
    """The cel terminators' predicted p99.9 at SSAA `ssaa` (quality.cel) on the pilot
    frames."""
    d = cel_inputs(scene, frames)
    return cel_error(d, ssaa, load_coefficients().a_cel)[0]


def _name(c: quality_choose.Candidate) -> str:
    env = "direct" if c.mode == "direct" else f"cube {c.face_size}"
    return f"{env}, SSAA {c.ssaa}"


def _pilot_scene(scene: Scene, aovs: list[str]) -> Scene:
    """`scene` with outputs of the EXR AOVs `aovs`, no PNG."""
    job = copy.copy(scene.job)
    out = Outputs(exr=ExrOut(aovs=aovs), png=None)
    job.spec = scene.job.spec.model_copy(update={"outputs": out})
    return dataclasses.replace(scene, job=job)


def _region(arrays: dict[str, np.ndarray]) -> Region | None:
    """(x, y, w, h) around the pixels where a layer's highlight shows, MARGIN_PX more."""
    if not arrays:
        return None
    shows = arrays["highlight"][..., 3] > SHOWS
    ys, xs = np.nonzero(shows)
    if ys.size == 0:
        return None
    hgt, wid = shows.shape
    x0, y0 = max(int(xs.min()) - MARGIN_PX, 0), max(int(ys.min()) - MARGIN_PX, 0)
    x1, y1 = min(int(xs.max()) + MARGIN_PX + 1, wid), min(int(ys.max()) + MARGIN_PX + 1, hgt)
    return (x0, y0, x1 - x0, y1 - y0)


def _interior(ref: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
    """quality.measured.interior of a region's crop (`ref`), less its outer ring of pixels
    (what lay outside was not drawn)."""
    inner = np.zeros(ref["Z"].shape[:2], bool)
    inner[1:-1, 1:-1] = True
    return np.asarray(interior(ref, names) & inner)


def _shown(arrays: list[dict[str, np.ndarray]], names: list[str]) -> float:
    """The layers' shares of the frames' pixels (their masks' means), summed, averaged
    over the frames: how many layer lookups a pixel makes."""
    return float(
        np.mean([sum(float((a[f"{n}.mask"] > 0.5).mean()) for n in names) for a in arrays])
    )


def _key(scene: Scene, frames: list[FrameInputs], fingerprint: str) -> str:
    """The cache key: digests of everything the pilot's measurement depends on: the spec
    (less its outputs and name), the bytes of every file it reads (mesh, animation,
    textures, backgrounds, masks) and its keys, the pilot frames' cameras, lights and
    placements, the GL renderer and the source that turns them into pixels."""
    job = scene.job
    sp = job.spec.model_dump(mode="json", exclude={"outputs", "name"})
    files = [job.mesh_path, job.vrma_path, *job.textures, *job.backgrounds, *job.mask_textures]
    fr = [
        (
            f.camera.view_matrix(np.asarray(scene.fit.target)).round(9).tolist(),
            f.camera.projection_matrix(flip_y=True).round(9).tolist(),
            np.round(f.light, 9).tolist(),
            [repr(p) for p in f.placements],
        )
        for f in frames
    ]
    parts = [
        CACHE_VERSION,
        json.dumps(sp, sort_keys=True),
        [None if p is None else bytes_digest(p) for p in files],
        [None if k is None else k.model_dump_json() for k in job.keys],
        fr,
        fingerprint,
        source_digest(frozenset({"api", "web", "jobs", "farm", "bench"}), shaders=True),
    ]
    return hashlib.sha256(json.dumps(parts, default=str).encode()).hexdigest()


def _read(folder: Path | None, key: str) -> dict[str, Any] | None:
    if folder is None:
        return None
    try:
        record: dict[str, Any] = json.loads((folder / f"{key}.json").read_text())
        return record
    except (OSError, ValueError):  # missing or damaged: measured again
        return None


def _write(folder: Path | None, key: str, record: dict[str, Any]) -> None:
    if folder is None:
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with replacing(folder / f"{key}.json") as tmp:
            tmp.write_text(json.dumps(record))
    except OSError:  # a cache that cannot be written costs time, not the render
        pass

"""One bench configuration: render a job with the real batch, time it, measure its error.

Time: the batch's own per-frame split in the manifest (env = cube rebuild, draw = frame
pass + resolve + finish, readback, encode = EXR + PNG in the writer thread,
`io.frames.write_frame`); the frame time is the steady-state wall time per frame (first
frame, which compiles and uploads, excluded), so it shows the writer thread's overlap.

Error: frame 0's files (half EXR beauty and 8-bit PNG) against the float64 reference of
the same camera, light and keyed position: RMSE, 99.9th percentile and max of |Δ| over
all RGBA channels, linear premultiplied (EXR) and in 8-bit steps (PNG), for interior
pixels (fully covered, not next to a partly covered one) and silhouette pixels (the
rest of the pixels either image covers). What `env.tolerance` bounds, the highlight AOV's
error over the interior pixels a highlight touches, pooled over the job's frames, is
`bounded_errors` (the held-out cases write the AOV for it).
"""

from __future__ import annotations

import statistics
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh
from scipy.ndimage import binary_dilation

from ..io.color import srgb_decode, srgb_encode
from ..io.digests import file_digest
from ..io.images import read_pixels_raw
from ..io.meshes import MeshData, load_mesh
from ..method.frame import Frame
from ..method.reference import Sphere, render_mesh, render_sphere
from ..rendering.batch import render_job
from ..rendering.engine import Engine
from ..rendering.frame import frame_inputs
from ..scene import Scene, build_scene
from ..sequence import frames as job_frames
from ..spec import Job, parse_spec
from . import refcache


def run_job(
    engine: Engine,
    folder: Path,
    spec: dict,
    out: str = "out",
    frames: list[int] | None = None,
    sandbox: bool = True,
) -> dict:
    """Render the job (`frames`: these frame numbers, default all); returns timings
    (medians, ms) and the manifest."""
    job = parse_spec(spec, folder, sandbox=sandbox)
    stamps = []
    t0 = time.perf_counter()
    m = render_job(
        job,
        frames=frames,
        out_dir=folder / out,
        engine=engine,
        progress=lambda k, n: stamps.append(time.perf_counter()),
    )
    total = time.perf_counter() - t0
    fr = m["frames"]
    n = len(fr)
    med = lambda key: statistics.median(r["timings_ms"][key] for r in fr[1:] or fr)
    steady = ((stamps[-1] - stamps[0]) / (n - 1) * 1e3) if n > 1 else total * 1e3
    return {
        "job": job,
        "manifest": m,
        "frames": n,
        "env_ms": med("env"),
        "draw_ms": med("draw"),
        "readback_ms": med("readback"),
        "encode_ms": med("encode"),
        "frame_ms": steady,
        "total_s": total,
        "rebuilds": m["last_run"]["cube_rebuilds"],
    }


# ------------------------------------------------------------------ reference


def reference_frame(job: Job, frame: int = 0) -> tuple[Frame, MeshData]:
    """The float64 Frame of the job's frame `frame` (0-based; its camera, light and
    placements from the frame step, the scene's shading and layers, exactly as the batch
    draws it) and the mesh."""
    scene = job_scene(job)
    f = frame_inputs(job, scene, job_frames(job.spec)[frame])
    return scene.reference_frame(f.camera, f.light, f.placements), scene.mesh


def job_scene(job: Job) -> Scene:
    """The job's resolved scene, on its mesh loaded once per file and load options."""
    m = job.spec.mesh
    return build_scene(job, _cached_mesh(str(job.mesh_path), m.normals, m.turn))


@lru_cache(maxsize=4)
def _cached_mesh(path: str, normals: str, turn: float | str) -> MeshData:
    return load_mesh(Path(path), normals=normals, turn=turn)


@lru_cache(maxsize=4)
def _face_parts(path: str) -> np.ndarray:
    """Connected-component label of each face."""
    mesh = _cached_mesh(path, "auto", "auto")
    tm = trimesh.Trimesh(mesh.positions, mesh.faces, process=True)  # merge split seams
    return trimesh.graph.connected_component_labels(tm.face_adjacency, node_count=len(mesh.faces))


_REF_CACHE: dict = {}


def reference(job, scene: str, ss: int, frame: int = 0) -> dict:
    """The reference images of the job's frame `frame`, cached by everything they depend on:
    the spec less how GL renders it, and its mesh and texture files (in this process by
    their paths and times; on disk, where TSUYA_REFERENCE_CACHE names a folder, by what
    they hold: bench.refcache)."""
    sp = job.spec
    files = [*job.textures, *(b for b in job.backgrounds if b), job.mesh_path]
    scene_key = (scene, ss, frame, sp.model_dump_json(exclude={"env", "aa", "outputs", "name"}))
    key = (*scene_key, tuple((str(p), p.stat().st_mtime_ns, p.stat().st_size) for p in files))
    if key not in _REF_CACHE:

        def compute() -> dict:
            f, mesh = reference_frame(job, frame)
            if scene == "sphere":
                return render_sphere(f, Sphere(np.zeros(3), 1.0), ss=ss)
            return render_mesh(f, mesh.positions, mesh.normals, mesh.faces, ss=ss)

        content = (*scene_key, tuple(file_digest(p) for p in files))
        _REF_CACHE[key] = refcache.cached(content, compute)
    return _REF_CACHE[key]


def bounded_errors(folder: Path, result: dict, ss: int, out: str = "out") -> np.ndarray:
    """(n,) what `env.tolerance` bounds, of a job on the analytic sphere whose EXR holds
    the highlight AOV: |GL - reference| of the highlight (linear premultiplied RGBA, a
    pixel's error its largest channel's) over the interior pixels a highlight touches in
    either image (dilated by one), pooled over every frame rendered, /1 (not x 255)."""
    job = result["job"]
    pooled = []
    for rec in result["manifest"]["frames"]:
        ref = reference(job, "sphere", ss, rec["frame"] - job.spec.outputs.first_frame)
        px, info = read_pixels_raw(folder / out / rec["files"]["exr"])
        ch = info["channels"]
        got = np.stack([px[..., ch.index(f"highlight.{c}")] for c in "RGBA"], -1)
        got = got.astype(np.float64)
        shown = (ref["highlight"][..., 3] > 1e-4) | (got[..., 3] > 1e-4)
        hl = interior(ref["coverage"]) & binary_dilation(shown, np.ones((3, 3), bool))
        pooled.append(np.abs(got - ref["highlight"])[hl].max(axis=-1))
    return np.concatenate(pooled)


def interior(coverage: np.ndarray) -> np.ndarray:
    full = coverage >= 1.0
    return full & ~binary_dilation(~full, np.ones((3, 3), bool))


def over_black8(premul: np.ndarray) -> np.ndarray:
    """8-bit sRGB of the image over black, and alpha, in 0..255 (unrounded): the steps a
    viewer sees (straight-alpha colour under tiny alpha would magnify nothing visible)."""
    a = np.clip(premul[..., 3:4], 0.0, 1.0)
    return np.concatenate([srgb_encode(np.clip(premul[..., :3], 0, 1)), a], -1) * 255.0


def _stats(d: np.ndarray) -> tuple[float, float, float]:
    if d.size == 0:
        return 0.0, 0.0, 0.0
    return float(np.sqrt(np.mean(d**2))), float(np.percentile(d, 99.9)), float(d.max())


def errors(folder: Path, result: dict, scene: str, ss: int, out: str = "out") -> dict:
    """Error of frame 0's files against the reference."""
    job = result["job"]
    ref = reference(job, scene, ss)
    rec = result["manifest"]["frames"][0]
    res = {}
    inner = interior(ref["coverage"])
    if scene != "sphere":
        # a mesh of several parts (head, hair cap, eyes) has silhouettes inside the
        # coverage too: pixels next to another part's pixels are silhouette, not interior
        part = _face_parts(str(job.mesh_path))
        fid = ref["face_id"]
        lab = np.where(fid >= 0, part[np.clip(fid, 0, None)], -1)
        edge = np.zeros(lab.shape, bool)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                edge |= lab != np.roll(np.roll(lab, dy, 0), dx, 1)
        inner &= ~binary_dilation(edge, np.ones((3, 3), bool))
    exr_name, png_name = rec["files"].get("exr"), rec["files"].get("png")
    if exr_name:
        px, info = read_pixels_raw(folder / out / exr_name)
        got = np.stack([px[..., info["channels"].index(c)] for c in "RGBA"], -1).astype(np.float64)
        cover = (ref["coverage"] > 0) | (got[..., 3] > 0)
        sil = cover & ~inner
        d = np.abs(got - ref["beauty"])
        for name, m in (("int", inner), ("sil", sil)):
            res[f"rmse_{name}"], res[f"p999_{name}"], res[f"max_{name}"] = _stats(d[m])
        res["finite"] = bool(np.isfinite(got).all())
    if png_name:
        png, _ = read_pixels_raw(folder / out / png_name)
        png = png.astype(np.float64)
        got8 = over_black8(
            np.concatenate([srgb_decode(png[..., :3]) * png[..., 3:4], png[..., 3:4]], -1)
        )
        want8 = over_black8(ref["beauty"])
        cover = (ref["coverage"] > 0) | (got8[..., 3] > 0)
        d8 = np.abs(got8 - want8)
        for name, m in (("int", inner), ("sil", cover & ~inner)):
            r, p, mx = _stats(d8[m])
            res[f"rmse8_{name}"], res[f"p999_8_{name}"], res[f"max8_{name}"] = r, p, mx
    res["interior_px"] = int(inner.sum())
    return res

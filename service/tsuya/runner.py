"""The frames of a job: angles -> keys -> environment -> render -> write, and a manifest.

The CLI (and later the service and farm tasks) call `render_job`; none of them renders on
its own. A `Renderer` is one warm GL context with its compiled programs: keep it for the
life of a worker and pass it to every job.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import __version__, aim
from .constants import NEAR_MIN_REL
from .framing import Fit
from .framing import fit as frame_fit
from .gl import textures
from .gl.context import create_context, fingerprint, make_current, renderer_info
from .gl.envmap import LayerEnv
from .gl.programs import Programs
from .gl.shade import FrameArrays, FrameRenderer, GpuLayer, Targets, is_data
from .io import manifest as manifest_io
from .io.images import write_exr, write_png
from .io.meshes import MeshData
from .method.angles import direction, relative
from .method.frame import Camera, Cel
from .method.keys import Placement
from .quality import cel as quality_cel
from .quality import choose as quality_choose
from .quality import scene as quality_scene
from .scene import Scene, build_scene
from .sequence import FrameAngles
from .sequence import frames as job_frames
from .spec import Job

CHANNELS = {
    "beauty": ["R", "G", "B", "A"],
    "diffuse": ["diffuse.R", "diffuse.G", "diffuse.B", "diffuse.A"],
    "highlight": ["highlight.R", "highlight.G", "highlight.B", "highlight.A"],
    "N": ["N.X", "N.Y", "N.Z"],
    "Nb": ["Nb.X", "Nb.Y", "Nb.Z"],
    "Z": ["Z"],
}


class Renderer:
    """One warm GL context and its program cache."""

    def __init__(self, backend: str | None = None):
        self.ctx = create_context(backend)
        self.programs = Programs(self.ctx)
        self.info = renderer_info(self.ctx)
        self.fingerprint = fingerprint(self.info)

    def release(self):
        self.programs.release()
        self.ctx.release()


def fit(mesh: MeshData, frame: str = "full") -> Fit:
    """The camera framing of a mesh (framing.fit): by default the bounding sphere (bbox
    centre, half the diagonal)."""
    return frame_fit(mesh, frame)


def make_camera(job: Job, f: FrameAngles, fitted: Fit) -> Camera:
    """The frame's camera: angles from the frame, distance and target from the spec or the
    fit. The near and far planes hold the whole mesh (`Fit.bound`), not only what is framed."""
    c = job.spec.camera
    w, h = job.spec.resolution
    target = fitted.target if c.target == "auto" else np.asarray(c.target, dtype=np.float64)
    r = fitted.radius * c.fit_margin
    bound = fitted.bound * c.fit_margin
    if c.target != "auto":
        off = float(np.linalg.norm(target - fitted.target))
        r += off
        bound += off
    half = np.radians(c.fov) / 2.0
    half_min = min(half, np.arctan(np.tan(half) * w / h))
    if c.distance == "auto":
        dist = r / np.sin(half_min) if c.projection == "perspective" else 3.0 * r
    else:
        dist = float(c.distance)
    ortho_h = (2.0 * r * max(1.0, h / w)) if c.ortho_height == "auto" else float(c.ortho_height)
    near = max(dist - 1.5 * bound, dist * NEAR_MIN_REL)
    far = dist + 1.5 * bound
    return Camera(
        rx=f.view[0],
        ry=f.view[1],
        target=target,
        distance=dist,
        width=w,
        height=h,
        projection=c.projection,
        fov=c.fov,
        ortho_height=ortho_h,
        near=near,
        far=far,
    )


def build(
    job: Job, renderer: Renderer, mesh: MeshData | None = None, scene: Scene | None = None
) -> tuple[FrameRenderer, Fit, MeshData]:
    """Everything that is per job on the GPU: mesh, textures, program, targets, from the
    job's resolved scene (scene.build_scene: every check runs there, before the GPU)."""
    scene = scene or build_scene(job, mesh)
    fr = upload(scene, renderer)
    return fr, scene.fit, scene.mesh


def upload(scene: Scene, renderer: Renderer) -> FrameRenderer:
    """A `FrameRenderer` for a resolved scene (`fr.scene` is the scene)."""
    ctx = renderer.ctx
    layers = []
    try:
        for sl, path in zip(scene.layers, scene.paths):
            h = sl.spec
            hl_tex = textures.upload_highlight(ctx, sl.highlight)
            bg_tex = (
                textures.upload(ctx, sl.background, repeat_x=True)
                if sl.background is not None
                else textures.constant(ctx, h.background.color)
            )
            env = LayerEnv(hl_tex, bg_tex, tuple(h.footprint), h.background.intensity)
            layers.append(
                GpuLayer(
                    env,
                    sl.proxy,
                    h.gamma,
                    h.intensity,
                    h.lookup,
                    h.space,
                    sl.face_mask,
                    sl.mask_image,
                    shaped=path.turns,
                    name=h.name,
                )
            )
        fr = _frame_renderer(scene, renderer, layers, choose_settings(scene))
        fr.scene = scene
        return fr
    except BaseException:
        for lay in layers:
            lay.env.release()
        raise


def _frame_renderer(scene: Scene, renderer: Renderer, layers, settings: Settings) -> FrameRenderer:
    job, mesh, fitted = scene.job, scene.mesh, scene.fit
    sp = job.spec
    c = sp.cel
    cel = Cel(c.threshold, c.softness, tuple(c.lit), tuple(c.shade))
    out = sp.outputs
    targets = Targets(
        width=sp.resolution[0],
        height=sp.resolution[1],
        aa=settings.aa,
        samples=settings.samples,
        aovs=tuple(out.exr.aovs) if out.exr else (),
        exr=out.exr is not None,
        png_bits=out.png.bits if out.png else None,
    )
    fr = FrameRenderer(
        renderer.ctx,
        renderer.programs,
        mesh,
        fitted.target,
        fitted.bound,
        layers,
        cel,
        scene.base,
        (1.0, 1.0, 1.0),
        settings.mode,
        settings.face_size or quality_choose.MIN_FACE,
        targets,
        sp.camera.projection,
        mipmaps=None if sp.env.mipmaps == "auto" else sp.env.mipmaps,
        shading=scene.shading,
    )
    fr.settings = settings
    return fr


@dataclass
class Settings:
    """How a job is rendered where its spec said `auto`: env mode, cube face size (cube
    mode), anti-aliasing and its samples; `auto` is the error model's record of the
    choice (None when nothing was automatic)."""

    mode: str
    face_size: int | None
    aa: str
    samples: int
    auto: dict | None = None


def _model_frames(scene: Scene):
    """The job's frames, the sample of them the error model looks at, and their cameras."""
    all_frames = job_frames(scene.job.spec)
    picked = [all_frames[i] for i in quality_scene.frame_sample(len(all_frames))]
    return all_frames, picked, [make_camera(scene.job, f, scene.fit) for f in picked]


def model_scene(scene: Scene) -> tuple[list, object, bool]:
    """What the error model reads of a resolved scene (tsuya.quality.scene): its layers
    (textures, footprints at their keys' smallest scale, lookups, the curvature of the
    lookup normal under each, keyed positions) and cameras over a sample of its frames,
    and whether the highlights move (the cube rebuilt each frame)."""
    mesh, fitted = scene.mesh, scene.fit
    all_frames, picked, cameras = _model_frames(scene)
    rel = [relative(f.view, f.light) for f in picked]
    placed = [  # per frame, per layer: the keyed placement, pins solved at the frame's camera
        aim.placements_for_frame(scene, cam, [p.placement(*r) for p in scene.paths])
        for cam, r in zip(cameras, rel)
    ]
    layers = []
    for i, sl in enumerate(scene.layers):
        h = sl.spec
        kappa = quality_scene.lookup_curvature(
            mesh.positions, mesh.normals, mesh.faces, sl.center, h.gamma, sl.face_mask, sl.proxy
        )
        bg = None if sl.background is None else sl.background * np.float32(h.background.intensity)
        path = scene.paths[i]
        positions = [pl[i].position for pl in placed]
        k = path.min_scale()  # scale keys shrink the footprint: the sharpest it gets
        footprint = Placement(0.0, 0.0, (k, k)).footprint(tuple(h.footprint))
        layers.append(
            quality_scene.layer_scene(
                h.name,
                sl.highlight,
                bg,
                footprint,
                h.intensity,
                h.lookup,
                h.space,
                kappa,
                positions,
            )
        )
    view = quality_scene.view_scene(cameras, fitted.radius)
    moving = len(all_frames) > 1 and any(np.ptp(lay.positions, axis=0).max() > 0 for lay in layers)
    return layers, view, moving


def diffuse_scene(scene: Scene):
    """The cel terminators the error model reads of a resolved scene
    (tsuya.quality.cel.diffuse_scene) over the same sample of frames, or None where no
    material's lit and shade differ."""
    mesh, fitted = scene.mesh, scene.fit
    _, picked, cameras = _model_frames(scene)
    _, face_material = mesh.material_table()
    radius_px = quality_scene.view_scene(cameras[:1], fitted.radius).radius_px
    visible = 1.0  # what the layers' environments leave of the diffuse wherever it is
    for sl in scene.layers:
        if sl.face_mask is None and sl.mask_image is None:
            bg = sl.spec.background
            a = float(sl.background[..., 3].min()) if sl.background is not None else bg.color[3]
            visible *= 1.0 - min(1.0, a * bg.intensity * sl.spec.intensity)
    return quality_cel.diffuse_scene(
        mesh.positions,
        mesh.normals,
        mesh.faces,
        face_material,
        scene.shading,
        cameras,
        np.array([direction(*f.light) for f in picked]),
        radius_px,
        closed=mesh.closed,
        visible=visible,
    )


def is_automatic(sp) -> bool:
    """Whether a job spec leaves any of env.mode, env.face_size (cube) or aa.mode `auto`."""
    env = sp.env
    return (
        env.mode == "auto"
        or sp.aa.mode == "auto"
        or (env.mode != "direct" and env.face_size == "auto")
    )


def choose_settings(scene: Scene) -> Settings:
    """Resolve `env.mode`, `env.face_size` and `aa.mode` where they are `auto`: the
    cheapest setting whose predicted error (tsuya.quality, from the layers' textures,
    footprints, lookups, the mesh's curvature and every frame's camera and keyed position)
    is within `env.tolerance`."""
    sp = scene.job.spec
    env, aa = sp.env, sp.aa
    fixed_samples = aa.samples or (4 if aa.mode == "msaa" else 2 if aa.mode == "ssaa" else 1)
    if not is_automatic(sp):
        face = int(env.face_size) if env.mode == "cube" else None
        return Settings(env.mode, face, aa.mode, fixed_samples)
    layers, view, moving = model_scene(scene)
    w, hgt = sp.resolution
    options = quality_choose.candidates(env.mode, env.face_size, aa.mode, aa.samples, min(w, hgt))
    if not scene.layers:  # no highlight: the environment is never looked up
        mode = "direct" if env.mode == "auto" else env.mode
        face = quality_choose.MIN_FACE if env.face_size == "auto" else env.face_size
        face = None if mode == "direct" else int(face)
        options = list(dict.fromkeys(replace(o, mode=mode, face_size=face) for o in options))
    s, record = quality_choose.choose(
        layers, view, options, env.tolerance, w, hgt, moving, diffuse=diffuse_scene(scene)
    )
    record["auto"] = [
        k
        for k, on in (
            ("env.mode", env.mode == "auto"),
            ("env.face_size", env.mode != "direct" and env.face_size == "auto"),
            ("aa.mode", aa.mode == "auto"),
        )
        if on
    ]
    if aa.mode == "auto":
        aa_mode, samples = ("ssaa", s.ssaa) if s.ssaa > 1 else ("none", 1)
    else:
        aa_mode, samples = aa.mode, fixed_samples
    return Settings(s.mode, s.face_size, aa_mode, samples, record)


def exr_pixels(arrays: FrameArrays, names: list[str]) -> tuple[np.ndarray, list[str], list[str]]:
    """(H, W, C) pixels, channel names and formats of an EXR frame. A layer AOV
    (`<layer>.u`, `.v`, `.mask`) is one float channel of that name."""
    chans, fmts, parts = [], [], []
    for n in names:
        a = arrays.exr[n]
        names_n = CHANNELS.get(n, [n])
        k = len(names_n)
        parts.append(a[..., :k])
        chans += names_n
        fmts += ["float" if is_data(n) else "half"] * k
    dt = np.float16 if all(f == "half" for f in fmts) else np.float32
    if len(parts) == 1 and parts[0].dtype == dt and parts[0].flags.c_contiguous:
        return parts[0], chans, fmts  # beauty alone: the readback array itself, no copy
    return np.concatenate([p.astype(dt, copy=False) for p in parts], axis=2), chans, fmts


def _pixel_hash(px: np.ndarray) -> str:
    """SHA-256 of the pixels' bytes in C order, hashed in place (no copy)."""
    return hashlib.sha256(memoryview(np.ascontiguousarray(px)).cast("B")).hexdigest()


def _write_frame(
    arrays: FrameArrays,
    names,
    base: Path,
    meta: dict,
    want_exr: bool,
    compression: str,
    png_pool: Executor,
) -> dict:
    """Encode one frame (runs in the writer thread). Returns files and pixel hashes.

    The PNG is encoded in `png_pool` while this thread writes the EXR: the two encoders
    are independent, and the frame is done when both are."""
    files, hashes = {}, {}

    def png_part():
        png = arrays.png
        if png.dtype != np.uint8:
            png = np.round(np.clip(png, 0.0, 1.0) * 65535.0).astype(np.uint16)
        p = base.parent / (base.name + ".png")
        write_png(p, png, {k: v for k, v in meta.items() if k != "tsuya:job"})
        return p.name, _pixel_hash(png)

    png_job = png_pool.submit(png_part) if arrays.png is not None else None
    try:
        if want_exr:
            px, chans, fmts = exr_pixels(arrays, names)
            p = base.parent / (base.name + ".exr")
            # An empty DateTime keeps OpenImageIO from stamping the write time (capDate): a
            # rerun of a frame rewrites the same bytes.
            write_exr(p, px, chans, fmts, {**meta, "DateTime": ""}, compression=compression)
            files["exr"], hashes["exr"] = p.name, _pixel_hash(px)
    finally:
        if png_job is not None:  # never left running, even when the EXR failed
            files["png"], hashes["png"] = png_job.result()
    return {"files": files, "pixel_sha256": hashes}


class Cancelled(Exception):
    """`render_job` stopped because its `cancelled` callback said so (frames done, total)."""

    def __init__(self, done: int, total: int):
        super().__init__(f"cancelled after {done} of {total} frames")
        self.done, self.total = done, total


def render_job(
    job: Job,
    frames: list[int] | None = None,
    out_dir: str | Path | None = None,
    renderer: Renderer | None = None,
    progress: Callable[[int, int], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> dict:
    """Render the job's frames (0-based indices; all by default) and write the manifest.

    `cancelled` is asked before each frame; when it answers True the frames already
    started are finished, nothing more is rendered, no manifest is written, and
    `Cancelled` is raised."""
    own = renderer is None
    renderer = renderer or Renderer()
    make_current(renderer.ctx)  # another context (a second Renderer) may be current here
    sp = job.spec
    all_frames = job_frames(sp)
    picked = [all_frames[i] for i in (frames if frames is not None else range(len(all_frames)))]
    out = job.out_dir(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    fr, fitted, _ = build(job, renderer)
    try:
        names = fr.exr_names
        spec_json = sp.model_dump_json()
        # Two readback slots: the writer thread encodes one frame while the next renders.
        pool = [fr.new_arrays(), fr.new_arrays()]
        inflight: list[tuple[Future, dict] | None] = [None, None]
        records = []

        def finish(slot):
            if inflight[slot] is not None:
                fut, rec = inflight[slot]
                rec.update(fut.result())
                inflight[slot] = None

        # The writer thread takes frames in order; each frame's PNG is encoded beside its EXR.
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
                    camera = make_camera(job, f, fitted)
                    drx, dry = relative(f.view, f.light)
                    places = [path.placement(drx, dry) for path in fr.scene.paths]
                    pins = aim.pinned(fr.scene, camera)
                    places = aim.placements_for_frame(fr.scene, camera, places, pins)
                    tm = fr.render(camera, direction(*f.light), places, pool[slot])
                    number = sp.outputs.first_frame + f.index
                    hl = {h.name: list(places[i].position) for i, h in enumerate(sp.highlights)}
                    shapes = {h.name: places[i].record() for i, h in enumerate(sp.highlights)}
                    meta = {
                        "tsuya:job": spec_json,
                        "tsuya:renderer": renderer.fingerprint,
                        "tsuya:frame": number,
                        "tsuya:view": json.dumps(f.view),
                        "tsuya:light": json.dumps(f.light),
                        "tsuya:highlights": json.dumps(hl),
                        "Software": f"tsuya {__version__}",
                    }
                    if any(p.shaped or p.fades for p in fr.scene.paths):
                        meta["tsuya:shapes"] = json.dumps(shapes)
                    rec = {
                        "frame": number,
                        "view": list(f.view),
                        "light": list(f.light),
                        "relative": [drx, dry],
                        "highlights": hl,
                        "shapes": shapes,
                        "timings_ms": {
                            "env": round(tm.env_ms, 3),
                            "draw": round(tm.draw_ms, 3),
                            "readback": round(tm.readback_ms, 3),
                        },
                        "cube_rebuilds": tm.cube_rebuilds,
                        "back_faces_culled": tm.culled,
                    }
                    if any(pins):
                        rec["pins"] = {
                            h.name: pins[i].record() for i, h in enumerate(sp.highlights) if pins[i]
                        }
                    records.append(rec)
                    fut = writer.submit(
                        _write_frame,
                        pool[slot],
                        names,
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
        elapsed = time.perf_counter() - t_start
        for r in records:
            r["fingerprint"] = renderer.fingerprint
        manifest = manifest_io.update(
            out,
            {
                "tsuya": __version__,
                "job": json.loads(spec_json),
                "job_file_base": str(job.base),
                "renderer": renderer.info,
                "fingerprint": renderer.fingerprint,
                "mesh": {**fr.scene.record(), "closed": fr.closed},
                "env": _env_record(sp, fr),
                "proxies": {lay.name: lay.pseudo.record() for lay in fr.layers},
                **_aims_record(fr.scene),
                "frames": records,
            },
            {
                "frames": len(records),
                "seconds": round(elapsed, 3),
                "cube_rebuilds": sum(r["cube_rebuilds"] for r in records),
            },
        )
        return manifest
    finally:
        fr.release()
        if own:
            renderer.release()


def _aims_record(scene: Scene) -> dict:
    """The manifest's `aims` (only where a layer is pinned or has aimed keys): per such
    layer its pin's surface point and each aimed key's solve (tsuya.aim.resolve)."""
    rec = {sl.spec.name: a for sl, a in zip(scene.layers, scene.aims) if a is not None}
    return {"aims": rec} if rec else {}


def _env_record(sp, fr) -> dict:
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

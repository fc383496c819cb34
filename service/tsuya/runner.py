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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .constants import NEAR_MIN_REL
from .cubesize import choose_face_size
from .errors import SpecError
from .gl import textures
from .gl.context import create_context, fingerprint, make_current, renderer_info
from .gl.envmap import LayerEnv
from .gl.programs import Programs
from .gl.shade import DATA_AOVS, FrameArrays, FrameRenderer, GpuLayer, Targets
from .io import manifest as manifest_io
from .io.images import read_image, write_exr, write_png
from .io.meshes import MeshData, load_mesh
from .method.angles import direction, relative
from .method.frame import Camera, Cel
from .sequence import FrameAngles
from .sequence import frames as job_frames
from .spec import FaceMask, Job, TextureMask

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


@dataclass
class Fit:
    """Where the camera looks and how far it stands: from the mesh bounds."""

    target: np.ndarray
    radius: float


def fit(mesh: MeshData) -> Fit:
    """Bounding-sphere fit of the mesh (bbox centre, half the diagonal)."""
    lo, hi = mesh.bounds()
    r = 0.5 * float(np.linalg.norm(hi - lo))
    return Fit((lo + hi) / 2.0, r if r > 0 else 1.0)


def make_camera(job: Job, f: FrameAngles, fitted: Fit) -> Camera:
    """The frame's camera: angles from the frame, distance and target from the spec or the fit."""
    c = job.spec.camera
    w, h = job.spec.resolution
    target = fitted.target if c.target == "auto" else np.asarray(c.target, dtype=np.float64)
    r = fitted.radius * c.fit_margin
    if c.target != "auto":
        r += float(np.linalg.norm(target - fitted.target))
    half = np.radians(c.fov) / 2.0
    half_min = min(half, np.arctan(np.tan(half) * w / h))
    if c.distance == "auto":
        dist = r / np.sin(half_min) if c.projection == "perspective" else 3.0 * r
    else:
        dist = float(c.distance)
    ortho_h = (2.0 * r * max(1.0, h / w)) if c.ortho_height == "auto" else float(c.ortho_height)
    near = max(dist - 1.5 * r, dist * NEAR_MIN_REL)
    far = dist + 1.5 * r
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


def _base_mode(job: Job, mesh: MeshData) -> str:
    want = job.spec.cel.base
    has_tex = mesh.base_texture is not None and mesh.uvs is not None
    if want == "auto":
        return "texture" if has_tex else "vertex" if mesh.colors is not None else "color"
    if want == "texture" and not has_tex:
        raise SpecError(
            "cel.base", f"'texture' asked for, but {mesh.source} has no base texture with UVs"
        )
    if want == "vertex" and mesh.colors is None:
        raise SpecError("cel.base", f"'vertex' asked for, but {mesh.source} has no vertex colours")
    return want


def _face_mask(mask: FaceMask, mesh: MeshData, field: str) -> np.ndarray:
    m = np.zeros(len(mesh.faces), dtype=bool)
    for g in mask.groups:
        if g not in mesh.groups:
            raise SpecError(
                f"{field}.groups",
                f"no part {g!r} in the mesh; it has: {', '.join(sorted(mesh.groups)) or 'none'}",
            )
        m[mesh.groups[g]] = True
    for j, (a, b) in enumerate(mask.ranges):
        if not a < b <= len(mesh.faces):
            raise SpecError(
                f"{field}.ranges[{j}]",
                f"[{a}, {b}) is not a range of the mesh's {len(mesh.faces)} faces",
            )
        m[a:b] = True
    if not m.any():
        raise SpecError(field, "the mask selects no faces")
    return m


def _mask_image(mask: TextureMask, path: Path, field: str, mesh: MeshData) -> np.ndarray:
    if mesh.uvs is None:
        raise SpecError(field, f"a texture mask needs UVs, and {mesh.source} has none")
    img = read_image(path, field=f"{field}.texture", colorspace="linear")
    ch = {
        "alpha": img[..., 3],
        "r": img[..., 0],
        "g": img[..., 1],
        "b": img[..., 2],
        "luminance": img[..., :3] @ np.array([0.2126, 0.7152, 0.0722], np.float32),
    }[mask.channel]
    return np.clip(ch, 0.0, 1.0)[..., None].astype(np.float32)


class _Images:
    """Images read once per job, by path."""

    def __init__(self):
        self._cache: dict[Path, np.ndarray] = {}

    def get(self, path: Path, field: str) -> np.ndarray:
        if path not in self._cache:
            self._cache[path] = read_image(path, field=field)
        return self._cache[path]


def build(
    job: Job, renderer: Renderer, mesh: MeshData | None = None
) -> tuple[FrameRenderer, Fit, MeshData]:
    """Everything that is per job on the GPU: mesh, textures, program, targets."""
    sp = job.spec
    mesh = mesh or load_mesh(job.mesh_path, field="mesh.path", normals=sp.mesh.normals)
    fitted = fit(mesh)
    images = _Images()
    # Everything that can reject the input is checked before anything goes to the GPU.
    prepared = []
    for i, h in enumerate(sp.highlights):
        f = f"highlights[{i}]"
        hl_img = images.get(job.textures[i], f"{f}.texture")
        bg = job.backgrounds[i]
        bg_img = images.get(bg, f"{f}.background.image") if bg else None
        face_mask = _face_mask(h.mask, mesh, f"{f}.mask") if isinstance(h.mask, FaceMask) else None
        mask_img = (
            _mask_image(h.mask, job.mask_textures[i], f"{f}.mask", mesh)
            if isinstance(h.mask, TextureMask)
            else None
        )
        if h.center == "auto":
            pts = (
                mesh.positions[np.unique(mesh.faces[face_mask])]
                if face_mask is not None
                else mesh.positions
            )
            center = (pts.min(axis=0) + pts.max(axis=0)) / 2.0
        else:
            center = np.asarray(h.center, dtype=np.float64)
        prepared.append((h, hl_img, bg_img, face_mask, mask_img, center))
    base = _base_mode(job, mesh)
    ctx = renderer.ctx
    layers = []
    try:
        for h, hl_img, bg_img, face_mask, mask_img, center in prepared:
            hl_tex, pad = textures.upload_highlight(ctx, hl_img)
            bg_tex = (
                textures.upload(ctx, bg_img, repeat_x=True)
                if bg_img is not None
                else textures.constant(ctx, h.background.color)
            )
            env = LayerEnv(hl_tex, pad, bg_tex, tuple(h.footprint), h.background.intensity)
            layers.append(
                GpuLayer(env, center, h.gamma, h.intensity, h.lookup, h.space, face_mask, mask_img)
            )
        return _frame_renderer(job, renderer, mesh, fitted, layers, base)
    except BaseException:
        for lay in layers:
            lay.env.release()
        raise


def _frame_renderer(job, renderer, mesh, fitted, layers, base):
    sp = job.spec
    c = sp.cel
    cel = Cel(c.threshold, c.softness, tuple(c.lit), tuple(c.shade))
    aa = sp.aa
    samples = (
        aa.samples
        if aa.samples is not None
        else (4 if aa.mode == "msaa" else 2 if aa.mode == "ssaa" else 1)
    )
    out = sp.outputs
    targets = Targets(
        width=sp.resolution[0],
        height=sp.resolution[1],
        aa=aa.mode,
        samples=samples,
        aovs=tuple(out.exr.aovs) if out.exr else (),
        exr=out.exr is not None,
        png_bits=out.png.bits if out.png else None,
    )
    # u_base_color multiplies every base source: the material factor for textures and vertex
    # colours (io.meshes: albedo = base_color * colors * texture), the spec's colour otherwise.
    base_color = (
        c.color
        if base == "color"
        else tuple(mesh.base_color[:3])
        if mesh.base_color is not None
        else (1.0, 1.0, 1.0)
    )
    face_size, choice = cube_face_size(job)
    fr = FrameRenderer(
        renderer.ctx,
        renderer.programs,
        mesh,
        fitted.target,
        fitted.radius,
        layers,
        cel,
        base,
        base_color,
        sp.env.mode,
        face_size,
        targets,
        sp.camera.projection,
        mipmaps=None if sp.env.mipmaps == "auto" else sp.env.mipmaps,
    )
    fr.cube_choice = choice
    return fr, fitted, mesh


def cube_face_size(job: Job) -> tuple[int, dict | None]:
    """The cube face size and, for `face_size: "auto"`, how it was chosen (the error model
    of tsuya.cubesize, fitted by `tsuya bench`, from the shading resolution and the smallest footprint)."""
    env = job.spec.env
    if env.face_size != "auto":
        return int(env.face_size), None
    sp = job.spec
    k = (sp.aa.samples or 2) if sp.aa.mode == "ssaa" else 1
    n = min(sp.resolution) * k
    choice = choose_face_size(n, [min(h.footprint) for h in sp.highlights], env.tolerance)
    return choice["face_size"], {"auto": True, **choice}


def exr_pixels(arrays: FrameArrays, names: list[str]) -> tuple[np.ndarray, list[str], list[str]]:
    """(H, W, C) pixels, channel names and formats of an EXR frame."""
    chans, fmts, parts = [], [], []
    for n in names:
        a = arrays.exr[n]
        k = len(CHANNELS[n])
        parts.append(a[..., :k])
        chans += CHANNELS[n]
        fmts += ["float" if n in DATA_AOVS else "half"] * k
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
    fr, fitted, mesh = build(job, renderer)
    try:
        names = fr.target_names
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
                    positions = [path.at(drx, dry) for path in job.paths]
                    tm = fr.render(camera, direction(*f.light), positions, pool[slot])
                    number = sp.outputs.first_frame + f.index
                    hl = {h.name: list(positions[i]) for i, h in enumerate(sp.highlights)}
                    meta = {
                        "tsuya:job": spec_json,
                        "tsuya:renderer": renderer.fingerprint,
                        "tsuya:frame": number,
                        "tsuya:view": json.dumps(f.view),
                        "tsuya:light": json.dumps(f.light),
                        "tsuya:highlights": json.dumps(hl),
                        "Software": f"tsuya {__version__}",
                    }
                    rec = {
                        "frame": number,
                        "view": list(f.view),
                        "light": list(f.light),
                        "relative": [drx, dry],
                        "highlights": hl,
                        "timings_ms": {
                            "env": round(tm.env_ms, 3),
                            "draw": round(tm.draw_ms, 3),
                            "readback": round(tm.readback_ms, 3),
                        },
                        "cube_rebuilds": tm.cube_rebuilds,
                        "back_faces_culled": tm.culled,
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
                "mesh": {
                    "path": str(job.mesh_path),
                    "vertices": len(mesh.positions),
                    "faces": len(mesh.faces),
                    "closed": fr.closed,
                },
                "env": _env_record(sp, fr),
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


def _env_record(sp, fr) -> dict:
    """The manifest's `env`: mode, the face size used and, when automatic, how it was chosen."""
    if sp.env.mode != "cube":
        return {"mode": sp.env.mode, "face_size": None}
    rec = {
        "mode": "cube",
        "face_size": fr.cubes.size if fr.cubes is not None else None,
        "mipmaps": fr.cubes.mipmaps if fr.cubes is not None else None,
    }
    if fr.cube_choice:
        rec["face_size_auto"] = fr.cube_choice
    return rec

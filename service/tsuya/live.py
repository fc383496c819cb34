"""Single frames on a warm context, fast: the service's previews and the key editor.

A `LiveRenderer` keeps the `FrameRenderer`s it built from each job's resolved scene
(tsuya.scene: mesh uploaded, textures, program, targets) in a small LRU keyed by what
`runner.build` depends on, so a frame of a scene it
has seen costs one draw and one readback: camera, light, keys and highlight positions are
per-frame parameters. Frames go through the same `FrameRenderer.render` as the batch
runner, so a preview is the batch output. Call it from the one thread that owns the context.
"""

from __future__ import annotations

import io
import json
import time
from collections import OrderedDict
from dataclasses import replace

import numpy as np

from . import aim, runner
from .method.angles import direction, relative
from .scene import load_job_mesh
from .sequence import FrameAngles
from .spec import Job

# per-frame camera parameters (`runner.make_camera`): not part of the build
_PER_FRAME_CAMERA = (
    "rx",
    "ry",
    "vector",
    "distance",
    "target",
    "fov",
    "ortho_height",
    "fit_margin",
)


def build_key(job: Job) -> str:
    """What `runner.build` depends on: the job less its angles, camera placement, keys,
    positions, sequence and name, plus the folder its relative paths resolve against and
    what the keys decide in the build (a rotated or faded footprint's shader variant; the
    smallest footprint, for automatic settings; the positions and angles are not keyed, so
    the automatic choice is the one made when the scene was built)."""
    s = job.spec.model_dump(mode="json")
    s["camera"] = {k: v for k, v in s["camera"].items() if k not in _PER_FRAME_CAMERA}
    s["light"] = {k: v for k, v in s["light"].items() if k not in ("rx", "ry", "vector")}
    for k in ("sequence", "name", "outputs"):
        s.pop(k, None)
    s["png_bits"] = job.spec.outputs.png.bits if job.spec.outputs.png else None
    for h in s["highlights"]:
        h.pop("keys", None)
        h.pop("position", None)
    s["shaped"] = [p.turns for p in job.shapes]
    if runner.is_automatic(job.spec):  # chosen at build, for the keys' smallest footprint
        s["min_scale"] = [p.min_scale() for p in job.shapes]
    return json.dumps([str(job.base), s], sort_keys=True)


class _Built:
    def __init__(self, fr, fitted):
        self.fr, self.fitted = fr, fitted
        self.arrays = fr.new_arrays()


class LiveRenderer:
    """Built frame renderers of recently seen scenes, on one warm `runner.Renderer`."""

    def __init__(
        self, renderer: runner.Renderer, max_scenes: int = 4, max_triangles: int = 5_000_000
    ):
        self.renderer = renderer
        self.max_scenes = max_scenes
        self.max_triangles = max_triangles
        self._built: OrderedDict[str, _Built] = OrderedDict()
        self._meshes: OrderedDict[tuple, object] = OrderedDict()

    def _get(self, job: Job) -> tuple[_Built, bool]:
        key = build_key(job)
        b = self._built.get(key)
        if b is not None:
            self._built.move_to_end(key)
            return b, False
        mkey = (str(job.mesh_path), job.spec.mesh.normals, job.spec.mesh.turn)
        mesh = self._meshes.get(mkey)
        if mesh is None:
            mesh = load_job_mesh(job, max_triangles=self.max_triangles)
            self._meshes[mkey] = mesh
        self._meshes.move_to_end(mkey)
        while len(self._meshes) > self.max_scenes:
            self._meshes.popitem(last=False)
        fr, fitted, _ = runner.build(job, self.renderer, mesh=mesh)
        b = self._built[key] = _Built(fr, fitted)
        while len(self._built) > self.max_scenes:
            _, old = self._built.popitem(last=False)
            old.fr.release()
        return b, True

    def frame(
        self, job: Job, f: FrameAngles, positions: list[tuple[float, float]] | None = None
    ) -> tuple[np.ndarray, dict]:
        """The job's PNG pixels (H, W, 4) for frame angles `f` (a copy), and timings.

        positions: per-layer (u, v) overriding the keys (None entries keep the keyed one)."""
        if job.spec.outputs.png is None:
            raise ValueError("a live frame needs outputs.png")
        t0 = time.perf_counter()
        b, rebuilt = self._get(job)
        t1 = time.perf_counter()
        drx, dry = relative(f.view, f.light)
        camera = runner.make_camera(job, f, b.fitted)
        scene = b.fr.scene  # the job's keys are per frame here: aimed ones solved on its scene
        keyed = [p.placement(drx, dry) for p in aim.resolve(scene, job).paths]
        keyed = aim.placements_for_frame(scene, camera, keyed)
        if positions is not None:  # an override moves the highlight; the keyed shape stays
            keyed = [
                k if o is None else replace(k, u=float(o[0]), v=float(o[1]))
                for k, o in zip(keyed, positions)
            ]
        tm = b.fr.render(camera, direction(*f.light), keyed, b.arrays)
        png = b.arrays.png.copy()
        return png, {
            "positions": [[float(k.u), float(k.v)] for k in keyed],
            "shapes": [
                {"scale": list(k.scale), "rotation": k.rotation, "opacity": k.opacity}
                for k in keyed
            ],
            "relative": [drx, dry],
            "camera": {
                "distance": round(float(camera.distance), 6),
                "target": np.round(camera.target, 6).tolist(),
            },
            "rebuilt": rebuilt,
            "build_ms": round((t1 - t0) * 1e3, 2),
            "env_ms": round(tm.env_ms, 2),
            "draw_ms": round(tm.draw_ms, 2),
            "readback_ms": round(tm.readback_ms, 2),
            "cube_rebuilds": tm.cube_rebuilds,
            "face_size": b.fr.cubes.size if b.fr.cubes is not None else None,
        }

    def piece_at(self, job: Job, f: FrameAngles, x: float, y: float) -> int:
        """The piece id (io/pieces.py; -1: none) the job's frame shows at pixel (x, y)
        (x right, y down from the top-left; pixel centres at +0.5), for click-to-pick.
        A ray cast on the job's resolved scene (`Scene.piece_at`): no draw."""
        b, _ = self._get(job)
        camera = runner.make_camera(job, f, b.fitted)
        return int(b.fr.scene.piece_at(camera, np.array([x]), np.array([y]))[0])

    def release(self):
        """Release every built renderer (not the context)."""
        for b in self._built.values():
            b.fr.release()
        self._built.clear()
        self._meshes.clear()


def encode_png(pixels: np.ndarray, fmt: str = "png") -> bytes:
    """In-memory PNG (zlib level 1) or WebP of (H, W, 4) uint8 or float (16-bit) pixels."""
    from PIL import Image

    if pixels.dtype != np.uint8:
        pixels = np.round(np.clip(pixels, 0.0, 1.0) * 255.0).astype(np.uint8)
    buf = io.BytesIO()
    img = Image.fromarray(pixels, "RGBA")
    if fmt == "webp":
        img.save(buf, format="WEBP", quality=90)
    else:
        img.save(buf, format="PNG", compress_level=1)
    return buf.getvalue()

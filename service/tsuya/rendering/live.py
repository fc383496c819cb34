"""Single frames, warm: the service's previews, the key editor and `tsuya.preview`.

A `LiveRenderer` keeps the GPU scenes (rendering.gpu.upload) it built from each job's
resolved scene in a small LRU keyed by what the build depends on (`build_key`), so a
frame of a scene it has seen costs one draw and one readback: camera, light, keys and
highlight positions are per frame. Frames go through the batch's own frame step
(rendering.frame) and `FrameRenderer.render`, so a preview is the batch's frame. Every
call takes a turn on the engine (rendering.engine): any thread may call it.
"""

from __future__ import annotations

import io
import json
import time
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import numpy as np
from PIL import Image

from ..gl.shade import FrameRenderer
from ..io.meshes import MeshData
from ..quality.auto import is_automatic
from ..scene import Scene, build_scene, gaze_key, load_job_mesh, mesh_key
from ..sequence import FrameAngles
from ..spec import Job
from .engine import Engine, shared
from .frame import frame_inputs
from .gpu import upload

# per-frame camera parameters (tsuya.camera): not part of the build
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
    """What a build depends on: the job less its angles, camera placement, keys,
    positions, sequence and name, plus the folder its relative paths resolve against and
    what the keys decide in the build (a rotated or faded footprint's shader variant; the
    smallest footprint, for automatic settings; the positions and angles are not keyed, so
    the automatic choice is the one made when the scene was built) and, where the eyes
    look at the camera, the first frame's camera (`scene.gaze_key`)."""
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
    s["gaze"] = gaze_key(job)  # look_at "camera": the first frame's camera poses the eyes
    if is_automatic(job.spec):  # chosen at build, for the keys' smallest footprint
        s["min_scale"] = [p.min_scale() for p in job.shapes]
    return json.dumps([str(job.base), s], sort_keys=True)


class _Built:
    def __init__(self, fr: FrameRenderer):
        self.fr = fr
        self.arrays = fr.new_arrays()


class LiveRenderer:
    """GPU scenes of recently seen jobs (at most `max_scenes`) on one engine (default the
    process's), meshes of up to `max_triangles` triangles."""

    def __init__(
        self,
        engine: Engine | None = None,
        max_scenes: int = 4,
        max_triangles: int = 5_000_000,
    ):
        self.engine = engine or shared()
        self.max_scenes = max_scenes
        self.max_triangles = max_triangles
        self._built: OrderedDict[str, _Built] = OrderedDict()
        self._meshes: OrderedDict[tuple[object, ...], MeshData] = OrderedDict()

    def _get(self, job: Job) -> tuple[_Built, bool]:
        """The GPU scene of `job` (built now unless seen), and whether it was built now;
        in a turn."""
        key = build_key(job)
        b = self._built.get(key)
        if b is not None:
            self._built.move_to_end(key)
            return b, False
        mkey = mesh_key(job)
        mesh = self._meshes.get(mkey)
        if mesh is None:
            mesh = load_job_mesh(job, max_triangles=self.max_triangles)
            self._meshes[mkey] = mesh
        self._meshes.move_to_end(mkey)
        while len(self._meshes) > self.max_scenes:
            self._meshes.popitem(last=False)
        b = self._built[key] = _Built(upload(build_scene(job, mesh), self.engine, draft=True))
        while len(self._built) > self.max_scenes:
            _, old = self._built.popitem(last=False)
            old.fr.release()
        return b, True

    def frame(
        self,
        job: Job,
        angles: FrameAngles,
        positions: Sequence[tuple[float, float] | None] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """The job's PNG pixels (H, W, 4) at frame angles `angles` (a copy), and what was
        drawn: positions, shapes, the relative rotation, the camera, timings, each
        pinned layer's pin at this frame (aim.PinnedAt's record; None where not pinned),
        and the settings it was drawn at (`settings`: a draft's where the job left them
        `auto`, quality.auto.choose_settings with `draft`).

        positions: per layer a (u, v) overriding the keys (None entries keep the keyed one)."""
        if job.spec.outputs.png is None:
            raise ValueError("a live frame needs outputs.png")
        with self.engine.current():
            t0 = time.perf_counter()
            b, rebuilt = self._get(job)
            t1 = time.perf_counter()
            inputs = frame_inputs(job, b.fr.scene, angles, positions)
            tm = b.fr.render(inputs.camera, inputs.light, inputs.placements, b.arrays)
            assert b.arrays.png is not None  # outputs.png, checked above
            png = b.arrays.png.copy()
            face_size = b.fr.cubes.size if b.fr.cubes is not None else None
            st = b.fr.settings
        keyed, camera = inputs.placements, inputs.camera
        return png, {
            "positions": [[float(k.u), float(k.v)] for k in keyed],
            "shapes": [
                {"scale": list(k.scale), "rotation": k.rotation, "opacity": k.opacity}
                for k in keyed
            ],
            "relative": list(inputs.relative),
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
            "face_size": face_size,
            "pins": [None if p is None else p.record() for p in inputs.pins],
            # what the frame was drawn at: a draft's where the job says `auto`
            "settings": {
                "env": {"mode": st.mode, "face_size": st.face_size},
                "aa": {"mode": st.aa, "samples": st.samples},
                "draft": bool(st.auto and st.auto.get("draft")),
            },
        }

    def scene(self, job: Job) -> Scene:
        """The resolved scene the job's frames are drawn on (its GPU scene built now
        unless seen): what the editor picks, aims and maps on, with no draw. Its job may
        be an earlier one that differs only per frame (see `frame_inputs`)."""
        with self.engine.current():
            b, _ = self._get(job)
        return b.fr.scene

    def piece_at(self, job: Job, angles: FrameAngles, x: float, y: float) -> int:
        """The piece id (io/pieces.py; -1: none) the job's frame shows at pixel (x, y)
        (x right, y down from the top-left; pixel centres at +0.5), for click-to-pick.
        A ray cast on the job's resolved scene (`Scene.piece_at`): no draw."""
        scene = self.scene(job)
        camera = frame_inputs(job, scene, angles).camera
        return int(scene.piece_at(camera, np.array([x]), np.array([y]))[0])

    def release(self) -> None:
        """Release every GPU scene (not the context)."""
        self._meshes.clear()
        if not self._built:
            return
        with self.engine.current():
            for b in self._built.values():
                b.fr.release()
            self._built.clear()


def encode_png(pixels: np.ndarray, fmt: str = "png") -> bytes:
    """In-memory PNG (zlib level 1) or WebP of (H, W, 4) uint8 or float (16-bit) pixels."""
    if pixels.dtype != np.uint8:
        pixels = np.round(np.clip(pixels, 0.0, 1.0) * 255.0).astype(np.uint8)
    buf = io.BytesIO()
    img = Image.fromarray(pixels, "RGBA")
    if fmt == "webp":
        img.save(buf, format="WEBP", quality=90)
    else:
        img.save(buf, format="PNG", compress_level=1)
    return buf.getvalue()

"""The key editor's engine, below HTTP: scenes on disk, one warm GL context, a built
`FrameRenderer` kept per scene, one frame per request.

A scene is a folder `STORAGE/ui/scenes/ID/` holding its files (mesh, highlight
textures, backgrounds) and `scene.json` (its owner, the file names, the mesh's parts and
the layers' starting values). The page's state (angles, keys, gamma, O, ...) travels
with every request: the server keeps no editing state, so a reload loses nothing that
the page saved in localStorage.

Every frame goes through the batch path's own code: the request becomes a job spec
(`scene_spec`), validated by `spec.parse_spec`, built by `runner.build` and drawn by
`FrameRenderer.render` with `runner.make_camera` and the key paths of `spec.KeyFile`
(exactly as `runner.render_job` does per frame). The built renderer is cached under a
key of everything that `build` depends on (mesh, textures, gamma, O, footprint, mask,
resolution, anti-aliasing, env); angles and (u, v) positions are per-frame arguments.
GL runs on one thread of its own (a context is current on one thread).
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import tempfile
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ImageError, MeshError, SpecError, TsuyaError
from ..io.atomic import write_bytes

SCENE_RE = re.compile(r"^[0-9a-f]{32}$")
MAX_LIVE = 4  # built renderers kept (one per recently used scene)

# The project's sample keys (jobs/keys/*.json), so the demo starts with something to see.
DEMO_KEYS = [
    {
        "version": 1,
        "interpolation": "smooth",
        "v_range": [0.22, 0.4],
        "keys": [
            {"view": {"rx": 0, "ry": 0}, "light": {"rx": -30, "ry": -90}, "u": 0.44, "v": 0.30},
            {"view": {"rx": 0, "ry": 0}, "light": {"rx": -30, "ry": 0}, "u": 0.50, "v": 0.30},
            {"view": {"rx": 0, "ry": 0}, "light": {"rx": -30, "ry": 90}, "u": 0.56, "v": 0.30},
            {"view": {"rx": 0, "ry": 0}, "light": {"rx": -30, "ry": 180}, "u": 0.50, "v": 0.30},
            {"view": {"rx": -20, "ry": 0}, "light": {"rx": -30, "ry": 45}, "u": 0.53, "v": 0.26},
            {"view": {"rx": 0, "ry": 0}, "light": {"rx": 10, "ry": 0}, "u": 0.50, "v": 0.36},
        ],
    },
    {
        "version": 1,
        "interpolation": "linear",
        "v_range": [0.3, 0.5],
        "keys": [
            {"view": {"rx": 0, "ry": 0}, "light": {"rx": -20, "ry": -60}, "u": 0.47, "v": 0.42},
            {"view": {"rx": 0, "ry": 0}, "light": {"rx": -20, "ry": 60}, "u": 0.53, "v": 0.42},
        ],
    },
]

DEMO_CEL = {"threshold": 0.05, "softness": 0.04, "lit": [1.0, 1.0, 1.0], "shade": [0.55, 0.5, 0.72]}


def _layer(
    name,
    texture,
    *,
    footprint,
    gamma,
    keys=None,
    intensity=1.0,
    lookup="reflect",
    mask=None,
    background=None,
    position=(0.5, 0.5),
) -> dict:
    kf = keys or {"version": 1, "interpolation": "smooth", "v_range": [0.0, 1.0], "keys": []}
    return {
        "name": name,
        "texture": texture,
        "background": background,
        "mask": mask,
        "lookup": lookup,
        "footprint": list(footprint),
        "gamma": gamma,
        "intensity": intensity,
        "center": "auto",
        "position": list(position),
        "interpolation": kf["interpolation"],
        "v_range": list(kf["v_range"]),
        "keys": kf["keys"],
    }


# ================================================================ the request -> a job spec


def _keyfile(layer: dict) -> dict:
    return {
        "version": 1,
        "interpolation": layer.get("interpolation", "smooth"),
        "v_range": layer.get("v_range", [0.0, 1.0]),
        "keys": layer.get("keys", []),
    }


def scene_spec(
    scene: dict,
    state: dict,
    *,
    sequence: dict | None = None,
    name: str = "editor",
    outputs: dict | None = None,
) -> dict:
    """The job spec of the page's state on this scene (paths relative to the scene folder).

    `state`: view, light, resolution, aa, env and per layer gamma, center, footprint,
    intensity, interpolation, v_range, keys, position (see routes.RenderRequest)."""
    layers = state.get("layers") or []
    if len(layers) != len(scene["layers"]):
        raise SpecError(
            "layers",
            f"this scene has {len(scene['layers'])} highlight layer(s); "
            f"the request sent {len(layers)}",
        )
    hl = []
    for sl, pl in zip(scene["layers"], layers):
        h = {
            "name": sl["name"],
            "texture": sl["texture"],
            "footprint": pl["footprint"],
            "position": pl["position"],
            "keys": _keyfile(pl),
            "center": pl["center"],
            "gamma": pl["gamma"],
            "intensity": pl["intensity"],
            "lookup": sl["lookup"],
        }
        mask = sl.get("mask")
        if pl.get("mask_groups") is not None:  # the page's choice of parts; [] = the whole mesh
            mask = {"groups": list(pl["mask_groups"])} if pl["mask_groups"] else None
        if mask:
            h["mask"] = mask
        if sl.get("background"):
            h["background"] = {"image": sl["background"]}
        hl.append(h)
    r = int(state.get("resolution", 384))
    env = state.get("env") or {"mode": "cube", "face_size": "auto"}
    return {
        "version": 1,
        "name": name,
        "mesh": {"path": scene["mesh"]},
        "resolution": [r, r],
        "camera": {"rx": state["view"]["rx"], "ry": state["view"]["ry"], "fov": 30},
        "light": {"rx": state["light"]["rx"], "ry": state["light"]["ry"]},
        "sequence": sequence or {"kind": "still"},
        "cel": scene.get("cel") or {},
        "highlights": hl,
        "env": env,
        "aa": {"mode": state.get("aa", "none"), "samples": 2},
        "outputs": outputs or {"name": "preview", "exr": None, "png": {"bits": 8}},
    }


def curves(layer: dict, samples: int = 361) -> dict:
    """The layer's two key curves, sampled by the renderer's own interpolation
    (`KeyFile.path(...).at`), and its keys' relative angles."""
    from pydantic import ValidationError

    from ..method.angles import relative
    from ..spec import HighlightLayer, KeyFile, _raise_validation, key_path

    try:
        kf = KeyFile.model_validate(_keyfile(layer))
    except ValidationError as e:
        _raise_validation(e, "keys")
    pos = tuple(layer.get("position", (0.5, 0.5)))
    try:
        path = key_path(HighlightLayer(texture="x", position=pos), kf, "layer")
    except SpecError as e:
        raise SpecError("keys", e.reason) from None
    a = np.linspace(-180.0, 180.0, samples)
    u, _ = path.at(np.zeros_like(a), a)
    _, v = path.at(a, np.zeros_like(a))
    ks = []
    for k in kf.keys:
        drx, dry = relative((k.view.rx, k.view.ry), (k.light.rx, k.light.ry))
        ks.append({"drx": drx, "dry": dry, "u": k.u, "v": k.v})
    return {
        "angles": a.round(6).tolist(),
        "u": np.asarray(u).round(6).tolist(),
        "v": np.asarray(v).round(6).tolist(),
        "keys": ks,
        "n": path.n,
    }


def validate_keyfile(data: Any, field: str = "keys") -> dict:
    """A key file as `spec.KeyFile` reads it (the versioned JSON); conflicts named."""
    from pydantic import ValidationError

    from ..method.keys import KeyConflict
    from ..spec import KEYS_VERSION, KeyFile, _raise_validation

    if isinstance(data, dict) and "version" in data and data["version"] != KEYS_VERSION:
        raise SpecError(
            f"{field}.version",
            f"unsupported key file version {data['version']!r} (this Tsuya reads {KEYS_VERSION})",
        )
    try:
        kf = KeyFile.model_validate(data)
    except ValidationError as e:
        _raise_validation(e, field)
    try:
        kf.path((0.5, 0.5))
    except KeyConflict as e:
        raise SpecError(field, str(e)) from None
    return kf.model_dump(mode="json")


# ================================================================ the engine


class Editor:
    def __init__(self, settings, gl=None):
        self.settings = settings
        self.root = Path(settings.storage) / "ui"
        self.scenes_dir = self.root / "scenes"
        self.scenes_dir.mkdir(parents=True, exist_ok=True)
        self.gl = gl  # the process's GLThread (tsuya.gl_thread); None: one of its own
        self.pool = (
            ThreadPoolExecutor(max_workers=1, thread_name_prefix="tsuya-ui-gl")
            if gl is None
            else None
        )
        self.renderer = None
        self.error: str | None = None
        self.live = None  # a tsuya.live.LiveRenderer, made on the GL thread
        self._demo_lock = threading.Lock()
        self.stats: list[float] = []

    # ------------------------------------------------------------ scenes
    def scene_dir(self, sid: str) -> Path:
        return self.scenes_dir / sid

    def scene(self, sid: str, owner: str) -> dict:
        from ..errors import NotFound

        if not SCENE_RE.match(sid or ""):
            raise NotFound("scene", f"no scene {sid!r}")
        p = self.scene_dir(sid) / "scene.json"
        try:
            sc = json.loads(p.read_text())
        except (OSError, ValueError):
            raise NotFound(
                "scene", f"no scene {sid!r} (it may have been removed; load it again)"
            ) from None
        if sc.get("owner") != owner:
            raise NotFound("scene", f"no scene {sid!r}")
        return sc

    def _save_scene(self, folder: Path, sc: dict) -> dict:
        write_bytes(folder / "scene.json", json.dumps(sc, indent=1).encode())
        return sc

    def _new_folder(self) -> tuple[str, Path]:
        sid = uuid.uuid4().hex
        folder = self.scene_dir(sid)
        folder.mkdir(parents=True)
        return sid, folder

    def _demo_assets(self) -> Path:
        from ..demo import make_demo_assets

        d = self.root / "demo-assets"
        with self._demo_lock:
            if not (d / "sparkle.png").is_file():
                tmp = Path(tempfile.mkdtemp(prefix=".demo-", dir=self.root))
                make_demo_assets(tmp)
                shutil.rmtree(d, ignore_errors=True)
                os.replace(tmp, d)
        return d

    def create_demo(self, owner: str) -> dict:
        src = self._demo_assets()
        sid, folder = self._new_folder()
        for n in ("head.glb", "hair_band.png", "sparkle.png"):
            try:
                os.link(src / n, folder / n)
            except OSError:
                shutil.copyfile(src / n, folder / n)
        sc = {
            "id": sid,
            "owner": owner,
            "kind": "demo",
            "name": "demo",
            "created": time.time(),
            "mesh": "head.glb",
            "groups": ["head", "hair", "eyes"],
            "cel": DEMO_CEL,
            "view": {"rx": -10.0, "ry": 0.0},
            "light": {"rx": -30.0, "ry": 30.0},
            "layers": [
                _layer(
                    "hair_band",
                    "hair_band.png",
                    footprint=(0.55, 0.12),
                    gamma=0.9,
                    intensity=0.9,
                    mask={"groups": ["hair"]},
                    keys=DEMO_KEYS[0],
                    position=(0.5, 0.3),
                ),
                _layer(
                    "sparkle",
                    "sparkle.png",
                    footprint=(0.1, 0.14),
                    gamma=0.0,
                    lookup="normal",
                    mask={"groups": ["eyes"]},
                    keys=DEMO_KEYS[1],
                    position=(0.5, 0.42),
                ),
            ],
        }
        return self._save_scene(folder, sc)

    def create_upload(self, owner: str, files: dict[str, tuple[Any, str | None]]) -> dict:
        """files: field -> (binary stream, filename). mesh and texture are required; keys
        and background optional. Each is checked by the renderer's own loaders; an error
        names its field."""
        from ..errors import Unsupported
        from ..io.meshes import load_mesh
        from ..io.uploads import asset_kind, copy_limited
        from ..io.uploads import check_file as check_asset

        want = {"mesh": "mesh", "texture": "image", "keys": "keys", "background": "image"}
        for f in ("mesh", "texture"):
            if f not in files:
                raise SpecError(f, "no file given (a mesh and a highlight texture are required)")
        sid, folder = self._new_folder()
        try:
            names = {}
            for field, (stream, filename) in files.items():
                if field not in want:
                    raise SpecError(field, f"unknown upload field; use {', '.join(want)}")
                kind, ext = asset_kind(filename, field)
                if kind != want[field]:
                    raise Unsupported(
                        field, f"{filename!r} is a {kind} file; {field} takes a {want[field]} file"
                    )
                name = f"{field}.{ext}"
                _, size = copy_limited(stream, folder / name, self.settings.max_upload_bytes, field)
                if size == 0:
                    err = (
                        MeshError
                        if kind == "mesh"
                        else ImageError
                        if kind == "image"
                        else SpecError
                    )
                    raise err(field, f"{filename!r} is empty")
                check_asset(folder / name, kind, self.settings, field, filename or name)
                names[field] = (name, filename)
            mesh = load_mesh(
                folder / names["mesh"][0], field="mesh", max_triangles=self.settings.max_triangles
            )
            keys = None
            if "keys" in names:
                keys = validate_keyfile(json.loads((folder / names["keys"][0]).read_text()), "keys")
            stem = Path(names["texture"][1] or "highlight").stem
            lname = re.sub(r"[^A-Za-z0-9_]", "_", stem) or "highlight"
            if not re.match(r"^[A-Za-z_]", lname):
                lname = "h_" + lname
            sc = {
                "id": sid,
                "owner": owner,
                "kind": "upload",
                "created": time.time(),
                "name": Path(names["mesh"][1] or "mesh").stem,
                "mesh": names["mesh"][0],
                "files": {f: n[1] for f, n in names.items()},
                "groups": sorted(mesh.groups),
                "cel": {},
                "view": {"rx": 0.0, "ry": 0.0},
                "light": {"rx": -30.0, "ry": 30.0},
                "layers": [
                    _layer(
                        lname,
                        names["texture"][0],
                        footprint=(0.3, 0.12),
                        gamma=1.0,
                        keys=keys,
                        background=names.get("background", (None,))[0],
                        position=(0.5, 0.35),
                    )
                ],
            }
            return self._save_scene(folder, sc)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise

    def image_png(self, sc: dict, name: str) -> bytes:
        """A scene image as an 8-bit sRGB straight-alpha PNG, for the lat-long panel."""
        from PIL import Image

        from ..io.color import srgb_encode
        from ..io.images import read_image

        p = self.scene_dir(sc["id"]) / name
        cache = p.with_name(f".{p.name}.preview.png")
        if cache.is_file():
            return cache.read_bytes()
        img = read_image(p, field="image", max_pixels=self.settings.max_image_pixels)
        a = img[..., 3:4]
        straight = np.where(a > 0, img[..., :3] / np.where(a > 0, a, 1), 0)
        rgba = np.concatenate([srgb_encode(np.clip(straight, 0, 1)), a], axis=2)
        im = Image.fromarray(np.round(np.clip(rgba, 0, 1) * 255).astype(np.uint8), "RGBA")
        im.thumbnail((1024, 512))
        buf = io.BytesIO()
        im.save(buf, "PNG")
        data = buf.getvalue()
        cache.write_bytes(data)
        return data

    # ------------------------------------------------------------ rendering
    def _gl(self, fn, *args):
        if self.gl is not None:
            return self.gl.call(lambda _live: fn(*args))
        return self.pool.submit(fn, *args).result()

    def _ensure_renderer(self):
        if self.gl is not None:  # the shared GL thread's renderers
            from ..errors import RenderError

            if not self.gl.ready:
                raise RenderError("renderer", f"no GL context: {self.gl.error}")
            self.renderer, self.live = self.gl.renderer, self.gl.live
            return
        if self.renderer is None:
            from ..live import LiveRenderer
            from ..runner import Renderer

            try:
                self.renderer = Renderer()
            except TsuyaError as e:
                self.error = str(e)
                raise
            self.live = LiveRenderer(
                self.renderer, max_scenes=MAX_LIVE, max_triangles=self.settings.max_triangles
            )

    def render(self, sc: dict, state: dict) -> tuple[bytes, dict]:
        """One frame of the page's state: (PNG bytes, info)."""
        try:
            return self._render(sc, state)
        except (
            TsuyaError
        ) as e:  # name the layer as the page shows it: highlights[0].gamma -> hair_band.gamma
            m = re.match(r"^highlights\[(\d+)\]\.?(.*)$", e.field or "")
            if m and int(m.group(1)) < len(sc["layers"]):
                name = sc["layers"][int(m.group(1))]["name"]
                raise type(e)(f"{name}.{m.group(2)}" if m.group(2) else name, e.reason) from None
            raise

    def _render(self, sc: dict, state: dict) -> tuple[bytes, dict]:
        from ..spec import parse_spec

        t0 = time.perf_counter()
        spec = scene_spec(sc, state)
        job = parse_spec(spec, self.scene_dir(sc["id"]))
        override = state.get("override")
        if override is not None:
            i = int(override.get("layer", 0))
            if not 0 <= i < len(job.paths):
                raise SpecError("override.layer", f"no layer {i} (the scene has {len(job.paths)})")
        arr, info = self._gl(self._render_gl, job, state, override)
        t1 = time.perf_counter()
        from ..live import encode_png

        data = encode_png(arr)
        ms = (time.perf_counter() - t0) * 1e3
        info.update(total_ms=round(ms, 2), encode_ms=round((time.perf_counter() - t1) * 1e3, 2))
        self.stats = (self.stats + [ms])[-1000:]
        return data, info

    def _render_gl(self, job, state, override):
        from ..sequence import FrameAngles

        self._ensure_renderer()
        view = (float(state["view"]["rx"]), float(state["view"]["ry"]))
        light = (float(state["light"]["rx"]), float(state["light"]["ry"]))
        positions = None
        if override is not None:
            i = int(override.get("layer", 0))
            u, v = float(override["u"]), float(override["v"])
            if not (np.isfinite(u) and np.isfinite(v)):
                raise SpecError("override", "u and v must be finite numbers")
            positions = [None] * len(job.paths)
            positions[i] = (u % 1.0, v)
        return self.live.frame(job, FrameAngles(0, view, light), positions)

    def close(self):
        if self.gl is not None:  # the shared GL thread is the server's to close
            return

        def _release():
            if self.live is not None:
                self.live.release()
            if self.renderer is not None:
                self.renderer.release()
                self.renderer = None

        try:
            self.pool.submit(_release).result(timeout=10)
        except Exception:
            pass
        self.pool.shutdown(wait=False)

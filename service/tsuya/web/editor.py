"""The key editor's engine, below HTTP: scenes on disk (`scenes.SceneStore`), the process's
warm GL context, a built `FrameRenderer` kept per scene, one frame (or one pick) per request.

The page's state (angles, camera, keys, masks, gamma, proxy, ...) travels with every
request: the server keeps no editing state, so a reload loses nothing that the page saved
in localStorage.

Every frame goes through the batch path's own code: the request becomes a job spec
(`jobspec.scene_spec`), validated by `spec.parse_spec`, resolved by `scene.build_scene`,
uploaded by `rendering.gpu.upload` and drawn by `FrameRenderer.render` from the frame
step (`rendering.frame.frame_inputs`: the camera and the key paths of `spec.KeyFile`),
exactly as `rendering.batch.render_job` does per frame. `rendering.live` caches the built
renderer under a key of everything the build depends on (mesh, pose, turn, framing,
textures, gamma, proxy, footprint, mask, pins, resolution, anti-aliasing, env); angles,
camera distance, target and fov, and the keyed positions are per frame. A click on the
preview is answered by the same built scene (`LiveRenderer.scene`: a ray cast, no draw):
the piece under it (`pick`), the (u, v) that puts a layer's highlight there (`aim`, the
solver of aimed keys and pins, tsuya.aim), the region of a piece under it (`region`),
and the frame's map the page draws its overlays and handles from (`frame_map`,
web.surface). A drag on the model is a render whose dragged position gives the pixel:
it is solved on the built scene, then drawn, in one request. GL calls take turns on the
process's engine (`rendering.engine`).
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..aim import aim_at, key_camera, layer_index, pinned, placements_for_frame, resolve
from ..camera import make_camera
from ..errors import NotFound, SpecError, TsuyaError
from ..io.jsondoc import loads
from ..method.angles import relative, wrap
from ..rendering.live import LiveRenderer, encode_png
from . import surface
from .jobspec import overrides, sampled, scene_spec
from .scenes import SceneStore

MAX_LIVE = 4  # built renderers kept (one per recently used scene)
MAX_KEYFILE = 8 * 1024 * 1024  # bytes of a key file the page sends back

__all__ = ["Editor", "scene_spec"]


class Editor:
    """The editor of a service process. `live`: the service's warm previewer
    (`rendering.live.LiveRenderer`, shared with /v1/preview; None: one of its own on the
    process's engine, as the bench runs it); `store` (the job table) charges scenes to
    their owners' storage quota and records their use; `assets` stores a scene's files as
    service assets for the jobs it submits."""

    def __init__(self, settings, live: LiveRenderer | None = None, store=None, assets=None):
        self.settings = settings
        self.root = Path(settings.storage) / "ui"
        self.store = SceneStore(self.root, settings, table=store)
        self.assets = assets
        self.own_live = live is None
        self.live = live or LiveRenderer(max_scenes=MAX_LIVE, max_triangles=settings.max_triangles)
        self.stats: list[float] = []
        self._splits: dict = {}  # pieces split into regions (web.surface.region_under)

    # ------------------------------------------------------------ scenes
    def scene_dir(self, sid: str) -> Path:
        return self.store.folder(sid)

    def scene(self, sid: str, owner: str) -> dict:
        return self.store.get(sid, owner)

    def create_demo(self, owner: str, which: str = "head") -> dict:
        return self.store.create_demo(owner, which)

    def create_upload(self, owner: str, files) -> dict:
        return self.store.create_upload(owner, files)

    def add_layer(self, sid: str, owner: str, stock=None, upload=None) -> dict:
        return self.store.add_layer(sid, owner, stock, upload)

    def add_texture(self, sid: str, owner: str, stock=None, upload=None) -> tuple[dict, str]:
        return self.store.add_texture(sid, owner, stock, upload)

    def image_png(self, sc: dict, name: str) -> bytes:
        """A layer's texture or background as PNG; NotFound for a name the scene lacks."""
        allowed = {x for lay in sc["layers"] for x in (lay.get("texture"), lay.get("background"))}
        allowed |= set(sc.get("textures") or {})
        if name not in allowed - {None}:
            raise NotFound("name", f"the scene has no image {name!r}")
        return self.store.image_png(sc, name)

    def info(self, jobs: bool) -> dict:
        """What the page needs to know of the server (`jobs`: POST /v1/jobs is served)."""
        from ..version import __version__

        return {
            "version": __version__,
            "auth": bool(self.settings.tokens),
            "jobs": jobs,
            "max_resolution": 1024,
            "max_upload_bytes": self.settings.max_upload_bytes,
        }

    @staticmethod
    def keyfile(raw: bytes, name: str) -> tuple[str, str]:
        """A key file (JSON) checked as the renderer reads it: (its text, a file name)."""
        from .jobspec import validate_keyfile

        if len(raw) > MAX_KEYFILE:
            raise SpecError("keys", f"over {MAX_KEYFILE // (1024 * 1024)} MiB")
        kf = validate_keyfile(loads(raw, "keys"), "keys")
        fname = re.sub(r"[^A-Za-z0-9_.-]", "_", name)[:64] or "keys"
        return json.dumps(kf, indent=1) + "\n", f"{fname}.json"

    def jobspec(self, sc: dict, state: dict, sequence: dict, name: str, exr: bool) -> dict:
        """The page's state as a job spec for POST /v1/jobs: checked by the spec's own rules
        against the scene's files, which are then stored as the owner's service assets
        (content-addressed) and referenced by `sha256:HEX`; keys inline. -> {spec, frames}."""
        from ..jobs.submit import check_limits
        from ..spec import parse_spec

        outputs: dict[str, object] = {
            "name": name,
            "png": {"bits": 8},
            "exr": {"aovs": []} if exr else None,
        }
        spec = scene_spec(sc, state, sequence=sequence, name=name, outputs=outputs)
        folder = self.scene_dir(sc["id"])
        job = self._named(sc, state, lambda: parse_spec(spec, folder))
        check_limits(self.settings, job)
        if self.assets is None:
            raise SpecError("jobs", "this server does not take jobs")
        refs: dict[str, str] = {}

        def ref(file: str, field: str) -> str:
            if file not in refs:
                with open(folder / file, "rb") as fh:
                    row, _ = self.assets.ingest(sc["owner"], fh, file, field)
                refs[file] = f"sha256:{row['sha256']}"
            return refs[file]

        spec["mesh"]["path"] = ref(spec["mesh"]["path"], "mesh.path")
        for i, h in enumerate(spec["highlights"]):
            h["texture"] = ref(h["texture"], f"highlights[{i}].texture")
            if h.get("background", {}).get("image"):
                h["background"]["image"] = ref(
                    h["background"]["image"], f"highlights[{i}].background.image"
                )
        return {"spec": spec, "frames": job.spec.frame_count()}

    def package(self, sc: dict, state: dict, sequence: dict, name: str, exr: bool) -> bytes:
        """The saved scene (package.py): a zip with the job, key files and assets."""
        from . import package

        folder = self.scene_dir(sc["id"])
        return self._named(sc, state, lambda: package.build(folder, sc, state, sequence, name, exr))

    # ------------------------------------------------------------ rendering
    def _named(self, sc: dict, state: dict, fn):
        """fn(), its errors naming the layer as the page shows it: highlights[0].gamma ->
        hair_band.gamma."""
        try:
            return fn()
        except TsuyaError as e:
            m = re.match(r"^highlights\[(\d+)\]\.?(.*)$", e.field or "")
            layers = state.get("layers") or []
            if m and int(m.group(1)) < len(layers):
                pl = layers[int(m.group(1))]
                name = pl.get("name") or sc["layers"][int(m.group(1))]["name"]
                raise type(e)(f"{name}.{m.group(2)}" if m.group(2) else name, e.reason) from None
            raise

    def _job(self, sc: dict, state: dict):
        from ..spec import parse_spec

        return parse_spec(scene_spec(sc, state), self.scene_dir(sc["id"]))

    def _built(self, sc: dict, state: dict):
        """(job, its built scene, the frame's camera) of the page's state; its dragged
        positions as given (a pinned layer's at its pin where it gives no offset), so
        that the job builds as the frame drawn with them will."""
        job = self._job(sc, state)
        scene = self.live.scene(job)
        return job, scene, make_camera(job, self._angles(state), scene.fit)

    @staticmethod
    def _angles(state: dict):
        from ..sequence import FrameAngles

        view = (float(state["view"]["rx"]), float(state["view"]["ry"]))
        light = (float(state["light"]["rx"]), float(state["light"]["ry"]))
        return FrameAngles(0, view, light)

    def render(self, sc: dict, state: dict) -> tuple[bytes, dict]:
        """One frame of the page's state: (PNG bytes, info: positions, shapes, camera,
        timings)."""
        return self._named(sc, state, lambda: self._render(sc, state))

    def _render(self, sc: dict, state: dict) -> tuple[bytes, dict]:
        t0 = time.perf_counter()
        state, aims = self._dragged(sc, state)
        job = self._job(sc, state)
        arr, info = self.live.frame(job, self._angles(state))
        t1 = time.perf_counter()
        data = encode_png(arr)
        ms = (time.perf_counter() - t0) * 1e3
        info.update(total_ms=round(ms, 2), encode_ms=round((time.perf_counter() - t1) * 1e3, 2))
        if aims:
            info["aims"] = aims
        self.stats = (self.stats + [ms])[-1000:]
        return data, info

    def _dragged(self, sc: dict, state: dict) -> tuple[dict, list[dict]]:
        """The state with its dragged positions solved on the built scene: one dragged on
        the model (`pixel`) put there by the aim solver, and a pinned layer's made an
        offset from its pin at this frame's camera. Also, per such drag, what was solved
        ({layer, u, v, point, piece, face, pixel, seen, offset}, or {layer, error} where
        the pixel shows none of the layer's mask: the drag keeps its u, v)."""
        ovs = overrides(state)
        layers = state.get("layers") or []
        pinned_at = lambda j: j < len(layers) and layers[j].get("pin") is not None
        todo = [o for o in ovs if o.get("pixel") is not None or pinned_at(int(o["layer"]))]
        if not todo:
            return state, []
        _, scene, cam = self._built(sc, state)
        pins = pinned(scene, cam)
        solved, aims = {}, []
        for ov in ovs:
            j, ov = int(ov["layer"]), dict(ov)
            if ov.get("pixel") is not None:
                try:
                    a = aim_at(scene, j, cam, pixel=tuple(ov["pixel"]), field="override.pixel")
                except SpecError as e:
                    aims.append({"layer": j, "error": e.reason})
                else:
                    ov["u"], ov["v"], ov["offset"] = a.u, a.v, a.offset
                    aims.append({"layer": j, **a.record(), "seen": a.seen})
            pin = pins[j]
            if pinned_at(j) and ov.get("offset") is None and pin is not None:
                du = float(wrap((float(ov["u"]) - pin.u) * 360.0)) / 360.0
                ov["offset"] = (du, float(ov["v"]) - pin.v)
            solved[j] = ov
        return {**state, "override": None, "overrides": list(solved.values())}, aims

    def aim(self, sc: dict, state: dict, layer: int, x: float, y: float) -> dict:
        """Where pixel (x, y) of the page's frame puts layer `layer`'s highlight
        (tsuya.aim.aim_at on the built scene): {u, v, point, piece, face, pixel, seen,
        offset (a pinned layer's)}."""

        def run():
            _, scene, cam = self._built(sc, state)
            a = aim_at(scene, layer_index(scene, layer), cam, pixel=(x, y), field="x")
            return {**a.record(), "seen": a.seen}

        return self._named(sc, state, run)

    def frame_map(self, sc: dict, state: dict, layer: int) -> dict:
        """The page's frame at coarse cells for its overlays (web.surface.frame_map)."""

        def run():
            _, scene, cam = self._built(sc, state)
            return surface.frame_map(scene, layer_index(scene, layer), cam)

        return self._named(sc, state, run)

    def region(self, sc, state, x: float, y: float, by: str, angle: float, tolerance: float):
        """The piece region pixel (x, y) of the page's frame shows (web.surface)."""

        def run():
            _, scene, cam = self._built(sc, state)
            return surface.region_under(scene, cam, x, y, by, angle, tolerance, self._splits)

        return self._named(sc, state, run)

    def curves(self, sc: dict, state: dict, layer: int, samples: int = 361) -> dict:
        """Layer `layer`'s key curves as the renderer reads them on the built scene:
        aimed keys solved (tsuya.aim.resolve), a pinned layer's offsets (`pinned`). Per
        key: drx, dry, its u, v (solved where aimed) or offset, and `at`, the (u, v) it
        puts the highlight at at its own view and light (a pin's solve there plus the
        offset)."""

        def run():
            state0: dict[str, Any] = {**state, "override": None, "overrides": []}
            job, scene, _ = self._built(sc, state0)
            i = layer_index(scene, layer)
            r = resolve(scene, job)
            kf = job.keys[i]
            rec = {k["key"]: k for k in (r.records[i] or {}).get("keys", [])}
            keys = []
            for k, key in enumerate(kf.keys if kf is not None else []):
                drx, dry = relative((key.view.rx, key.view.ry), (key.light.rx, key.light.ry))
                cam = key_camera(scene, job, key)
                at = placements_for_frame(scene, cam, [p.placement(drx, dry) for p in r.paths])
                one = {"drx": drx, "dry": dry, "at": [at[i].u, at[i].v]}
                if k in rec:
                    one |= {"aimed": True, "point": rec[k]["point"], "piece": rec[k]["piece"]}
                if r.pins[i] is not None:
                    one["offset"] = (
                        list(rec[k]["offset"]) if k in rec else list(key.offset or (0, 0))
                    )
                else:
                    one |= (
                        {"u": rec[k]["u"], "v": rec[k]["v"]}
                        if k in rec
                        else {"u": key.u, "v": key.v}
                    )
                keys.append(one)
            return {**sampled(r.paths[i], samples), "keys": keys, "pinned": r.pins[i] is not None}

        return self._named(sc, state, run)

    def pick(self, sc: dict, state: dict, x: float, y: float) -> dict:
        """The piece the page's frame shows at pixel (x, y) of its resolution (x right, y
        down): {"piece": id or -1, "part", "material", "faces"} (mesh_info's piece)."""
        r = int(state.get("resolution", 384))
        if not (np.isfinite(x) and np.isfinite(y) and 0 <= x <= r and 0 <= y <= r):
            raise SpecError("x", f"({x}, {y}) is not a pixel of the {r}x{r} frame")

        def run():
            job = self._job(sc, state)
            return self.live.piece_at(job, self._angles(state), x, y)

        pid = self._named(sc, state, run)
        if pid < 0:
            return {"piece": -1}
        pc = sc["mesh_info"]["pieces"][pid]
        return {"piece": pid, "part": pc["part"], "material": pc["material"], "faces": pc["faces"]}

    def close(self):
        """Release the editor's own built scenes (the service's previewer is the server's)."""
        if self.own_live:
            self.live.release()

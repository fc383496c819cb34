"""The editor's scenes on disk: a folder `STORAGE/ui/scenes/ID/` per scene, holding its
files (mesh, highlight textures, backgrounds) and `scene.json`.

`scene.json` is what the page is told about a scene: its owner, its files, what is in
the mesh (parts, materials, pieces, bones, the VRM version and meta, what it can be
posed with, from meshinfo.describe: what masks, framing, centres and poses can name),
its textures (`textures`: file -> the name it came with and its size) and the layers'
starting values. The page's edits are not stored here (the page keeps them); only
adding a layer or a texture changes a scene.

A scene is made from the demo assets (the head, or the demo avatar in either VRM
version) or from uploads: a mesh, and optionally a highlight texture, a key file and a
background. A mesh alone gets the project's two stock highlights (a hair band and an eye
sparkle) to mask by clicking.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import NotFound, SpecError, TooLarge, TsuyaError, Unsupported
from ..io.atomic import temp_path, write_bytes
from ..io.jsondoc import loads

SCENE_RE = re.compile(r"^[0-9a-f]{32}$")
MAX_SCENE_LAYERS = 8  # layers a scene may hold (a job takes at most 4 of them)
FOOTPRINT_LONG = 0.3  # an uploaded texture's longer side, as a fraction of u's full turn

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

# The stock highlight textures (demo.make_demo_assets) and the starting values of a layer
# made from one: the footprints keep the textures' aspect on the lat-long.
STOCK: dict[str, dict[str, Any]] = {
    "hair_band": {"texture": "hair_band.png", "long": 0.5, "gamma": 0.85, "intensity": 0.9,
                  "position": (0.5, 0.35)},
    "sparkle": {"texture": "sparkle.png", "long": 0.16, "gamma": 1.0, "intensity": 1.0,
                "position": (0.5, 0.5)},
}  # fmt: skip

DEMOS = ("head", "avatar_vrm1", "avatar_vrm0")


def aspect_footprint(width: int, height: int, long: float = FOOTPRINT_LONG) -> list[float]:
    """The footprint (w, h) that shows a `width` x `height` pixel texture undistorted on
    the lat-long, where a unit of u spans 360 degrees and a unit of v 180 (so w / h is
    the image's aspect over 2), its longer side spanning `long` of u's turn."""
    a = width / height
    if a >= 1.0:
        w, h = long, 2.0 * long / a
    else:
        w, h = long * a, 2.0 * long
    return [round(float(np.clip(x, 0.01, 1.0)), 4) for x in (w, h)]


def layer_start(
    name,
    texture,
    *,
    footprint,
    gamma=1.0,
    keys=None,
    intensity=1.0,
    lookup="reflect",
    mask=None,
    background=None,
    position=(0.5, 0.5),
) -> dict:
    """A layer's starting values, as scene.json holds them."""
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
        "proxy": "auto",
        "position": list(position),
        "interpolation": kf["interpolation"],
        "v_range": list(kf["v_range"]),
        "shape_by": kf.get("shape_by", "dry"),
        "keys": kf["keys"],
    }


def _mb(n: float) -> str:
    return f"{n / 1e6:.1f} MB"


def mesh_record(mesh) -> dict:
    """What the page needs to know about a loaded mesh (meshinfo.describe, trimmed)."""
    from ..meshinfo import describe

    d = describe(mesh)
    av = d.get("avatar") or {}
    return {
        "vertices": d["vertices"],
        "faces": d["faces"],
        "turn": d["turn"],
        "vrm": d["vrm"],
        "parts": [{"name": p["name"], "faces": p["faces"]} for p in d["parts"]],
        "materials": [
            {"name": m["name"], "faces": m["faces"], "alpha_mode": m["alpha_mode"]}
            for m in d["materials"]
        ],
        "pieces": [{k: p[k] for k in ("id", "faces", "part", "material")} for p in d["pieces"]],
        "bones": list(d["bones"]),
        "humanoid": "head" in d["bones"] and "hips" in d["bones"],
        "avatar": {
            "skinned": bool(av.get("skinned")),
            "expressions": [e["name"] for e in av.get("expressions", []) if "problem" not in e],
            "look_at": av.get("look_at"),
        },
    }


def _layer_name(stem: str, taken) -> str:
    name = re.sub(r"[^A-Za-z0-9_]", "_", stem) or "highlight"
    if not re.match(r"^[A-Za-z_]", name):
        name = "h_" + name
    base, k = name[:48], 2
    while name in taken:
        name, k = f"{base}_{k}", k + 1
    return name


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image the renderer reads (PNG, EXR, ...)."""
    from ..io.images import read_image

    h, w = read_image(path, field="texture").shape[:2]
    return w, h


def _texture_record(folder: Path, file: str, given: str | None) -> dict:
    """What `textures` says of a scene image: the name it came with (an upload's file
    name, a stock texture's own) and its size in pixels."""
    w, h = _image_size(folder / file)
    return {"name": Path(given).name if given else file, "size": [w, h]}


def _link(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


class SceneStore:
    """Scenes under `root` (STORAGE/ui): made, read (by their owner only) and grown. With
    `table` (the service's `jobs.store.Store`) each scene's bytes count against its owner's
    `max_stored_bytes_per_token`, and its last use is recorded for retention
    (`asset_ttl_days`, the sweeper's)."""

    TOUCH_EVERY = 60.0  # seconds between records of a scene's use

    def __init__(self, root: Path, settings, table=None):
        self.root = Path(root)
        self.settings = settings
        self.table = table
        self.scenes_dir = self.root / "scenes"
        self.scenes_dir.mkdir(parents=True, exist_ok=True)
        self._demo_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._touched: dict[str, float] = {}

    def _charge(self, sid: str, owner: str) -> None:
        """Record the scene's bytes for its owner: TooLarge past the quota."""
        if self.table is None:
            return
        size = sum(p.stat().st_size for p in self.folder(sid).rglob("*") if p.is_file())
        self.table.own_scene(owner, sid, size, self.settings.max_stored_bytes_per_token)
        self._touched[sid] = time.monotonic()

    def _touch(self, sid: str) -> None:
        if self.table is None:
            return
        now = time.monotonic()
        if now - self._touched.get(sid, -1e9) >= self.TOUCH_EVERY:
            self._touched[sid] = now
            self.table.touch_scene(sid)

    def folder(self, sid: str) -> Path:
        return self.scenes_dir / sid

    def get(self, sid: str, owner: str) -> dict:
        if not SCENE_RE.match(sid or ""):
            raise NotFound("scene", f"no scene {sid!r}")
        try:
            sc = json.loads((self.folder(sid) / "scene.json").read_text())
        except (OSError, ValueError):
            raise NotFound(
                "scene", f"no scene {sid!r} (it may have been removed; load it again)"
            ) from None
        if sc.get("owner") != owner:
            raise NotFound("scene", f"no scene {sid!r}")
        self._touch(sid)
        for lay in sc["layers"]:  # (a scene made before textures were listed)
            sc.setdefault("textures", {}).setdefault(
                lay["texture"], {"name": lay["texture"], "size": None}
            )
        return sc

    def _save(self, sc: dict) -> dict:
        folder = self.folder(sc["id"])
        for lay in sc["layers"]:  # every layer's texture is one the scene lists
            if lay["texture"] not in sc.setdefault("textures", {}):
                sc["textures"][lay["texture"]] = _texture_record(folder, lay["texture"], None)
        write_bytes(folder / "scene.json", json.dumps(sc, indent=1).encode())
        return sc

    def _new(self) -> tuple[str, Path]:
        sid = uuid.uuid4().hex
        folder = self.folder(sid)
        folder.mkdir(parents=True)
        return sid, folder

    def _record(self, sid, owner, kind, name, mesh_file, mesh, **more) -> dict:
        info = mesh_record(mesh)
        return {
            "id": sid,
            "owner": owner,
            "kind": kind,
            "name": name,
            "created": time.time(),
            "mesh": mesh_file,
            "files": {},
            "mesh_info": info,
            "groups": sorted(mesh.groups),
            "cel": {},
            "view": {"rx": -5.0 if info["humanoid"] else 0.0, "ry": 0.0},
            "light": {"rx": -30.0, "ry": 30.0},
            "camera": {"frame": "auto", "distance": "auto", "target": "auto", "fov": 30.0},
            "turn": "auto",
            **more,
        }

    # ------------------------------------------------------------ the demo assets
    def demo_assets(self) -> Path:
        from ..demo import make_demo_assets

        d = self.root / "demo-assets"
        with self._demo_lock:
            if not (d / "avatar_vrm0.vrm").is_file():
                tmp = temp_path(d)  # (a name the sweeper knows, should this be killed)
                tmp.mkdir(parents=True)
                make_demo_assets(tmp)
                shutil.rmtree(d, ignore_errors=True)
                os.replace(tmp, d)
        return d

    def create_demo(self, owner: str, which: str = "head") -> dict:
        """A scene of the demo head (hair band and sparkle, keyed) or of the demo avatar
        (`avatar_vrm1`, `avatar_vrm0`: a hair band on its hair and a sparkle in each eye)."""

        if which not in DEMOS:
            raise SpecError("demo", f"no demo {which!r}: use {', '.join(DEMOS)}")
        src = self.demo_assets()
        sid, folder = self._new()
        try:
            return self._demo(sid, folder, src, owner, which)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise

    def _demo(self, sid: str, folder: Path, src: Path, owner: str, which: str) -> dict:
        from ..io.meshes import load_mesh

        mesh_file = "head.glb" if which == "head" else f"{which}.vrm"
        for n in (mesh_file, "hair_band.png", "sparkle.png"):
            _link(src / n, folder / n)
        mesh = load_mesh(folder / mesh_file, field="mesh")
        if which == "head":
            sc = self._record(
                sid, owner, "demo", "demo", mesh_file, mesh,
                layers=[
                    layer_start("hair_band", "hair_band.png", footprint=(0.55, 0.12),
                                gamma=0.9, intensity=0.9, mask={"parts": ["hair"]},
                                keys=DEMO_KEYS[0], position=(0.5, 0.3)),
                    layer_start("sparkle", "sparkle.png", footprint=(0.1, 0.14), gamma=0.0,
                                lookup="normal", mask={"parts": ["eyes"]}, keys=DEMO_KEYS[1],
                                position=(0.5, 0.42)),
                ],
            )  # fmt: skip
            sc["view"] = {"rx": -10.0, "ry": 0.0}
            sc["cel"] = DEMO_CEL
        else:
            sc = self._record(
                sid, owner, "demo", which, mesh_file, mesh,
                layers=[
                    self._stock_layer(folder, "hair_band", "hair_band", {"materials": ["Hair"]}),
                    self._stock_layer(folder, "sparkle", "eye_l", {"parts": ["EyeL_1"]}),
                    self._stock_layer(folder, "sparkle", "eye_r", {"parts": ["EyeR_1"]}),
                ],
            )  # fmt: skip
        self._charge(sid, owner)
        return self._save(sc)

    def _stock_layer(self, folder: Path, stock: str, name: str, mask=None) -> dict:
        st = STOCK[stock]
        fp = aspect_footprint(*_image_size(folder / st["texture"]), long=st["long"])
        return layer_start(
            name, st["texture"], footprint=fp, gamma=st["gamma"], intensity=st["intensity"],
            mask=mask, position=st["position"],
        )  # fmt: skip

    # ------------------------------------------------------------ uploads
    def _store(self, folder: Path, field: str, stream, filename, want: str) -> str:
        """Copy an upload into the scene folder as FIELD.EXT; the file's own format check
        (meshes are checked by the caller, which loads them anyway)."""
        from ..io.uploads import asset_kind, check_file, copy_limited, empty_error

        kind, ext = asset_kind(filename, field)
        if kind != want:
            raise Unsupported(field, f"{filename!r} is a {kind} file; {field} takes a {want} file")
        name = f"{field}.{ext}"
        limit = self.settings.max_upload_bytes
        try:
            _, size = copy_limited(stream, folder / name, limit, field)
        except TooLarge:
            (folder / name).unlink(missing_ok=True)
            raise TooLarge(
                field, f"{filename or name} is over the upload limit of {_mb(limit)}"
            ) from None
        if size == 0:
            raise empty_error(kind, field, filename)
        if kind != "mesh":
            check_file(folder / name, kind, self.settings, field, filename or name)
        return name

    def _load_upload(self, path: Path, filename: str):
        """The uploaded mesh, its references confined to the scene's folder."""
        from ..io.meshes import load_mesh
        from ..io.references import References

        refs = References(path, root=path.parent, field="mesh", label=filename, lone=True)
        try:
            return load_mesh(
                path, field="mesh", max_triangles=self.settings.max_triangles, refs=refs
            )
        except TsuyaError as e:
            shown = e.reason.replace(str(path), filename).replace(path.name, filename)
            raise type(e)(e.field, shown) from None

    def create_upload(self, owner: str, files: dict[str, tuple[Any, str | None]]) -> dict:
        """files: field -> (binary stream, filename). mesh is required; texture, keys and
        background optional. Each is checked by the renderer's own loaders; an error names
        its field. Without a texture the scene gets the stock hair band and eye sparkle."""
        from .jobspec import validate_keyfile

        want = {"mesh": "mesh", "texture": "image", "keys": "keys", "background": "image"}
        if "mesh" not in files:
            raise SpecError("mesh", "no file given (a mesh is required)")
        for f in files:
            if f not in want:
                raise SpecError(f, f"unknown upload field; use {', '.join(want)}")
        sid, folder = self._new()
        try:
            names = {
                f: (self._store(folder, f, stream, fn, want[f]), fn)
                for f, (stream, fn) in files.items()
            }
            mesh = self._load_upload(folder / names["mesh"][0], names["mesh"][1] or "mesh")
            keys = None
            if "keys" in names:
                raw = (folder / names["keys"][0]).read_bytes()
                keys = validate_keyfile(loads(raw, "keys"), "keys")
            background = names.get("background", (None,))[0]
            if "texture" in names:
                tex, fn = names["texture"]
                layers = [
                    layer_start(
                        _layer_name(Path(fn or "highlight").stem, ()),
                        tex,
                        footprint=aspect_footprint(*_image_size(folder / tex)),
                        keys=keys,
                        background=background,
                        position=(0.5, 0.35),
                    )
                ]
            else:
                src = self.demo_assets()
                for st in STOCK.values():
                    _link(src / st["texture"], folder / st["texture"])
                layers = [
                    self._stock_layer(folder, "hair_band", "hair_band"),
                    self._stock_layer(folder, "sparkle", "sparkle"),
                ]
                if keys is not None:  # the key file is the first layer's
                    layers[0].update(
                        interpolation=keys["interpolation"],
                        v_range=keys["v_range"],
                        shape_by=keys.get("shape_by", "dry"),
                        keys=keys["keys"],
                    )
                for lay in layers:
                    lay["background"] = background
            sc = self._record(
                sid,
                owner,
                "upload",
                Path(names["mesh"][1] or "mesh").stem,
                names["mesh"][0],
                mesh,
                layers=layers,
            )
            sc["files"] = {f: n[1] for f, n in names.items()}
            if "texture" in names:
                tex, fn = names["texture"]
                sc["textures"] = {tex: _texture_record(folder, tex, fn)}
            self._charge(sid, owner)
            return self._save(sc)
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise

    def add_layer(
        self, sid: str, owner: str, stock: str | None, upload: tuple[Any, str | None] | None
    ) -> dict:
        """The scene with one more layer: a stock texture (hair_band, sparkle) or an
        uploaded one; its name is the texture's, made unique."""
        with self._write_lock:
            sc = self.get(sid, owner)
            if len(sc["layers"]) >= MAX_SCENE_LAYERS:
                raise SpecError("layers", f"a scene holds at most {MAX_SCENE_LAYERS} layers")
            folder = self.folder(sid)
            before = set(folder.iterdir())
            try:
                return self._add_layer(sc, folder, stock, upload)
            except BaseException:  # a bad file, or over the quota: the scene stays as it was
                for p in set(folder.iterdir()) - before:
                    p.unlink(missing_ok=True)
                raise

    def _add_layer(self, sc: dict, folder: Path, stock, upload) -> dict:
        """`add_layer`'s work (its caller removes the new files if this fails)."""
        taken = {lay["name"] for lay in sc["layers"]}
        if upload is not None:
            tex, fn = self._new_texture(sc, folder, upload)
            fp = aspect_footprint(*_image_size(folder / tex))
            layer = layer_start(
                _layer_name(Path(fn or "highlight").stem, taken), tex, footprint=fp,
                position=(0.5, 0.35),
            )  # fmt: skip
        else:
            self._stock_texture(sc, folder, stock)
            layer = self._stock_layer(folder, stock, _layer_name(stock, taken))
        self._charge(sc["id"], sc["owner"])
        sc["layers"].append(layer)
        return self._save(sc)

    def _new_texture(self, sc: dict, folder: Path, upload) -> tuple[str, str | None]:
        """An uploaded texture stored in the scene under a name of its own (TEXTUREn.EXT),
        listed with the name it came with: (its file, that name)."""
        stream, fn = upload
        n = len(sc.setdefault("textures", {}))
        while any(p.stem == f"texture{n}" for p in folder.iterdir()):
            n += 1
        tex = self._store(folder, f"texture{n}", stream, fn, "image")
        sc.setdefault("files", {})[f"texture{n}"] = fn
        sc["textures"][tex] = _texture_record(folder, tex, fn)
        return tex, fn

    def _stock_texture(self, sc: dict, folder: Path, stock) -> str:
        """A stock texture linked into the scene (once) and listed: its file."""
        if stock not in STOCK:
            raise SpecError("stock", f"no stock texture {stock!r}: use {', '.join(STOCK)}")
        tex = STOCK[stock]["texture"]
        if not (folder / tex).is_file():
            _link(self.demo_assets() / tex, folder / tex)
        sc.setdefault("textures", {})[tex] = _texture_record(folder, tex, None)
        return tex

    def add_texture(
        self, sid: str, owner: str, stock: str | None, upload: tuple[Any, str | None] | None
    ) -> tuple[dict, str]:
        """The scene with one more texture (a stock one or an upload), for a layer to take
        in place of its own: (the scene, the texture's file; `textures` gives its size
        and the name it came with)."""
        with self._write_lock:
            sc = self.get(sid, owner)
            folder = self.folder(sid)
            before = set(folder.iterdir())
            try:
                if upload is not None:
                    tex, _ = self._new_texture(sc, folder, upload)
                else:
                    tex = self._stock_texture(sc, folder, stock)
                self._charge(sid, owner)
                return self._save(sc), tex
            except BaseException:
                for p in set(folder.iterdir()) - before:
                    p.unlink(missing_ok=True)
                raise

    # ------------------------------------------------------------ images
    def image_png(self, sc: dict, name: str) -> bytes:
        """A scene image as an 8-bit sRGB straight-alpha PNG, for the lat-long panel."""
        from PIL import Image

        from ..io.color import srgb_encode
        from ..io.images import read_image

        p = self.folder(sc["id"]) / name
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
        write_bytes(cache, data)
        return data

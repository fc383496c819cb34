"""The analytic-sphere scenes of the accuracy tests: one frame of a scene built through the
product path (a job spec and its files -> `scene.build_scene` -> `rendering.gpu.upload`
-> `FrameRenderer.render`) and the same frame's float64 reference (method.reference).

A test describes each layer once (a dict, see `gl_render`); `job_spec` turns the
descriptions into the job spec a user would write (textures and masks written as float
EXR files, face masks as face ranges, a turned or faded placement as a one-key key file so
the shaped-footprint variant is built), and the GPU scene draws the test's own camera,
light and placements. A proxy given as an object (an ellipsoid turned by a matrix, a
fitted eyeball, a proxy no spec can name) stands in for the one the spec would fit.
"""

from __future__ import annotations

import atexit
import hashlib
import shutil
import tempfile
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import trimesh
from scipy.ndimage import binary_dilation

from tsuya.io.images import write_exr
from tsuya.io.meshes import MeshData
from tsuya.method.angles import direction
from tsuya.method.frame import Camera, Cel, Frame, Layer
from tsuya.method.keys import placement_of
from tsuya.method.latlong import Environment
from tsuya.method.reference import Sphere, render_sphere
from tsuya.rendering.gpu import upload
from tsuya.scene import build_scene
from tsuya.spec import parse_spec

CEL = Cel(threshold=0.0, softness=0.05)
# a uniform diffuse: no cel terminator, so the error measured is the highlight's
FLAT = Cel(threshold=0.0, softness=0.5, lit=(0.2, 0.2, 0.25), shade=(0.2, 0.2, 0.25))
LIGHT = direction(-10.0, 80.0)  # from the side (right, a little up)


@cache
def icosphere(subdivisions: int) -> MeshData:
    """The unit icosphere with its vertices (and normals) exactly on the sphere."""
    ico = trimesh.creation.icosphere(subdivisions=subdivisions)
    pos = np.asarray(ico.vertices, np.float64)
    pos /= np.linalg.norm(pos, axis=1, keepdims=True)
    return MeshData(pos, pos.astype(np.float32), np.asarray(ico.faces, np.uint32), None)


def camera(rx, ry, w=128, projection="perspective", distance=4.0) -> Camera:
    return Camera(
        rx, ry, np.zeros(3), distance, w, w, projection=projection, fov=35.0, ortho_height=2.2
    )


def _place(s: dict):
    """A layer dict's placement: `place` (a Placement or (u, v)) or `position`."""
    return placement_of(s["place"] if "place" in s else s["position"])


def _center(s: dict):
    c = s.get("center", np.zeros(3))
    return c if hasattr(c, "vector") else np.asarray(c, np.float64)  # a Proxy or a point


# ------------------------------------------------------------------ files of the job


@cache
def _folder() -> Path:
    d = Path(tempfile.mkdtemp(prefix="tsuya-sphere-"))
    atexit.register(shutil.rmtree, d, True)
    return d


def _exr(img: np.ndarray) -> str:
    """`img` (H, W, 4) or (H, W, 1) float written once as a float EXR; its file name."""
    a = np.asarray(img, np.float32)
    if a.shape[-1] == 1:  # a mask: its value in R (the spec's mask channel "r")
        a = np.concatenate([np.repeat(a, 3, -1), np.ones_like(a)], -1)
    name = hashlib.sha1(a.tobytes() + str(a.shape).encode()).hexdigest()[:16] + ".exr"
    if not (_folder() / name).exists():
        write_exr(_folder() / name, a, list("RGBA"), ["float"] * 4)
    return name


def _mesh_file(mesh: MeshData) -> str:
    """The mesh's file: its source, or an OBJ written from it (the scene is built on the
    MeshData itself, as the live renderer builds on a mesh it loaded once)."""
    if mesh.source and Path(mesh.source).is_file():
        return str(mesh.source)
    key = hashlib.sha1(mesh.positions.tobytes() + mesh.faces.tobytes()).hexdigest()[:16]
    path = _folder() / f"{key}.obj"
    if not path.exists():
        lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in mesh.positions.tolist()]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces.tolist()]
        path.write_text("\n".join(lines) + "\n")
    return str(path)


def _ranges(mask: np.ndarray) -> list[list[int]]:
    """The runs [a, b) of True in a (m,) bool face mask (the spec's `mask.ranges`)."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [[int(a), int(b)] for a, b in zip(edges[::2], edges[1::2])]


def _layer_spec(i: int, s: dict) -> dict:
    pl = _place(s)
    bg = s.get("bg", np.zeros(4))
    layer = {
        "name": s.get("name", f"layer{i}"),
        "texture": _exr(s["hl"]),
        "footprint": [float(x) for x in s["footprint"]],
        "position": [float(pl.u), float(pl.v)],
        "gamma": float(s.get("gamma", 1.0)),
        "lookup": s.get("lookup", "reflect"),
        "space": s.get("space", "view"),
        "background": (
            {"image": _exr(bg)} if np.ndim(bg) == 3 else {"color": [float(c) for c in bg]}
        ),
    }
    c = _center(s)
    if not hasattr(c, "vector"):
        layer["center"] = [float(x) for x in c]
    if pl.turned or pl.scale != (1.0, 1.0):  # one key: the shape as placed
        key = {"view": {"rx": 0, "ry": 0}, "light": {"rx": 0, "ry": 0}, "u": pl.u, "v": pl.v}
        if pl.scale != (1.0, 1.0):
            key["scale"] = [float(x) for x in pl.scale]
        if pl.turned:  # rotation or opacity keyed: the shaped-footprint variant
            key.update(rotation=float(pl.rotation), opacity=float(pl.opacity))
        layer["keys"] = {"keys": [key]}
    mask = {}
    if s.get("face_mask") is not None:
        mask["ranges"] = _ranges(s["face_mask"])
    if s.get("mask_image") is not None:
        mask.update(texture=_exr(s["mask_image"]), channel="r")
    if mask:
        layer["mask"] = mask
    return layer


def job_spec(layers_spec, cam, mode, face_size, aa, cel, mesh, aovs, samples, base) -> dict:
    """The job spec of a frame of `mesh` with these layers (see `gl_render`)."""
    return {
        "name": "sphere",
        "mesh": {"path": _mesh_file(mesh)},
        "resolution": [cam.width, cam.height],
        "camera": {"projection": cam.projection, "frame": "full"},
        "cel": {
            "threshold": cel.threshold,
            "softness": cel.softness,
            "lit": list(cel.lit),
            "shade": list(cel.shade),
            "base": base,
            "source": "job",
        },
        "outline": "none",
        "highlights": [_layer_spec(i, s) for i, s in enumerate(layers_spec)],
        "env": {"mode": mode, **({"face_size": face_size} if mode == "cube" else {})},
        "aa": {"mode": aa, **({"samples": samples} if aa != "none" else {})},
        "outputs": {"exr": {"aovs": list(aovs)}, "png": None},
    }


def sphere_scene(layers_spec, cam, mode, face_size, aa, cel, mesh, aovs, samples, base):
    """The resolved scene of the frame: the job spec through `build_scene` on `mesh`, with
    a layer's proxy object standing in for the one the spec would fit."""
    sp = job_spec(layers_spec, cam, mode, face_size, aa, cel, mesh, aovs, samples, base)
    scene = build_scene(parse_spec(sp, _folder(), sandbox=False), mesh)
    for i, s in enumerate(layers_spec):
        c = _center(s)
        if hasattr(c, "vector"):
            mid = c.center if hasattr(c, "center") else (c.a + c.b) / 2.0
            scene.layers[i] = replace(scene.layers[i], proxy=c, center=mid, center_from="test")
    return scene


def gl_render(
    engine,
    layers_spec,
    cam,
    mode,
    face_size=256,
    aa="none",
    cel=CEL,
    mesh=None,
    aovs=(),
    light=LIGHT,
    samples=2,
    base="color",
    defines=False,
):
    """Render one frame. layers_spec: dicts with hl, bg (default clear), footprint, place
    (a Placement or (u, v); or position), center (a Proxy or a point), gamma, lookup,
    space, face_mask, mask_image, name. Returns FrameArrays.exr as float64 arrays (and the
    GPU scene's defines with `defines`)."""
    mesh = mesh or icosphere(5)
    scene = sphere_scene(layers_spec, cam, mode, face_size, aa, cel, mesh, aovs, samples, base)
    fr = upload(scene, engine)
    try:
        arrays = fr.new_arrays()
        fr.render(cam, light, [_place(s) for s in layers_spec], arrays)
        exr = {k: v.astype(np.float64) for k, v in arrays.exr.items()}
        return (exr, dict(fr.defines)) if defines else exr
    finally:
        fr.release()


def ref_frame(layers_spec, cam, cel=CEL, light=LIGHT) -> Frame:
    """The float64 Frame of the same layers (see gl_render)."""
    layers = []
    for s in layers_spec:
        pl = _place(s)
        env = Environment(
            np.asarray(s["hl"], np.float64),
            pl.footprint(tuple(s["footprint"])),
            pl.position,
            np.asarray(s.get("bg", np.zeros(4)), np.float64),
            rotation=pl.rotation,
            opacity=pl.opacity,
        )
        layers.append(
            Layer(
                env,
                _center(s),
                s.get("gamma", 1.0),
                1.0,
                s.get("lookup", "reflect"),
                s.get("space", "view"),
                s.get("face_mask"),
            )
        )
    return Frame(cam, np.asarray(light, np.float64), cel, layers=layers)


def ref_sphere(layers_spec, cam, ss, cel=CEL, light=LIGHT) -> dict:
    """The reference render of the unit sphere at the origin (render_sphere)."""
    return render_sphere(ref_frame(layers_spec, cam, cel, light), Sphere(np.zeros(3), 1.0), ss=ss)


def interior(coverage: np.ndarray) -> np.ndarray:
    """Fully covered pixels not adjacent (8-neighbourhood) to a partly covered one."""
    full = coverage >= 1.0
    return full & ~binary_dilation(~full, np.ones((3, 3), bool))


def errors(got, ref, mask):
    """RMSE, p99.9 and max of |got - ref| over mask (all channels)."""
    d = np.abs(got - ref)[mask]
    return float(np.sqrt(np.mean(d**2))), float(np.percentile(d, 99.9)), float(d.max())

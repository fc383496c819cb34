"""The analytic-sphere scenes of the accuracy tests: one frame through the GL frame pass
(gl.shade.FrameRenderer) and the same frame's float64 reference (method.reference)."""

from __future__ import annotations

from functools import cache

import numpy as np
import trimesh
from scipy.ndimage import binary_dilation

from tsuya.gl import textures
from tsuya.gl.envmap import LayerEnv
from tsuya.gl.shade import FrameRenderer, GpuLayer, Targets
from tsuya.io.meshes import MeshData
from tsuya.method.angles import direction
from tsuya.method.frame import Camera, Cel, Frame, Layer
from tsuya.method.keys import placement_of
from tsuya.method.latlong import Environment
from tsuya.method.reference import Sphere, render_sphere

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
    return MeshData(
        pos, pos.astype(np.float32), np.asarray(ico.faces, np.uint32), None, None, None, None
    )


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


def _layer_args(s: dict) -> tuple:
    """What GpuLayer and Layer share, in their order after the environment: centre, gamma,
    intensity, lookup, space, face mask."""
    return (
        _center(s), s.get("gamma", 1.0), 1.0, s.get("lookup", "reflect"),
        s.get("space", "view"), s.get("face_mask"),
    )  # fmt: skip


def gl_render(
    renderer,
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
    origin=None,
    radius=1.0,
    defines=False,
):
    """Render one frame. layers_spec: dicts with hl, bg (default clear), footprint, place
    (a Placement or (u, v); or position), center (a Proxy or a point), gamma, lookup,
    space, face_mask, mask_image, name. Returns FrameArrays.exr as float64 arrays (and the
    renderer's defines with `defines`)."""
    ctx = renderer.ctx
    mesh = mesh or icosphere(5)
    gl_layers = []
    for s in layers_spec:
        hl_tex = textures.upload_highlight(ctx, s["hl"])
        bg = s.get("bg", np.zeros(4))
        bg_tex = (
            textures.upload(ctx, bg, repeat_x=True)
            if np.ndim(bg) == 3
            else textures.constant(ctx, bg)
        )
        env = LayerEnv(hl_tex, bg_tex, tuple(s["footprint"]), 1.0)
        gl_layers.append(
            GpuLayer(
                env,
                *_layer_args(s),
                s.get("mask_image"),
                shaped=_place(s).turned,
                name=s.get("name", "highlight"),
            )
        )
    t = Targets(cam.width, cam.height, aa=aa, samples=samples, aovs=tuple(aovs), png_bits=None)
    o = np.zeros(3) if origin is None else origin
    fr = FrameRenderer(
        ctx, renderer.programs, mesh, o, radius, gl_layers, cel, base, (1.0, 1.0, 1.0), mode,
        face_size, t, cam.projection,
    )  # fmt: skip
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
        layers.append(Layer(env, *_layer_args(s)))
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

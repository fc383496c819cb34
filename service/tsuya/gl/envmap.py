"""The dynamic cube environment map: six faces of Env, rebuilt when the layer changes.

moderngl cannot attach a cube face to a framebuffer, so each face is rendered into a 2D
half-float target, copied into a GL buffer with `read_into` and from there into the face
with `cube.write` (the copy stays on the GPU). Then mipmaps, where the lookup minifies
the cube (cubesize.needs_mipmaps); sampled seamlessly.

When only the keyed placement moved, Env changed only where the highlight was or now is:
those texels (a conservative box per face, found by projecting the two footprints onto
the faces, turned by the keys' rotation) are re-rendered under a scissor and written
back; the rest of the cube stays.
"""

from __future__ import annotations

import moderngl
import numpy as np

from ..method.keys import Placement, placement_of
from ..method.latlong import from_latlong
from .context import finisher
from .programs import Programs

_MAX_GRID = 96  # most samples per side of a footprint when projecting it onto the faces
_MARGIN = 3  # texels added around each face box (bilinear and mip footprints)


def face_coords(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Face index (0..5: +X -X +Y -Y +Z -Z) and (s, t) in [0, 1] of directions (n, 3),
    by the OpenGL cube map convention (shaders/cube_face.frag inverts it)."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    face = np.where(
        (ax >= ay) & (ax >= az),
        np.where(x > 0, 0, 1),
        np.where(ay >= az, np.where(y > 0, 2, 3), np.where(z > 0, 4, 5)),
    )
    ma = np.choose(face, [ax, ax, ay, ay, az, az])
    sc = np.choose(face, [-z, z, x, x, x, -x])
    tc = np.choose(face, [-y, -y, z, -z, -y, -y])
    return face, (sc / ma + 1.0) / 2.0, (tc / ma + 1.0) / 2.0


def footprint_boxes(
    rect, pad, size: int, rotation: float = 0.0
) -> dict[int, tuple[int, int, int, int]]:
    """Per face, the texel box (x0, y0, x1, y1) that a highlight at `rect` (u, v, w, h)
    turned by `rotation` degrees (method.latlong) can touch, with its transparent border
    (`pad` as in LayerEnv).

    The footprint is sampled on a grid at most about a texel apart (up to _MAX_GRID per
    side); each box grows by twice the grid spacing (the most a face's extent can lie
    between two samples, where the footprint crosses onto another face) plus a margin.
    A rotation keeps the spacing (it turns the plane where u' and v' degrees are equal)."""
    u, v, w, h = rect
    # The padded texture spans s in [-ox/sx, (1 - ox)/sx]: a footprint 1/sx times wider, centred.
    ws, hs = w / pad[0], h / pad[1]
    texel = 90.0 / size  # degrees per texel, at most
    nu = int(np.clip(np.ceil(ws * 360.0 / texel), 8, _MAX_GRID)) + 1
    nv = int(np.clip(np.ceil(hs * 180.0 / texel), 8, _MAX_GRID)) + 1
    step = max(ws * 360.0 / (nu - 1), hs * 180.0 / (nv - 1))
    margin = int(np.ceil(2.0 * step / texel)) + _MARGIN
    if rotation == 0.0:
        uu = np.linspace(u - ws / 2, u + ws / 2, nu)
        vv = np.clip(np.linspace(v - hs / 2, v + hs / 2, nv), 0.0, 1.0)
        U, V = np.meshgrid(uu, vv)
    else:
        # Texture-frame offsets (xt = 2 du, yt = dv) turned back into lat-long offsets.
        XT, YT = np.meshgrid(np.linspace(-ws, ws, nu), np.linspace(-hs / 2, hs / 2, nv))
        r = np.radians(rotation)
        c, sn = np.cos(r), np.sin(r)
        U = u + (c * XT + sn * YT) / 2.0
        V = np.clip(v - sn * XT + c * YT, 0.0, 1.0)
    face, s, t = face_coords(from_latlong(U.ravel(), V.ravel()))
    boxes = {}
    for f in range(6):
        m = face == f
        if m.any():
            x0 = max(0, int(np.floor(s[m].min() * size)) - margin)
            y0 = max(0, int(np.floor(t[m].min() * size)) - margin)
            x1 = min(size, int(np.ceil(s[m].max() * size)) + margin)
            y1 = min(size, int(np.ceil(t[m].max() * size)) + margin)
            boxes[f] = (x0, y0, x1, y1)
    return boxes


class LayerEnv:
    """One highlight layer's environment textures on the GPU (highlight, background)."""

    def __init__(
        self,
        hl_tex: moderngl.Texture,
        pad: tuple,
        bg_tex: moderngl.Texture,
        footprint: tuple[float, float],
        bg_scale: float,
    ):
        self.hl_tex, self.pad, self.bg_tex = hl_tex, pad, bg_tex
        self.footprint = footprint
        self.bg_scale = bg_scale

    def rect(self, position) -> tuple[float, float, float, float]:
        """(u, v, w, h) of a Placement (or a (u, v) pair): w, h the scaled footprint."""
        pl = placement_of(position)
        w, h = pl.footprint(self.footprint)
        return (pl.u, pl.v, w, h)

    @staticmethod
    def shape(position) -> tuple[float, float, float, float]:
        """(cos, sin) of a Placement's rotation and its opacity: the `u_shape` uniform of
        the shaped-footprint shaders (FOOTPRINT_SHAPE)."""
        pl = placement_of(position)
        r = np.radians(pl.rotation)
        return (float(np.cos(r)), float(np.sin(r)), float(pl.opacity), 0.0)

    def release(self):
        self.hl_tex.release()
        self.bg_tex.release()


class CubeBuilder:
    """Renders Env into a cube map per layer; skips layers whose position did not change."""

    def __init__(
        self,
        ctx: moderngl.Context,
        programs: Programs,
        size: int,
        layers: int,
        mipmaps: bool = True,
        shaped: bool = False,
    ):
        self.ctx = ctx
        self.shaped = shaped  # rotation and opacity keys: the FOOTPRINT_SHAPE variant
        self.size = size
        self.mipmaps = mipmaps
        self._filter = (
            (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
            if mipmaps
            else (moderngl.LINEAR, moderngl.LINEAR)
        )
        self._finish = finisher(ctx)
        self.prog = programs.get(
            "fullscreen.vert", "cube_face.frag", {"FOOTPRINT_SHAPE": True} if shaped else None
        )
        self.vao = ctx.vertex_array(self.prog, [])
        self.face_tex = ctx.texture((size, size), 4, dtype="f2")
        self.fbo = ctx.framebuffer(color_attachments=[self.face_tex])
        self.buffer = ctx.buffer(reserve=size * size * 4 * 2)
        self.cubes = []
        for _ in range(layers):
            cube = ctx.texture_cube((size, size), 4, dtype="f2")
            cube.filter = self._filter
            self.cubes.append(cube)
        self._built: list[tuple | None] = [None] * layers
        self._boxes: list[dict | None] = [None] * layers  # face boxes of each cube's highlight
        self.rebuilds = 0
        self.texels = 0  # texels the last update rendered (6 S^2 for a full one)
        self.partial = True  # update only what the moved highlight touches

    def update(self, i: int, env: LayerEnv, position: Placement | tuple[float, float]) -> bool:
        """Make cube i show `env` at `position` (a Placement or (u, v)); False if it
        already did."""
        pl = placement_of(position)
        if pl.turned and not self.shaped:
            raise ValueError("a rotated or faded footprint needs a CubeBuilder(shaped=True)")
        key = (id(env), pl)
        old = self._built[i]
        if old == key:
            return False
        full = (0, 0, self.size, self.size)
        here = (
            footprint_boxes(env.rect(pl), env.pad, self.size, pl.rotation) if self.partial else None
        )
        if old is not None and old[0] == key[0] and self.partial:
            boxes = dict(self._boxes[i])  # where the highlight was
            for f, b in here.items():
                a = boxes.get(f, b)
                boxes[f] = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
        else:
            boxes = dict.fromkeys(range(6), full)
        self._boxes[i] = here
        p = self.prog
        env.hl_tex.use(0)
        env.bg_tex.use(1)
        p["u_hl"] = 0
        p["u_bg"] = 1
        p["u_size"] = float(self.size)
        p["u_rect"] = env.rect(pl)
        if self.shaped:
            p["u_shape"] = env.shape(pl)
        p["u_pad"] = env.pad
        p["u_bg_scale"] = env.bg_scale
        self.fbo.use()
        self.ctx.viewport = full
        for face, (x0, y0, x1, y1) in sorted(boxes.items()):
            box = (x0, y0, x1 - x0, y1 - y0)
            self.fbo.scissor = box
            p["u_face"] = face
            self.vao.render(moderngl.TRIANGLES, vertices=3)
            self._finish()  # wait without the GIL; read_into would hold it while waiting
            self.fbo.read_into(self.buffer, viewport=box, components=4, dtype="f2")
            self.cubes[i].write(face, self.buffer, viewport=box)
        self.fbo.scissor = None
        if self.mipmaps:
            self.cubes[i].build_mipmaps()
            self.cubes[i].filter = self._filter
        self._built[i] = key
        self.rebuilds += 1
        self.texels = sum((b[2] - b[0]) * (b[3] - b[1]) for b in boxes.values())
        return True

    def release(self):
        self.ctx.detect_framebuffer(0).use()  # see FrameRenderer.release
        for obj in [self.vao, self.fbo, self.face_tex, self.buffer, *self.cubes]:
            obj.release()

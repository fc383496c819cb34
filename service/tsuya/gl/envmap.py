"""The dynamic cube environment map: six faces of Env, rebuilt when the layer changes.

moderngl cannot attach a cube face to a framebuffer, so each face is rendered into a 2D
half-float target, copied into a GL buffer with `read_into` and from there into the face
with `cube.write` (the copy stays on the GPU). Then mipmaps, where the lookup minifies
the cube (quality.choose.needs_mipmaps); sampled seamlessly.

Each face is drawn in up to three passes (cube_face.frag's FACE_PASS): one box per
texel, then the footprint split into boxes where a texel is longer than a texel of the
highlight or the background (`split_boxes`: around the poles, or where the texture is
finer than the cube), then the pole texels in 4 x 4 parts (`pole_boxes`).

When only the keyed placement moved, Env changed only where the highlight was or now is:
those texels (a conservative box per face, found by projecting the two footprints onto
the faces, turned by the keys' rotation) are re-rendered under a scissor and written
back; the rest of the cube stays.

Where a layer's background is a constant colour (or has intensity 0), Env turns with its
highlight: Env at (u, v) is Env at (CUBE_U, v) turned about the lat-long's axis by
(u - CUBE_U) turns, and Env at opacity a is B + a (Env at opacity 1 - B), B the constant.
Such a layer's cube is drawn at CUBE_U and opacity 1 (`LayerEnv.cube_placement`) and the
frame pass turns its lookup and fades it (`LookupFrame`): a highlight that moves along u
and fades, as the keys of a turntable and a pin's fade move it, costs no redraw; at
opacity 0 (a hidden pin) such a layer shows B alone and reads whichever cube it had.
Layers that ask for the same cube (the same textures, footprint and placement in the
cube's frame) share one (`CubeBuilder.show`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import moderngl
import numpy as np

from ..constants import CUBE_TAP_TEXELS, POLE_TEXELS
from ..method.keys import Placement, placement_of
from ..method.latlong import from_latlong
from .context import finisher
from .programs import Programs

_MAX_GRID = 96  # most samples per side of a footprint when projecting it onto the faces
_MARGIN = 3  # texels added around each face box (bilinear and mip footprints)
CUBE_U = 0.5  # where a turnable layer's cube holds its highlight: the +Z face's centre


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


def turned_extent(w: float, h: float, rotation: float) -> tuple[float, float]:
    """(width in u', height in v') of the box around a (w, h) footprint turned by
    `rotation` degrees in the plane where u' and v' degrees are equal (method.latlong)."""
    if rotation == 0.0:
        return w, h
    r = np.radians(rotation)
    c, sn = abs(np.cos(r)), abs(np.sin(r))
    return c * w + sn * h / 2.0, 2.0 * sn * w + c * h


def footprint_boxes(rect, size: int, rotation: float = 0.0) -> dict[int, tuple[int, int, int, int]]:
    """Per face, the texel box (x0, y0, x1, y1) that a highlight at `rect` (u, v, w, h)
    turned by `rotation` degrees (method.latlong) can touch.

    The footprint is sampled on a grid at most about a texel apart (up to _MAX_GRID per
    side); each box grows by twice the grid spacing (the most a face's extent can lie
    between two samples, where the footprint crosses onto another face) plus a margin.
    A rotation keeps the spacing (it turns the plane where u' and v' degrees are equal)."""
    u, v, w, h = rect
    texel = 90.0 / size  # degrees per texel, at most
    # a texel near a pole spans more of u' (1 / sin of the polar angle): the footprint's
    # coverage of a texel reaches that much further around
    hb = turned_extent(w, h, rotation)[1]
    lo, hi = np.clip([v - hb / 2, v + hb / 2], 0.0, 1.0)
    sin_min = 0.0 if lo <= 0.0 or hi >= 1.0 else min(np.sin(np.pi * lo), np.sin(np.pi * hi))
    reach = np.radians(2.0 * texel) / (2.0 * np.pi * max(sin_min, np.radians(texel)))
    if rotation != 0.0:
        h = h + 4.0 * reach  # turned, the reach along u' may lie along either axis
    w = min(w + 2.0 * reach, 1.0)
    nu = int(np.clip(np.ceil(w * 360.0 / texel), 8, _MAX_GRID)) + 1
    nv = int(np.clip(np.ceil(h * 180.0 / texel), 8, _MAX_GRID)) + 1
    step = max(w * 360.0 / (nu - 1), h * 180.0 / (nv - 1))
    margin = int(np.ceil(2.0 * step / texel)) + _MARGIN
    if rotation == 0.0:
        uu = np.linspace(u - w / 2, u + w / 2, nu)
        vv = np.clip(np.linspace(v - h / 2, v + h / 2, nv), 0.0, 1.0)
        U, V = np.meshgrid(uu, vv)
    else:
        # Texture-frame offsets (xt = 2 du, yt = dv) turned back into lat-long offsets.
        XT, YT = np.meshgrid(np.linspace(-w, w, nu), np.linspace(-h / 2, h / 2, nv))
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


Box = tuple[int, int, int, int]  # x0, y0, x1, y1 texels of a face


def split_boxes(
    rect, size: int, hl_size, bg_size, bg_scale: float, rotation: float = 0.0
) -> dict[int, list[Box]]:
    """Per face, the texel boxes whose texels are longer than CUBE_TAP_TEXELS texels of the
    highlight (of `hl_size` (w, h) texels over `rect` (u, v, w, h)) or of a background
    image (`bg_size`, over the whole lat-long): there a texel's footprint is split into
    boxes (cube_face.frag, FACE_PASS 1); elsewhere one box is the texel's mean. A texel
    spans up to 2 / size radians; a texture's texel along u' shrinks as sin(polar angle)
    toward the poles, so the split is needed in caps around them, or everywhere the
    texture is finer than the cube. A footprint turned by `rotation` degrees is bounded by
    its box, its texels measured along u' and v'."""
    tau = 2.0 / size
    _, v, w, h = rect
    full = {f: [(0, 0, size, size)] for f in range(6)}
    out: dict[int, list[Box]] = {f: [] for f in range(6)}

    def cap(lim: float) -> float | None:
        """Angular radius of the caps where sin(polar angle) < lim (None: everywhere)."""
        return (
            None if lim >= np.sin(np.radians(40.0)) else float(np.arcsin(lim)) if lim > 0 else 0.0
        )

    caps = []
    W, H = hl_size
    r = np.radians(rotation)
    c, sn = abs(np.cos(r)), abs(np.sin(r))
    per_u = np.hypot(c * W / w, 2.0 * sn * H / h)  # H's texels per unit of u'
    per_v = np.hypot(sn * W / (2.0 * w), c * H / h)  # and of v'
    lim_hl = tau * per_u / (2 * np.pi * CUBE_TAP_TEXELS)
    hb = turned_extent(w, h, rotation)[1]
    lo, hi = v - hb / 2, v + hb / 2
    sin_min = 0.0 if lo <= 0.0 or hi >= 1.0 else min(np.sin(np.pi * lo), np.sin(np.pi * hi))
    if tau * per_v / np.pi > CUBE_TAP_TEXELS or sin_min < lim_hl:
        for f, b in footprint_boxes(rect, size, rotation).items():
            out[f].append(b)
    if bg_size is not None and bg_scale > 0.0 and bg_size[0] * bg_size[1] > 1:
        Wb, Hb = bg_size
        radius = cap(tau * Wb / (2 * np.pi * CUBE_TAP_TEXELS))
        if radius is None or tau * Hb / np.pi > CUBE_TAP_TEXELS:
            return full
        caps.append(radius)
    for radius in caps:
        half = int(np.ceil(size / 2 * np.tan(radius))) + _MARGIN
        lo = int(np.clip(size // 2 - half, 0, size))
        hi = int(np.clip(size // 2 + half, 0, size))
        b = (lo, lo, hi, hi)
        out[2].append(b)
        out[3].append(b)
    return out


def pole_boxes(rect, size: int, bg_image: bool, rotation: float = 0.0) -> dict[int, Box]:
    """The texels at each pole the highlight (turned by `rotation` degrees) or a background
    image reaches (faces +Y and -Y: their centres), averaged from 4 x 4 parts
    (cube_face.frag, FACE_PASS 2)."""
    _, v, w, h = rect
    h = turned_extent(w, h, rotation)[1]
    c, r = size // 2, POLE_TEXELS
    box = (max(c - r, 0), max(c - r, 0), min(c + r, size), min(c + r, size))
    reach = (POLE_TEXELS + 1) * 2.0 / size / np.pi  # the pole texels' reach in v'
    out = {}
    if bg_image or v - h / 2 <= reach:
        out[2] = box
    if bg_image or v + h / 2 >= 1.0 - reach:
        out[3] = box
    return out


def _meet(a: Box, b: Box) -> Box | None:
    x0, y0, x1, y1 = max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])
    return (x0, y0, x1, y1) if x0 < x1 and y0 < y1 else None


@dataclass(frozen=True)
class LookupFrame:
    """How the frame pass reads a layer's cube: `turn`, the u offset (turns) of its
    placement from the cube's (CUBE_U); `fade`, the placement's opacity where the cube was
    drawn at opacity 1; `background`, the constant B the fade goes toward (premultiplied
    RGBA, as the cube holds it). Identity: (0, 1, B)."""

    turn: float = 0.0
    fade: float = 1.0
    background: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def matrix(self) -> np.ndarray:
        """(3, 3) float64: the rotation about y that takes a lookup direction into the
        cube's frame (u' less `turn`: atan2(x, z) less 2 pi turn; method.latlong)."""
        a = 2.0 * np.pi * self.turn
        c, s = (1.0, 0.0) if self.turn == 0.0 else (np.cos(a), np.sin(a))
        return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


class LayerEnv:
    """One highlight layer's environment textures on the GPU (highlight, background), and
    the background's constant colour where it has no image (`bg_color`; None: an image).
    `upload_s`: the seconds their upload took (what a renderer handed them saves)."""

    def __init__(
        self,
        hl_tex: moderngl.Texture,
        bg_tex: moderngl.Texture,
        footprint: tuple[float, float],
        bg_scale: float,
        bg_color: tuple[float, float, float, float] | None = None,
        upload_s: float = 0.0,
    ):
        self.hl_tex, self.bg_tex = hl_tex, bg_tex
        self.footprint = footprint
        self.bg_scale = bg_scale
        self.bg_color = bg_color
        self.upload_s = upload_s

    @property
    def turnable(self) -> bool:
        """Whether Env turns and fades with the highlight (see the module docstring): the
        background is a constant, or is not shown."""
        return self.bg_color is not None or self.bg_scale == 0.0

    def cube_placement(self, position) -> tuple[Placement | None, LookupFrame]:
        """The placement a cube of this layer is drawn at for `position`, and how the
        frame pass reads that cube so that it shows `position`. None: any cube will do (a
        turnable layer at opacity 0 shows its constant background alone)."""
        pl = placement_of(position)
        if not self.turnable:
            return pl, LookupFrame()
        if self.bg_scale == 0.0 or self.bg_color is None:
            b = (0.0, 0.0, 0.0, 0.0)
        else:  # as a cube holds it: the constant texture (half) times the intensity, in half
            c = np.asarray(self.bg_color, np.float16).astype(np.float32) * np.float32(self.bg_scale)
            r, g, bl, a = (float(x) for x in c.astype(np.float16))
            b = (r, g, bl, a)
        look = LookupFrame(float(pl.u) - CUBE_U, float(pl.opacity), b)
        if pl.opacity == 0.0:
            return None, replace(look, turn=0.0)
        return replace(pl, u=CUBE_U, opacity=1.0), look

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

    def release(self) -> None:
        """Release the textures (once: a second call does nothing)."""
        if getattr(self, "_released", False):
            return
        self._released = True
        self.hl_tex.release()
        self.bg_tex.release()


class CubeBuilder:
    """Renders Env into cube maps (`layers` of them); skips a cube whose environment and
    placement did not change. `show` gives each layer of a frame its cube."""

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
        # one box per texel, the split footprint, the pole texels (cube_face.frag)
        self.progs = [
            programs.get(
                "fullscreen.vert", "cube_face.frag", {"FACE_PASS": k, "FOOTPRINT_SHAPE": shaped}
            )
            for k in range(3)
        ]
        self.vaos = [ctx.vertex_array(p, []) for p in self.progs]
        self.face_tex = ctx.texture((size, size), 4, dtype="f2")
        self.fbo = ctx.framebuffer(color_attachments=[self.face_tex])
        self.buffer = ctx.buffer(reserve=size * size * 4 * 2)
        self.cubes = []
        for _ in range(layers):
            cube = ctx.texture_cube((size, size), 4, dtype="f2")
            cube.filter = self._filter
            self.cubes.append(cube)
        self._built: list[tuple | None] = [None] * layers
        # face boxes of each cube's highlight
        self._boxes: list[dict[int, Box] | None] = [None] * layers
        self._last: list[int | None] = []  # each layer's cube in the last `show`
        self.rebuilds = 0
        self.texels = 0  # texels the last update rendered (6 S^2 for a full one)
        self.partial = True  # update only what the moved highlight touches

    def show(self, envs: list[LayerEnv], places: list[Placement | None]) -> tuple[list[int], int]:
        """The cube of each layer (envs and places: one per layer, the placement in the
        cube's frame, `LayerEnv.cube_placement`; None: any cube), and how many cubes were
        redrawn. Layers that ask for the same environment at the same placement share a
        cube; a cube that shows what a layer asks for already is kept; the others are
        redrawn, each in the cube its layer had last (a partial update, where that showed
        the same environment). A layer that takes any cube keeps its last one."""
        keys = [(id(e), p) for e, p in zip(envs, places)]
        slot: dict[int, int] = {}  # layer -> cube
        for i, k in enumerate(keys):
            held = [c for c, b in enumerate(self._built) if b == k]
            if k[1] is None:
                last = self._last[i] if i < len(self._last) else None
                slot[i] = last if last is not None else 0
            elif held:
                slot[i] = held[0]
        redrawn = 0
        for i, k in enumerate(keys):
            if i in slot:
                continue
            same = [j for j in slot if keys[j] == k]
            if same:  # drawn for an earlier layer this frame
                slot[i] = slot[same[0]]
                continue
            taken = {c for j, c in slot.items() if keys[j][1] is not None}
            free = [c for c in range(len(self.cubes)) if c not in taken]
            last = self._last[i] if i < len(self._last) else None
            slot[i] = last if last in free else free[0]
            place = places[i]
            assert place is not None  # (a layer that takes any cube has its slot above)
            self.update(slot[i], envs[i], place)
            redrawn += 1
        shown = [slot[i] for i in range(len(keys))]
        self._last = list(shown)
        return shown, redrawn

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
        here = footprint_boxes(env.rect(pl), self.size, pl.rotation) if self.partial else None
        if old is not None and old[0] == key[0] and self.partial:
            was = self._boxes[i]
            assert was is not None and here is not None  # both partial builds
            boxes = dict(was)  # where the highlight was
            for f, b in here.items():
                a = boxes.get(f, b)
                boxes[f] = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
        else:
            boxes = dict.fromkeys(range(6), full)
        self._boxes[i] = here
        rect = env.rect(pl)
        bg_size = env.bg_tex.size
        bg_image = env.bg_scale > 0.0 and bg_size[0] * bg_size[1] > 1
        splits = split_boxes(rect, self.size, env.hl_tex.size, bg_size, env.bg_scale, pl.rotation)
        poles = pole_boxes(rect, self.size, bg_image, pl.rotation)
        env.hl_tex.use(0)
        env.bg_tex.use(1)
        for p in self.progs:
            for name, value in (
                ("u_hl", 0),
                ("u_bg", 1),
                ("u_size", float(self.size)),
                ("u_rect", rect),
                ("u_bg_scale", env.bg_scale),
                ("u_shape", env.shape(pl)),
            ):
                if name in p:
                    p[name] = value
        self.fbo.use()
        self.ctx.viewport = full
        for face, box in sorted(boxes.items()):
            passes = [(0, box)]
            passes += [(1, m) for b in splits[face] if (m := _meet(box, b))]
            if face in poles and (m := _meet(box, poles[face])):
                passes.append((2, m))
            for k, (x0, y0, x1, y1) in passes:
                self.fbo.scissor = (x0, y0, x1 - x0, y1 - y0)
                self.progs[k]["u_face"] = face
                self.vaos[k].render(moderngl.TRIANGLES, vertices=3)
            self._finish()  # wait without the GIL; read_into would hold it while waiting
            x0, y0, x1, y1 = box
            vp = (x0, y0, x1 - x0, y1 - y0)
            self.fbo.read_into(self.buffer, viewport=vp, components=4, dtype="f2")
            self.cubes[i].write(face, self.buffer, viewport=vp)
        self.fbo.scissor = None  # type: ignore[assignment]  # None: no scissor (the stub says a box)
        if self.mipmaps:
            self.cubes[i].build_mipmaps()
            self.cubes[i].filter = self._filter
        self._built[i] = key
        self.rebuilds += 1
        self.texels = sum((b[2] - b[0]) * (b[3] - b[1]) for b in boxes.values())
        return True

    def release(self) -> None:
        self.ctx.detect_framebuffer(0).use()  # see FrameRenderer.release
        objs: list[
            moderngl.VertexArray
            | moderngl.Framebuffer
            | moderngl.Texture
            | moderngl.Buffer
            | moderngl.TextureCube
        ] = [*self.vaos, self.fbo, self.face_tex, self.buffer, *self.cubes]
        for obj in objs:
            obj.release()

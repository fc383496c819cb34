"""The frame pass: a resolved scene on the GPU, and its frames.

`FrameRenderer(ctx, programs, scene, settings)` uploads what every frame of a job shares
once (the mesh, the materials' textures, each highlight layer's textures, mask and
pseudo-normal offsets), compiles the one shader variant the scene needs (gl/variant.py)
and makes its targets; per frame it updates the cube maps whose layer moved, draws and
resolves (anti-aliasing, PNG encoding; an anti-aliased frame tile by tile, gl/tiles.py)
and reads back into caller-owned, preallocated numpy arrays (`io.frames.FrameArrays`).

Draws, per frame (gl/draws.py): the OPAQUE and MASK materials (one draw per material
and face-mask class; MASK cuts in the shader), back faces culled for single-sided
materials (glTF `doubleSided` false) and, for a closed mesh seen from outside, for
opaque ones too (gl/culling.py); the outlines, MToon's inverted hull (shaders/outline.*),
front faces culled; the BLEND materials, blended premultiplied over the rest, back to
front; depth written only for transparentWithZWrite.

Each material's parameters are uniforms set per draw (shaders/cel.glsl); its textures are
its own (straight alpha, the sampler's wrap and filters), sampled with the file's UVs.
Layer AOVs are packed four to a float target (`lookup0`, ...); `FrameArrays.exr` holds a
view of each in its own name.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import moderngl
import numpy as np

from ..io.frames import FrameArrays, is_data
from ..method.frame import Camera
from ..method.keys import Placement, placement_of
from ..method.material import Texture
from ..method.proxies import CapsuleProxy, Proxy, as_proxy, gl_capsule, gl_offsets
from ..quality.auto import RenderSettings
from ..scene import Scene
from . import culling, textures, tiles
from .context import finisher
from .draws import Draw, back_to_front, sort_draws
from .envmap import CubeBuilder, LayerEnv, LookupFrame
from .programs import Programs
from .variant import AOV_COMPONENTS, bool_array, int_array, layers_on, targets, variant

_SHADE_MODE = {"base": 0, "flat": 1, "texture": 2}
_OUTLINE_RULE = {"world": 0, "1.0": 1, "0.x": 2}


def _uniform(prog: moderngl.Program, name: str) -> moderngl.Uniform:
    """`prog[name]`, a uniform (moderngl types a program's members as any kind)."""
    return cast(moderngl.Uniform, prog[name])


def _same_env(a, b) -> bool:
    """Whether two scene layers have the same environment: highlight, background (image or
    colour, and intensity) and footprint."""
    ha, hb = a.spec, b.spec

    def same(x, y) -> bool:
        return (x is None and y is None) or (
            x is not None and y is not None and x.shape == y.shape and np.array_equal(x, y)
        )

    return (
        tuple(ha.footprint) == tuple(hb.footprint)
        and ha.background.intensity == hb.background.intensity
        and tuple(ha.background.color) == tuple(hb.background.color)
        and same(a.highlight, b.highlight)
        and same(a.background, b.background)
    )


def _data_kind(name: str) -> int:
    """A target's kind for the resolve's `centre` (resolve.frag: SRC_KIND)."""
    if not is_data(name):
        return 0
    return {"N": 1, "Nb": 1, "Z": 2}.get(name, 3)


def _f4(m) -> tuple:
    """A 4x4 (or 3x3) matrix as a column-major uniform."""
    return tuple(np.asarray(m, dtype=np.float64).T.reshape(-1))


@dataclass
class GpuLayer:
    """A highlight layer's per-job data as the GPU pass needs it: its environment
    textures, pseudo-normal proxy, gamma, intensity, lookup ("reflect" | "normal"), space
    ("view" | "world"), face mask (m,) bool or None, mask image (H, W, 1) float32 or None,
    whether its keys turn or fade the footprint, and its name."""

    env: LayerEnv
    pseudo: Proxy
    gamma: float
    intensity: float
    lookup: str
    space: str
    face_mask: np.ndarray | None
    mask_image: np.ndarray | None
    shaped: bool
    name: str


@dataclass
class Timings:
    env_ms: float = 0.0
    draw_ms: float = 0.0
    readback_ms: float = 0.0
    cube_rebuilds: int = 0
    culled: bool = False  # back faces were culled (a closed mesh seen from outside)


CubeKey = tuple[int, int, bool, bool]  # a CubeBuilder's face size, layers, mipmaps, shaped


def cube_key(settings: RenderSettings, layers: int, shaped: bool) -> CubeKey:
    """What a CubeBuilder is made of (face size, layers, mipmaps, shaped): renderers of
    one scene whose settings give the same key can draw with the same cubes."""
    assert settings.face_size is not None  # cube settings have a face size
    return (settings.face_size, layers, settings.mipmaps, shaped)


class FrameRenderer:
    """A resolved scene on the GPU under its render settings (see the module docstring):
    `scene`, `settings`, `targets`, `variant` (its defines), `layers`, `cubes` (None in
    direct mode), `exr_names` (the EXR's AOVs in order)."""

    cull_closed = True  # cull back faces of a closed mesh seen from outside
    share_envs = True  # layers with the same environment share one LayerEnv (and cube)
    split_layers = True  # one program per face-mask class, without the layers it lacks
    turn_cubes = True  # turnable layers' cubes are drawn at CUBE_U and turned at lookup
    # (x, y, w, h) output pixels (y: the readback array's row) that a frame draws and
    # resolves; None: all. The pilot (rendering.pilot) measures only where highlights show.
    region: tuple[int, int, int, int] | None = None

    def __init__(
        self,
        ctx: moderngl.Context,
        programs: Programs,
        scene: Scene,
        settings: RenderSettings,
        envs: dict[int, LayerEnv] | None = None,
        own_envs: bool = False,
        cubes: dict[CubeKey, CubeBuilder] | None = None,
    ):
        """envs: the layers' environments already on the GPU, by id of their SceneLayer:
        taken from there and new ones added (the pilot builds one renderer per setting on
        one upload); released with this renderer only where it owns them (`own_envs`).
        cubes: cube builders of renderers of this scene on those envs, by `cube_key`: taken
        from there and a new one added, so that a setting that differs from another only in
        its anti-aliasing redraws no cube it already holds; never released here."""
        self.ctx, self.programs = ctx, programs
        self._shared_envs = envs
        self._own_envs = own_envs
        self._own_cubes = cubes is None  # else the cubes' owner releases them
        self.scene, self.settings = scene, settings
        self.shading = scene.shading
        self.origin = np.asarray(scene.fit.target, dtype=np.float64)
        self.radius = float(scene.fit.bound)
        self.closed = scene.mesh.closed
        self.targets = targets(scene.job.spec, settings)
        self.variant = variant(scene, settings, self.targets, int(ctx.info["GL_MAX_DRAW_BUFFERS"]))
        self.defines = self.variant.defines
        self.exr_names = list(self.variant.exr_names)
        self.layers: list[GpuLayer] = []
        self._objs: list = []
        self._shade_objs: list = []  # the frame pass's targets (`_shade`), remade larger
        self._mat_tex: dict[int, moderngl.Texture] = {}
        self.cubes: CubeBuilder | None = None
        self._finish = finisher(ctx)
        try:
            self._upload_layers()
            self._make_programs()
            self._upload_mesh()
            self._make_targets()
            if settings.mode == "cube" and self.layers:
                key = cube_key(settings, len(self.layers), self.variant.shaped)
                self.cubes = (cubes or {}).get(key)
                if self.cubes is None:
                    self.cubes = CubeBuilder(ctx, programs, *key)
                    if cubes is not None:
                        cubes[key] = self.cubes
        except BaseException:
            self.release()
            raise
        self.timings = Timings()

    # ------------------------------------------------------------ set-up

    def _upload_layers(self) -> None:
        """Each layer's environment textures (layers with the same highlight, background
        and footprint share one LayerEnv, and so may share a cube), proxy and lookup."""
        seen: list[tuple] = []  # (layer, its LayerEnv) of the environments uploaded
        for sl, path in zip(self.scene.layers, self.scene.paths):
            h = sl.spec
            env = next((e for o, e in seen if self.share_envs and _same_env(o, sl)), None)
            if env is None and self._shared_envs is not None:
                env = self._shared_envs.get(id(sl))
            if env is None:
                env = self._upload_env(sl)
                if self._shared_envs is not None:
                    self._shared_envs[id(sl)] = env
            if all(e is not env for _, e in seen):
                seen.append((sl, env))
            pseudo = as_proxy(sl.proxy if sl.proxy is not None else sl.center)
            self.layers.append(
                GpuLayer(
                    env,
                    pseudo,
                    h.gamma,
                    h.intensity,
                    h.lookup,
                    h.space,
                    sl.face_mask,
                    sl.mask_image,
                    path.turns,
                    h.name,
                )
            )

    def _upload_env(self, sl) -> LayerEnv:
        h = sl.spec
        t0 = time.perf_counter()
        hl_tex = textures.upload_highlight(self.ctx, sl.highlight)
        try:
            bg_tex = (
                textures.upload(self.ctx, sl.background, repeat_x=True)
                if sl.background is not None
                else textures.constant(self.ctx, h.background.color)
            )
        except BaseException:
            hl_tex.release()
            raise
        color = tuple(h.background.color) if sl.background is None else None
        took = time.perf_counter() - t0
        return LayerEnv(hl_tex, bg_tex, tuple(h.footprint), h.background.intensity, color, took)

    def _make_programs(self) -> None:
        """The frame pass's programs: one per face-mask class of the draws where layers
        mask faces (`layers_on`: a layer a class's faces do not carry is compiled out of
        its program, so its lookup costs nothing there), else one; and the outline's."""
        v, d = self.variant, self.defines
        masks = [lay.face_mask for lay in self.layers] if d["MASK_FACES"] else []
        self.draws = sort_draws(self.scene.mesh, self.shading, masks, self.origin)
        classes = {dr.bits for dr in self.draws.opaque}
        classes |= {dr.bits for u in self.draws.blend for dr in u.draws}
        split = bool(d["MASK_FACES"] and self.split_layers)
        self.progs = {
            b: self.programs.get(
                "shade.vert", "shade.frag", layers_on(v.defines, b) if split else v.defines
            )
            for b in (sorted(classes) if split else [0])
        }
        self._class = (lambda bits: bits) if split else (lambda bits: 0)
        self.prog = next(iter(self.progs.values()))
        self.outline_prog = None
        if v.outline_defines is not None:
            self.outline_prog = self.programs.get("outline.vert", "outline.frag", v.outline_defines)

    def _buffer(self, data: np.ndarray) -> moderngl.Buffer:
        buf = self.ctx.buffer(np.ascontiguousarray(data).tobytes())
        self._objs.append(buf)
        return buf

    def _texture(self, tex):
        self._objs.append(tex)
        return tex

    def _upload_mesh(self) -> None:
        ctx, d, mesh = self.ctx, self.defines, self.scene.mesh
        pos = (np.asarray(mesh.positions, dtype=np.float64) - self.origin).astype(np.float32)
        common = [
            (self._buffer(pos), "3f", "in_pos"),
            (self._buffer(mesh.normals.astype(np.float32)), "3f", "in_normal"),
        ]
        if d["MAT_TEXTURE"] or d["MASK_TEXTURE"]:
            assert mesh.uv0 is not None  # the variant reads textures only where there are UVs
            common.append((self._buffer(mesh.uv0.astype(np.float32)), "2f", "in_uv"))
        if d["BASE_VERTEX"]:
            assert mesh.colors is not None  # and vertex colours only where there are some
            common.append((self._buffer(mesh.colors.astype(np.float32)), "4f", "in_color"))
        content = list(common)
        for slot, lay in zip(self.variant.pslot, self.layers):
            if slot >= 0:
                po = gl_offsets(lay.pseudo, mesh.positions, self.radius)
                content.append((self._buffer(po), "3f", f"in_po{slot}"))
        self.n_faces = len(self.draws.faces)
        ibo = self._buffer(self.draws.faces)
        self.vaos = {}
        for b, prog in self.progs.items():
            self.vaos[b] = ctx.vertex_array(
                prog, content, ibo, index_element_size=4, skip_errors=True
            )
            self._objs.append(self.vaos[b])
        if self.outline_prog is not None:
            self.outline_vao = ctx.vertex_array(
                self.outline_prog, common, ibo, index_element_size=4, skip_errors=True
            )
            self._objs.append(self.outline_vao)
        self._upload_units()

    def _upload_units(self) -> None:
        """Texture units: the material textures (straight alpha, their sampler's wrap and
        filter; a white texel where a material has none) on units 0 (base) and 1 (shade),
        then the layers' masks after the environments (see `_bind_layers`)."""
        d = self.defines
        self.units: dict[str, int] = {}
        for name, on in (("u_base_tex", d["MAT_TEXTURE"]), ("u_shade_tex", d["SHADE_TEXTURE"])):
            if on:
                self.units[name] = len(self.units)
        self.white = (
            self._texture(textures.constant(self.ctx, (1.0, 1.0, 1.0, 1.0))) if self.units else None
        )
        self.layer_units = len(self.units)
        self.mask_texs = []
        if d["MASK_TEXTURE"]:
            for lay in self.layers:
                img = (
                    lay.mask_image if lay.mask_image is not None else np.ones((1, 1, 1), np.float32)
                )
                tex = self._texture(textures.upload(self.ctx, img))
                tex.repeat_x = tex.repeat_y = True
                self.mask_texs.append(tex)

    def _texture_for(self, tex: Texture | None) -> moderngl.Texture:
        """The GL texture of a material texture (uploaded once), or the white texel."""
        assert self.white is not None  # a material's textures have their units
        if tex is None:
            return self.white
        key = id(tex.pixels)
        if key not in self._mat_tex:
            mip = getattr(tex, "mipmaps", True)
            t = self._texture(textures.upload(self.ctx, tex.pixels, mipmaps=mip))
            t.repeat_x = tex.wrap[0] != "clamp"
            t.repeat_y = tex.wrap[1] != "clamp"
            if tex.nearest:  # glTF magFilter NEAREST (pixel art, palettes)
                t.filter = (t.filter[0], moderngl.NEAREST)
            self._mat_tex[key] = t
        return self._mat_tex[key]

    def _make_targets(self) -> None:
        """The output targets and the resolve pass; the frame pass's own targets (`_shade`)
        now where they are the output (no anti-aliasing), else at the first frame, sized
        to its tiles (gl/tiles.py)."""
        ctx, t, v = self.ctx, self.targets, self.variant
        self.ssaa = t.samples if t.aa == "ssaa" else 1
        self.msaa = t.samples if t.aa == "msaa" else 0
        aa = t.aa != "none"
        self.tiled = aa  # shaded tile by tile, each resolved into the output
        limit = min(
            tiles.TILE,
            int(ctx.info["GL_MAX_TEXTURE_SIZE"]),
            int(ctx.info["GL_MAX_RENDERBUFFER_SIZE"]),
            *(int(d) for d in ctx.info["GL_MAX_VIEWPORT_DIMS"]),
        )
        self.tile = tiles.tile_px(self.ssaa, self.msaa, limit)
        self.shade_extent = (0, 0)
        self.shade_fbo: moderngl.Framebuffer
        self.shade_texs: list[moderngl.Texture] = []
        self.png_attachment = len(v.target_names)
        self.resolve = None
        if not self.tiled:
            self._shade((t.width, t.height))
            self.read_fbo = self.png_fbo = self.shade_fbo
        if not (aa or (t.png_bits and not v.png_in_shade)):
            return
        fmt, comps = self._format, self._components
        outs = []
        if aa and t.exr:
            outs += [
                self._texture(ctx.texture((t.width, t.height), comps(n), dtype=fmt(n)))
                for n in v.target_names
            ]
        if t.png_bits:
            self.png_tex = self._texture(ctx.texture((t.width, t.height), 4, dtype=self._png_dtype))
            outs.append(self.png_tex)
        d = {
            "NUM_SRC": len(v.target_names),
            "SRC_IS_DATA": bool_array(is_data(n) for n in v.target_names),
            "SRC_KIND": int_array(_data_kind(n) for n in v.target_names),
            "MSAA": self.msaa if self.msaa else None,
            "SSAA": self.ssaa if self.ssaa > 1 else None,
            "RESOLVE_TARGETS": bool(aa and t.exr),
            "PNG_OUT": bool(t.png_bits),
            "PNG_LOCATION": len(v.target_names) if (aa and t.exr) else 0,
        }
        self.resolve = self.programs.get("fullscreen.vert", "resolve.frag", d)
        self.resolve_vao = ctx.vertex_array(self.resolve, [])
        self._objs.append(self.resolve_vao)
        self.resolve_fbo = ctx.framebuffer(outs)
        self._objs.append(self.resolve_fbo)
        self.png_fbo = self.resolve_fbo
        self.png_attachment = len(v.target_names) if (aa and t.exr) else 0
        if aa:
            self.read_fbo = self.resolve_fbo

    def _format(self, name: str) -> str:
        return "f4" if is_data(name) or (name == "beauty" and self._beauty_f4) else "f2"

    @property
    def _png_dtype(self) -> str:
        return "f1" if self.targets.png_bits == 8 else "f4"

    @staticmethod
    def _components(name: str) -> int:
        return AOV_COMPONENTS.get(name, 4)  # lookupK: four packed channels

    def _shade(self, extent: tuple[int, int]) -> None:
        """The frame pass's targets for `extent` (w, h) output pixels at a time, in place
        of any smaller ones."""
        ctx, v = self.ctx, self.variant
        if self._shade_objs:
            ctx.detect_framebuffer(0).use()  # never delete the bound framebuffer (release)
            for obj in reversed(self._shade_objs):
                obj.release()
        k, ms = self.ssaa, self.msaa
        size = (extent[0] * k, extent[1] * k)
        objs = self._shade_objs = [
            ctx.texture(size, self._components(n), samples=ms, dtype=self._format(n))
            for n in v.target_names
        ]
        self.shade_texs = list(objs)
        attachments = list(objs)
        if v.png_in_shade:
            self.png_tex = ctx.texture(size, 4, dtype=self._png_dtype)
            objs.append(self.png_tex)
            attachments.append(self.png_tex)
        objs.append(ctx.depth_renderbuffer(size, samples=ms))
        self.shade_fbo = ctx.framebuffer(attachments, objs[-1])
        objs.append(self.shade_fbo)
        self.shade_extent = extent

    @property
    def _beauty_f4(self) -> bool:
        # Colour targets are half float (what EXR stores), but a 16-bit PNG resolved from
        # the beauty needs more than half's 11 bits, so that beauty is shaded in float.
        return self.targets.png_bits == 16 and self.targets.aa != "none"

    def new_arrays(self) -> FrameArrays:
        """Readback arrays for one frame, to be reused (no per-frame allocation)."""
        t = self.targets
        out = FrameArrays()
        if t.exr:
            for n in self.variant.target_names:
                dt = np.float32 if is_data(n) or (n == "beauty" and self._beauty_f4) else np.float16
                out.exr[n] = np.empty((t.height, t.width, AOV_COMPONENTS.get(n, 4)), dtype=dt)
            for n, (tname, c) in self.variant.lookup_slots.items():
                out.exr[n] = out.exr[tname][..., c : c + 1]  # a view: filled by the readback
        if t.png_bits:
            out.png = np.empty(
                (t.height, t.width, 4), dtype=np.uint8 if t.png_bits == 8 else np.float32
            )
        return out

    # ------------------------------------------------------------ per frame

    def _set(self, name, value):
        """Set a uniform of the frame pass's programs (those that have it)."""
        for prog in self.progs.values():
            if name in prog:
                u = _uniform(prog, name)
                if isinstance(value, np.ndarray):
                    # The compiler may drop trailing array elements no code reads.
                    flat = value.reshape(len(value), -1)[: u.array_length]
                    kind = np.int32 if value.dtype.kind in "iu" else np.float32
                    u.write(flat.astype(kind).tobytes())
                else:
                    u.value = value

    def render(
        self,
        camera: Camera,
        light_world: np.ndarray,
        positions: Sequence[Placement | tuple[float, float]],
        out: FrameArrays,
    ) -> Timings:
        """Draw one frame into `out`: the camera, the light's world direction (3,), and
        each layer's Placement (or plain (u, v)) this frame."""
        places = [placement_of(p) for p in positions]
        for i, pl in enumerate(places):
            if pl.turned and not self.layers[i].shaped:
                raise ValueError(f"layer {i} was built without a shaped footprint (its keys)")
        tm = Timings()
        t0 = time.perf_counter()
        self._slots: list[int] = []
        self._lookups: list[LookupFrame] = []
        if self.cubes is not None:
            envs = [lay.env for lay in self.layers]
            built = [
                e.cube_placement(p) if self.turn_cubes else (p, LookupFrame())
                for e, p in zip(envs, places)
            ]
            self._lookups = [f for _, f in built]
            self._slots, tm.cube_rebuilds = self.cubes.show(envs, [c for c, _ in built])
        t1 = time.perf_counter()
        tm.env_ms = (t1 - t0) * 1e3
        view = camera.view_matrix(self.origin)
        proj = camera.projection_matrix(flip_y=True)
        self._set_camera(camera, view, proj, light_world)
        self._bind_layers(places)
        tm.culled = (
            self.cull_closed and self.closed and culling.outside(view, self.radius, camera.near)
        )
        self._draw(camera, view, proj, light_world, tm.culled)
        self._finish()  # waits without the GIL: the writer thread runs meanwhile
        t2 = time.perf_counter()
        tm.draw_ms = (t2 - t1) * 1e3
        self._read_back(out)
        tm.readback_ms = (time.perf_counter() - t2) * 1e3
        self.timings = tm
        return tm

    def _set_camera(self, camera: Camera, view, proj, light_world) -> None:
        rot = camera.rot
        self._set("u_modelview", _f4(view))
        self._set("u_proj", _f4(proj))
        self._set("u_view_rot", _f4(rot.T))
        self._set("u_cam_rot", _f4(rot))
        self._set("u_light", tuple(rot.T @ np.asarray(light_world, dtype=np.float64)))
        for name, unit in self.units.items():
            self._set(name, unit)

    def _bind_layers(self, places: list[Placement]) -> None:
        """The layers' uniforms and textures: after the material units, the cube maps (one
        per layer) or each layer's highlight and background, then the masks."""
        L = self.layers
        if not L:
            return
        self._set("u_gamma", np.array([x.gamma for x in L], np.float32))
        self._set("u_intensity", np.array([x.intensity for x in L], np.float32))
        if self.defines["PROXY_CAPSULE"]:
            caps = [
                gl_capsule(x.pseudo, self.radius)
                if isinstance(x.pseudo, CapsuleProxy)
                else (0.0, 0.0, 0.0, 0.0)
                for x in L
            ]
            self._set("u_capsule", np.array(caps, np.float32))
        u = self.layer_units
        if self.cubes is not None:
            for i, c in enumerate(self._slots):
                self.cubes.cubes[c].use(u + i)
            self._set("u_cube", np.arange(u, u + len(L), dtype=np.int32))
            if self.defines["CUBE_TURN"]:
                lk = self._lookups
                self._set("u_cube_turn", np.array([f.matrix().T.ravel() for f in lk], np.float32))
                self._set("u_cube_fade", np.array([f.fade for f in lk], np.float32))
                self._set("u_cube_bg", np.array([f.background for f in lk], np.float32))
            u += len(L)
        else:
            for i, lay in enumerate(L):
                lay.env.hl_tex.use(u + 2 * i)
                lay.env.bg_tex.use(u + 2 * i + 1)
            self._set("u_hl", np.arange(u, u + 2 * len(L), 2, dtype=np.int32))
            self._set("u_bg", np.arange(u + 1, u + 2 * len(L), 2, dtype=np.int32))
            self._set(
                "u_rect", np.array([lay.env.rect(p) for lay, p in zip(L, places)], np.float32)
            )
            if self.defines["FOOTPRINT_SHAPE"]:
                self._set("u_shape", np.array([LayerEnv.shape(p) for p in places], np.float32))
            self._set("u_bg_scale", np.array([lay.env.bg_scale for lay in L], np.float32))
            u += 2 * len(L)
        if self.mask_texs:
            for i, tex in enumerate(self.mask_texs):
                tex.use(u + i)
            self._set("u_mask_tex", np.arange(u, u + len(L), dtype=np.int32))

    def _draw(self, camera: Camera, view, proj, light_world, culled: bool) -> None:
        """The frame pass and its resolve: the region's tiles one by one (one tile, the
        frame, where the frame pass draws the output itself)."""
        t = self.targets
        full = (0, 0, t.width, t.height)
        rect = self.region or full
        blend = back_to_front(self.draws.blend, view) if self.draws.blend else []
        if not self.tiled:
            self._draw_tile(camera, view, proj, light_world, culled, blend, full, rect)
            self._resolve(rect, (0, 0))
            return
        need = (min(self.tile, rect[2]), min(self.tile, rect[3]))  # the first tile's
        have = self.shade_extent
        if need[0] > have[0] or need[1] > have[1]:
            self._shade((max(need[0], have[0]), max(need[1], have[1])))
        k = self.ssaa
        for tile in tiles.split(rect, self.tile):
            scissor = (0, 0, k * tile[2], k * tile[3])
            self._draw_tile(camera, view, proj, light_world, culled, blend, tile, scissor)
            self._resolve(tile, tile[:2])

    def _draw_tile(self, camera, view, proj, light_world, culled, blend, tile, scissor) -> None:
        """Draw the output pixels `tile` into the frame pass's targets (from their first
        texel where the frame is tiled), inside `scissor` (their pixels)."""
        ctx, t = self.ctx, self.targets
        clip = tiles.clip(tile, t.width, t.height)
        self._set("u_tile", clip)
        if self.outline_prog is not None and "u_tile" in self.outline_prog:
            _uniform(self.outline_prog, "u_tile").value = clip
        k = self.ssaa
        self.shade_fbo.scissor = scissor
        self.shade_fbo.use()
        ctx.viewport = (0, 0, k * tile[2], k * tile[3])
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        self.shade_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self._draw_surfaces(self.draws.opaque, culled)
        if self.draws.outlines:
            self._draw_outlines(camera, view, proj, light_world)
        if blend:
            ctx.enable(moderngl.BLEND)
            ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
            self._draw_surfaces(blend, False, blend=True)
            ctx.disable(moderngl.BLEND)
            self.shade_fbo.depth_mask = True
        ctx.disable(moderngl.CULL_FACE)
        ctx.front_face = "ccw"

    def _resolve(self, rect: tuple[int, int, int, int], origin: tuple[int, int]) -> None:
        """The resolve pass (anti-aliasing, the PNG's encoding) of the output pixels
        `rect`, the frame pass's targets holding the tile whose first pixel is `origin`;
        nothing where the frame has no resolve."""
        if self.resolve is None:
            return
        for j, tex in enumerate(self.shade_texs):
            tex.use(j)
        if "u_src" in self.resolve:
            u = _uniform(self.resolve, "u_src")  # trailing samplers no code reads are dropped
            u.write(np.arange(u.array_length, dtype=np.int32).tobytes())
        if "u_origin" in self.resolve:
            _uniform(self.resolve, "u_origin").value = origin
        self.resolve_fbo.scissor = rect
        self.resolve_fbo.use()
        self.ctx.viewport = (0, 0, self.targets.width, self.targets.height)
        self.ctx.disable(moderngl.DEPTH_TEST)
        self.resolve_vao.render(moderngl.TRIANGLES, vertices=3)

    def _read_back(self, out: FrameArrays) -> None:
        if out.exr:
            for j, name in enumerate(self.variant.target_names):
                arr = out.exr[name]
                self.read_fbo.read_into(
                    arr,
                    attachment=j,
                    components=arr.shape[2],
                    dtype="f4" if arr.dtype == np.float32 else "f2",
                )
        if out.png is not None:
            self.png_fbo.read_into(
                out.png,
                attachment=self.png_attachment,
                components=4,
                dtype="f1" if out.png.dtype == np.uint8 else "f4",
            )

    def _use_material(self, prog, mi: int):
        """Set material `mi`'s uniforms and bind its textures."""
        m = self.shading[mi]
        c = m.cel

        def put(name, value):
            if name in prog:
                prog[name].value = value

        put("u_factor", tuple(float(x) for x in m.factor))
        put("u_use_tex", 1.0 if m.use_texture and m.texture is not None else 0.0)
        put("u_use_vertex", 1.0 if m.use_vertex else 0.0)
        put("u_threshold", float(c.threshold))
        put("u_softness", float(c.softness))
        put("u_lit", tuple(float(x) for x in c.lit))
        put("u_shade", tuple(float(x) for x in c.shade))
        put("u_shade_mode", _SHADE_MODE[m.shade_from])
        put("u_linear", c.ramp == "linear")
        put("u_cutoff", float(m.alpha_cutoff) if m.alpha_mode == "MASK" else -1.0)
        put("u_blend", m.alpha_mode == "BLEND")
        if "u_base_tex" in self.units:
            self._texture_for(m.texture).use(self.units["u_base_tex"])
        if "u_shade_tex" in self.units:
            st = m.shade_texture if m.shade_from == "texture" else None
            self._texture_for(st).use(self.units["u_shade_tex"])

    def _cull(self, back: bool, front: bool = False):
        """Cull back faces, front faces or none. The y-flipped projection winds outward
        faces clockwise on screen."""
        ctx = self.ctx
        if back or front:
            ctx.front_face = "cw"
            ctx.cull_face = "front" if front else "back"
            ctx.enable(moderngl.CULL_FACE)
        else:
            ctx.disable(moderngl.CULL_FACE)

    def _draw_surfaces(self, draws, culled: bool, blend: bool = False):
        """The frame pass's draws: each with its material's uniforms and culling; blended
        ones write depth only for transparentWithZWrite."""
        cur = None
        mask_faces = self.defines["MASK_FACES"]
        for dr in draws:
            m = self.shading[dr.material]
            c = self._class(dr.bits)
            prog = self.progs[c]
            if (c, dr.material) != cur:
                self._use_material(prog, dr.material)
                self._cull(back=not m.double_sided or (culled and m.alpha_mode == "OPAQUE"))
                if blend:
                    self.shade_fbo.depth_mask = bool(m.z_write)
                cur = (c, dr.material)
            if mask_faces and "u_mask_bits" in prog:
                _uniform(prog, "u_mask_bits").value = dr.bits
            self.vaos[c].render(moderngl.TRIANGLES, vertices=3 * dr.count, first=3 * dr.first)

    def _draw_outlines(self, camera: Camera, view, proj, light_world):
        """MToon's inverted hulls (shaders/outline.*), front faces culled."""
        op = self.outline_prog
        assert op is not None  # render draws outlines where the variant has the pass
        rot = camera.rot

        def put(name, value):
            if name in op:
                _uniform(op, name).value = value

        put("u_modelview", _f4(view))
        put("u_proj", _f4(proj))
        put("u_view_rot", _f4(rot.T))
        put("u_light", tuple(rot.T @ np.asarray(light_world, dtype=np.float64)))
        put("u_aspect_hw", camera.height / camera.width)
        for name, unit in self.units.items():
            put(name, unit)
        self._cull(back=False, front=True)
        for dr in self.draws.outlines:
            self._draw_outline(op, dr)

    def _draw_outline(self, op, dr: Draw) -> None:
        ol = self.shading[dr.material].outline
        assert ol is not None  # draws.outlines holds the materials with an outline
        self._use_material(op, dr.material)
        for name, value in (
            ("u_ol_mode", _OUTLINE_RULE[ol.rule]),
            ("u_ol_width", float(ol.width)),
            ("u_ol_max_dist", float(min(ol.max_distance, 1e30))),
            ("u_ol_color", tuple(float(c) for c in ol.color)),
            ("u_ol_mix", float(ol.lighting_mix)),
        ):
            if name in op:
                op[name].value = value
        self.outline_vao.render(moderngl.TRIANGLES, vertices=3 * dr.count, first=3 * dr.first)

    def release(self) -> None:
        """Release every GL object this renderer made, its layers' textures included (the
        programs stay cached)."""
        # moderngl remembers the last framebuffer used and rebinds it whenever it makes a
        # new one; if that is one of ours, deleted below, the next ctx.framebuffer() raises
        # GL_INVALID_OPERATION. Park the binding on the default framebuffer first.
        self.ctx.detect_framebuffer(0).use()
        shared = set() if self._own_envs else {id(e) for e in (self._shared_envs or {}).values()}
        for env in {id(lay.env): lay.env for lay in self.layers}.values():
            if id(env) not in shared:
                env.release()
        self.layers = []
        if self.cubes is not None and self._own_cubes:
            self.cubes.release()
        self.cubes = None
        for obj in reversed([*self._objs, *self._shade_objs]):
            obj.release()
        self._objs.clear()
        self._shade_objs = []

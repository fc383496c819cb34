"""The frame pass: one mesh, its highlight layers and the targets a job asked for.

`FrameRenderer` uploads the mesh and textures once per job, compiles the one shader
variant the job needs (no AOV target that was not asked for, no cube pass in direct mode,
no pseudo-normal attribute for a layer with gamma = 0, no capsule, footprint-shape or
lookup-AOV code unless a layer uses it), and per frame: updates the cube maps whose
layer moved, draws, resolves (anti-aliasing, PNG encoding) and reads back into
caller-owned, preallocated numpy arrays.

Per-layer lookup AOVs (`<layer>.u`, `<layer>.v`, `<layer>.mask`, float) are packed four
to a float RGBA target (`lookup0`, `lookup1`, ...); `FrameArrays.exr` holds a view of
each in its own name.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import moderngl
import numpy as np

from ..cubesize import needs_mipmaps
from ..errors import SpecError
from ..method.frame import Camera, Cel
from ..method.keys import Placement, placement_of
from ..method.proxies import CapsuleProxy, Proxy, as_proxy, gl_capsule, gl_offsets
from . import culling, textures
from .context import finisher
from .envmap import CubeBuilder, LayerEnv
from .programs import Programs

COLOR_AOVS = ("diffuse", "highlight")
DATA_AOVS = ("N", "Nb", "Z")
AOV_COMPONENTS = {"beauty": 4, "diffuse": 4, "highlight": 4, "N": 4, "Nb": 4, "Z": 1}
LAYER_AOVS = ("u", "v", "mask")  # `<layer>.u` ...: the lat-long lookup of R and the mask
_LOOKUP_COMPONENT = {"u": "x", "v": "y", "mask": "z"}  # in the shader's lk[i]


def is_data(name: str) -> bool:
    """A data target or AOV (float, one sample per pixel, never averaged)."""
    return name in DATA_AOVS or name.startswith("lookup") or "." in name


@dataclass
class GpuLayer:
    """A highlight layer's per-job data as the GPU pass needs it."""

    env: LayerEnv
    center: np.ndarray | Proxy  # the pseudo-normal proxy, or O (3,) float64 for a sphere
    gamma: float
    intensity: float
    lookup: str  # "reflect" | "normal"
    space: str  # "view" | "world"
    face_mask: np.ndarray | None = None  # (m,) bool
    mask_image: np.ndarray | None = None  # (H, W, 1) float32, sampled with mesh UVs
    shaped: bool = False  # its keys rotate or fade the footprint (FOOTPRINT_SHAPE)
    name: str = "highlight"  # names its lookup AOVs (`<name>.u` ...)

    @property
    def pseudo(self) -> Proxy:
        return as_proxy(self.center)


@dataclass
class Targets:
    """What a frame produces: resolution, anti-aliasing, AOVs, PNG bit depth (or None)."""

    width: int
    height: int
    aa: str = "none"  # "none" | "msaa" | "ssaa"
    samples: int = 1
    aovs: tuple[str, ...] = ()
    exr: bool = True
    png_bits: int | None = 8


@dataclass
class Timings:
    env_ms: float = 0.0
    draw_ms: float = 0.0
    readback_ms: float = 0.0
    cube_rebuilds: int = 0
    culled: bool = False  # back faces were culled (a closed mesh seen from outside)


@dataclass
class FrameArrays:
    """Preallocated readback arrays for one frame (row 0 = image top)."""

    exr: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (H, W, C)
    png: np.ndarray | None = None


class FrameRenderer:
    """Renders frames of one mesh with fixed layers and targets on a warm context."""

    cube_choice: dict | None = None  # how an automatic face size was chosen (runner sets it)
    cull_closed = True  # cull back faces of a closed mesh seen from outside

    def __init__(
        self,
        ctx: moderngl.Context,
        programs: Programs,
        mesh,
        origin: np.ndarray,
        radius: float,
        layers: list[GpuLayer],
        cel: Cel,
        base: str,
        base_color,
        env_mode: str,
        face_size: int,
        targets: Targets,
        projection: str,
        mipmaps: bool | None = None,
    ):
        self.ctx, self.programs = ctx, programs
        self.layers, self.cel, self.targets = layers, cel, targets
        self.env_mode = env_mode
        self.origin = np.asarray(origin, dtype=np.float64)
        self.radius = float(radius)
        self.closed = mesh.closed
        self.base_color = tuple(float(c) for c in base_color)
        self._objs: list = []
        self.cubes = None
        self._finish = finisher(ctx)
        try:
            self._make_program(mesh, base, projection)
            self._upload_mesh(mesh, radius)
            self._make_targets()
            if env_mode == "cube" and layers:
                if mipmaps is None:
                    mipmaps = needs_mipmaps(face_size, min(self.shade_size))
                self.cubes = CubeBuilder(
                    ctx, programs, face_size, len(layers), mipmaps, self.shaped
                )
        except BaseException:
            self._release_own()  # the layers' textures stay the caller's to release
            raise
        self.timings = Timings()

    # ------------------------------------------------------------ set-up

    def _make_program(self, mesh, base, projection):
        L = self.layers
        self.pslot, n_pseudo = [], 0
        for lay in L:
            if lay.gamma > 0.0:
                self.pslot.append(n_pseudo)
                n_pseudo += 1
            else:
                self.pslot.append(-1)
        self.aov_index = {}
        t = self.targets
        for name in ("diffuse", "highlight", "N", "Nb", "Z"):
            if t.exr and name in t.aovs:
                self.aov_index[name] = 1 + len(self.aov_index)
        self.exr_names = ["beauty", *self.aov_index]
        lookups = self._lookup_targets()
        self.target_names = ["beauty", *self.aov_index]
        self.shaped = any(x.shaped for x in L)
        capsule = [isinstance(x.pseudo, CapsuleProxy) and x.gamma > 0.0 for x in L]
        # Without anti-aliasing the frame pass encodes the PNG itself (no resolve pass).
        self.png_in_shade = t.aa == "none" and bool(t.png_bits)
        self.base = base
        d: dict[str, object] = {
            "NUM_LAYERS": len(L),
            "NUM_PSEUDO": n_pseudo,
            "NUM_TARGETS": len(self.target_names) + self.png_in_shade,
            "TARGET_PNG": len(self.target_names) if self.png_in_shade else None,
            "ENV_CUBE": self.env_mode == "cube",
            "ENV_DIRECT": self.env_mode == "direct",
            "PERSPECTIVE": projection == "perspective",
            "BASE_TEXTURE": base == "texture",
            "BASE_VERTEX": base == "vertex",
            "MASK_FACES": any(x.face_mask is not None for x in L),
            "MASK_TEXTURE": any(x.mask_image is not None for x in L),
            "PROXY_CAPSULE": any(capsule),
            "FOOTPRINT_SHAPE": self.shaped and self.env_mode == "direct",
            "LOOKUP_AOVS": bool(lookups),
        }
        if L:
            b = lambda xs: "bool[](" + ",".join("true" if x else "false" for x in xs) + ")"
            d["LAYER_REFLECT"] = b([x.lookup == "reflect" for x in L])
            d["LAYER_WORLD"] = b([x.space == "world" for x in L])
            d["LAYER_PSLOT"] = "int[](" + ",".join(str(s) for s in self.pslot) + ")"
            if any(capsule):
                d["LAYER_CAPSULE"] = b(capsule)
        for name, idx in self.aov_index.items():
            if name.startswith("lookup"):
                k = name.removeprefix("lookup")
                d["TARGET_LOOKUP_" + k] = idx
                d["LOOKUP_" + k] = lookups[name]
            else:
                d["TARGET_" + name.upper()] = idx
        limit = int(self.ctx.info["GL_MAX_DRAW_BUFFERS"])
        if d["NUM_TARGETS"] > limit:
            raise SpecError(
                "outputs.exr.aovs",
                f"{d['NUM_TARGETS']} render targets needed (beauty, AOVs, layer AOVs packed "
                f"four to a target{', PNG' if self.png_in_shade else ''}), but this GPU "
                f"draws to at most {limit}: ask for fewer AOVs",
            )
        self.defines = d
        self.prog = self.programs.get("shade.vert", "shade.frag", d)

    def _lookup_targets(self) -> dict[str, str]:
        """Pack the layer AOVs asked for (in layer order, then u, v, mask) four to a target:
        adds `lookupK` targets to aov_index and their names to exr_names; returns each
        target's GLSL vec4 of lk[] components. self.lookup_slots: AOV -> (target, channel)."""
        t, L = self.targets, self.layers
        want = [
            (f"{lay.name}.{w}", i, w)
            for i, lay in enumerate(L)
            for w in LAYER_AOVS
            if t.exr and f"{lay.name}.{w}" in t.aovs
        ]
        self.lookup_slots: dict[str, tuple[str, int]] = {}
        out = {}
        for k in range(0, len(want), 4):
            tname = f"lookup{k // 4}"
            self.aov_index[tname] = 1 + len(self.aov_index)
            parts = [f"lk[{i}].{_LOOKUP_COMPONENT[w]}" for _, i, w in want[k : k + 4]]
            out[tname] = "vec4(" + ",".join(parts + ["0.0"] * (4 - len(parts))) + ")"
            for c, (n, _, _) in enumerate(want[k : k + 4]):
                self.lookup_slots[n] = (tname, c)
                self.exr_names.append(n)
        return out

    def _buffer(self, data: np.ndarray) -> moderngl.Buffer:
        buf = self.ctx.buffer(np.ascontiguousarray(data).tobytes())
        self._objs.append(buf)
        return buf

    def _texture(self, tex):
        self._objs.append(tex)
        return tex

    def _upload_mesh(self, mesh, radius):
        ctx, L = self.ctx, self.layers
        pos = (np.asarray(mesh.positions, dtype=np.float64) - self.origin).astype(np.float32)
        content = [
            (self._buffer(pos), "3f", "in_pos"),
            (self._buffer(mesh.normals.astype(np.float32)), "3f", "in_normal"),
        ]
        if self.base == "texture" or any(x.mask_image is not None for x in L):
            content.append((self._buffer(mesh.uvs.astype(np.float32)), "2f", "in_uv"))
        if self.base == "vertex":
            content.append((self._buffer(mesh.colors.astype(np.float32)), "4f", "in_color"))
        for i, lay in enumerate(L):
            if self.pslot[i] >= 0:
                po = gl_offsets(lay.pseudo, mesh.positions, radius)
                content.append((self._buffer(po), "3f", f"in_po{self.pslot[i]}"))
        faces = np.asarray(mesh.faces, dtype=np.uint32)
        self.n_faces = len(faces)
        # Face masks: faces are sorted by which layers they carry and drawn in one call per
        # class with the class's bits as a uniform (no per-fragment mask lookup).
        self.draws = [(0, self.n_faces, 0)]
        if self.defines["MASK_FACES"]:
            bits = np.zeros(self.n_faces, dtype=np.int64)
            for i, lay in enumerate(L):
                m = lay.face_mask if lay.face_mask is not None else np.ones(self.n_faces, bool)
                bits |= m.astype(np.int64) << i
            order = np.argsort(bits, kind="stable")
            faces, bits = faces[order], bits[order]
            starts = np.flatnonzero(np.diff(bits, prepend=-1))
            ends = np.append(starts[1:], self.n_faces)
            self.draws = [(int(a), int(b - a), int(bits[a])) for a, b in zip(starts, ends)]
        ibo = self._buffer(faces)
        self.vao = ctx.vertex_array(self.prog, content, ibo, index_element_size=4, skip_errors=True)
        self._objs.append(self.vao)

        self.units: dict[str, int] = {}
        unit = 0
        if self.base == "texture":
            straight = mesh.base_texture.copy()
            a = straight[..., 3:4]
            straight[..., :3] = np.where(a > 0, straight[..., :3] / np.where(a > 0, a, 1), 0)
            self.base_tex = self._texture(textures.upload(ctx, straight[..., :3]))
            self.base_tex.repeat_x = self.base_tex.repeat_y = True
            self.units["u_base_tex"] = unit
            unit += 1
        self.layer_units = unit
        if self.defines["MASK_TEXTURE"]:
            self.mask_texs = []
            for lay in L:
                img = (
                    lay.mask_image if lay.mask_image is not None else np.ones((1, 1, 1), np.float32)
                )
                tex = self._texture(textures.upload(ctx, img))
                tex.repeat_x = tex.repeat_y = True
                self.mask_texs.append(tex)

    def _make_targets(self):
        ctx, t = self.ctx, self.targets
        k = t.samples if t.aa == "ssaa" else 1
        ms = t.samples if t.aa == "msaa" else 0
        self.shade_size = (t.width * k, t.height * k)
        fmt = lambda n: "f4" if is_data(n) or (n == "beauty" and self._beauty_f4) else "f2"
        comps = lambda n: AOV_COMPONENTS.get(n, 4)  # lookupK: four packed channels
        self.shade_texs = [
            self._texture(ctx.texture(self.shade_size, comps(n), samples=ms, dtype=fmt(n)))
            for n in self.target_names
        ]
        png_dtype = "f1" if t.png_bits == 8 else "f4"
        attachments = list(self.shade_texs)
        if self.png_in_shade:
            self.png_tex = self._texture(ctx.texture(self.shade_size, 4, dtype=png_dtype))
            attachments.append(self.png_tex)
        depth = self._texture(ctx.depth_renderbuffer(self.shade_size, samples=ms))
        self.shade_fbo = ctx.framebuffer(attachments, depth)
        self._objs.append(self.shade_fbo)
        aa = t.aa != "none"
        self.read_fbo = self.png_fbo = self.shade_fbo
        self.png_attachment = len(self.target_names)
        self.resolve = None
        if aa:
            outs = []
            if aa and t.exr:
                self.res_texs = [
                    self._texture(ctx.texture((t.width, t.height), comps(n), dtype=fmt(n)))
                    for n in self.target_names
                ]
                outs += self.res_texs
            if t.png_bits:
                self.png_tex = self._texture(ctx.texture((t.width, t.height), 4, dtype=png_dtype))
                outs.append(self.png_tex)
            d = {
                "NUM_SRC": len(self.target_names),
                "SRC_IS_DATA": "bool[]("
                + ",".join("true" if is_data(n) else "false" for n in self.target_names)
                + ")",
                "MSAA": ms if ms else None,
                "SSAA": k if k > 1 else None,
                "RESOLVE_TARGETS": bool(aa and t.exr),
                "PNG_OUT": bool(t.png_bits),
                "PNG_LOCATION": len(self.target_names) if (aa and t.exr) else 0,
            }
            self.resolve = self.programs.get("fullscreen.vert", "resolve.frag", d)
            self.resolve_vao = ctx.vertex_array(self.resolve, [])
            self._objs.append(self.resolve_vao)
            self.resolve_fbo = ctx.framebuffer(outs)
            self._objs.append(self.resolve_fbo)
            self.png_fbo = self.resolve_fbo
            self.png_attachment = len(self.target_names) if t.exr else 0
            if t.exr:
                self.read_fbo = self.resolve_fbo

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
            for n in self.target_names:
                dt = np.float32 if is_data(n) or (n == "beauty" and self._beauty_f4) else np.float16
                out.exr[n] = np.empty((t.height, t.width, AOV_COMPONENTS.get(n, 4)), dtype=dt)
            for n, (tname, c) in self.lookup_slots.items():
                out.exr[n] = out.exr[tname][..., c : c + 1]  # a view: filled by the readback
        if t.png_bits:
            out.png = np.empty(
                (t.height, t.width, 4), dtype=np.uint8 if t.png_bits == 8 else np.float32
            )
        return out

    # ------------------------------------------------------------ per frame

    def _set(self, name, value):
        if name in self.prog:
            u = self.prog[name]
            if isinstance(value, np.ndarray):
                # The compiler may drop trailing array elements no code reads.
                flat = value.reshape(len(value), -1)[: u.array_length]
                u.write(flat.astype(np.int32 if value.dtype.kind in "iu" else np.float32).tobytes())
            else:
                u.value = value

    def render(
        self,
        camera: Camera,
        light_world: np.ndarray,
        positions: list[Placement | tuple[float, float]],
        out: FrameArrays,
    ) -> Timings:
        """Draw one frame into `out`. positions: each layer's Placement (or plain (u, v))
        this frame."""
        ctx, L = self.ctx, self.layers
        places = [placement_of(p) for p in positions]
        for i, pl in enumerate(places):
            if pl.turned and not L[i].shaped:
                raise ValueError(
                    f"layer {i} was built without a shaped footprint (GpuLayer.shaped)"
                )
        tm = Timings()
        t0 = time.perf_counter()
        if self.cubes is not None:
            for i, lay in enumerate(L):
                if self.cubes.update(i, lay.env, places[i]):
                    tm.cube_rebuilds += 1
        t1 = time.perf_counter()
        tm.env_ms = (t1 - t0) * 1e3

        view = camera.view_matrix(self.origin)
        proj = camera.projection_matrix(flip_y=True)
        rot = camera.rot
        f4 = lambda m: tuple(np.asarray(m, dtype=np.float64).T.reshape(-1))  # column-major
        self._set("u_modelview", f4(view))
        self._set("u_proj", f4(proj))
        self._set("u_view_rot", f4(rot.T))
        self._set("u_cam_rot", f4(rot))
        self._set("u_light", tuple(rot.T @ np.asarray(light_world, dtype=np.float64)))
        c = self.cel
        self._set("u_threshold", c.threshold)
        self._set("u_softness", c.softness)
        self._set("u_lit", tuple(c.lit))
        self._set("u_shade", tuple(c.shade))
        self._set("u_base_color", self.base_color)
        for name, unit in self.units.items():
            self._set(name, unit)
        if self.base == "texture":
            self.base_tex.use(self.units["u_base_tex"])
        if L:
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
                for i in range(len(L)):
                    self.cubes.cubes[i].use(u + i)
                self._set("u_cube", np.arange(u, u + len(L), dtype=np.int32))
                u += len(L)
            else:
                for i, lay in enumerate(L):
                    lay.env.hl_tex.use(u + 2 * i)
                    lay.env.bg_tex.use(u + 2 * i + 1)
                self._set("u_hl", np.arange(u, u + 2 * len(L), 2, dtype=np.int32))
                self._set("u_bg", np.arange(u + 1, u + 2 * len(L), 2, dtype=np.int32))
                self._set(
                    "u_rect",
                    np.array([lay.env.rect(places[i]) for i, lay in enumerate(L)], np.float32),
                )
                if self.defines["FOOTPRINT_SHAPE"]:
                    self._set("u_shape", np.array([LayerEnv.shape(p) for p in places], np.float32))
                self._set("u_pad", np.array([lay.env.pad for lay in L], np.float32))
                self._set("u_bg_scale", np.array([lay.env.bg_scale for lay in L], np.float32))
                u += 2 * len(L)
            if self.defines["MASK_TEXTURE"]:
                for i, tex in enumerate(self.mask_texs):
                    tex.use(u + i)
                self._set("u_mask_tex", np.arange(u, u + len(L), dtype=np.int32))

        self.shade_fbo.use()
        ctx.viewport = (0, 0, *self.shade_size)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        self.shade_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        tm.culled = (
            self.cull_closed and self.closed and culling.outside(view, self.radius, camera.near)
        )
        if tm.culled:
            ctx.front_face = "cw"  # the y-flipped projection winds outward faces clockwise
            ctx.enable(moderngl.CULL_FACE)
        for first, count, bits in self.draws:
            if self.defines["MASK_FACES"]:
                self.prog["u_mask_bits"].value = bits
            self.vao.render(moderngl.TRIANGLES, vertices=3 * count, first=3 * first)
        if tm.culled:
            ctx.disable(moderngl.CULL_FACE)
            ctx.front_face = "ccw"
        if self.resolve is not None:
            for j, tex in enumerate(self.shade_texs):
                tex.use(j)
            if "u_src" in self.resolve:
                u = self.resolve["u_src"]  # trailing samplers no code reads are dropped
                u.write(np.arange(u.array_length, dtype=np.int32).tobytes())
            self.resolve_fbo.use()
            ctx.viewport = (0, 0, self.targets.width, self.targets.height)
            ctx.disable(moderngl.DEPTH_TEST)
            self.resolve_vao.render(moderngl.TRIANGLES, vertices=3)
        self._finish()  # waits without the GIL: the writer thread runs meanwhile
        t2 = time.perf_counter()
        tm.draw_ms = (t2 - t1) * 1e3

        if out.exr:
            for j, name in enumerate(self.target_names):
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
        tm.readback_ms = (time.perf_counter() - t2) * 1e3
        self.timings = tm
        return tm

    def release(self):
        """Release every GL object this renderer made (the programs stay cached)."""
        # moderngl remembers the last framebuffer used and rebinds it whenever it makes a
        # new one; if that is one of ours, deleted below, the next ctx.framebuffer() raises
        # GL_INVALID_OPERATION. Park the binding on the default framebuffer first.
        for lay in self.layers:
            lay.env.release()
        self._release_own()

    def _release_own(self):
        self.ctx.detect_framebuffer(0).use()
        if self.cubes is not None:
            self.cubes.release()
            self.cubes = None
        for obj in reversed(self._objs):
            obj.release()
        self._objs.clear()

"""The frame pass: one mesh, its highlight layers and the targets a job asked for.

`FrameRenderer` uploads the mesh and textures once per job, compiles the one shader
variant the job needs (no AOV target that was not asked for, no cube pass in direct mode,
no pseudo-normal attribute for a layer with gamma = 0, no alpha test, blending, MToon
ramp or outline pass that no material uses, no capsule, footprint-shape or lookup-AOV
code unless a layer uses it), and per frame: updates the cube maps whose layer moved,
draws, resolves (anti-aliasing, PNG encoding) and reads back into caller-owned,
preallocated numpy arrays.

Draws, per frame, in the order glTF viewers and UniVRM use:

1. the OPAQUE and MASK materials (one draw per material and face-mask class; MASK cuts
   in the shader), back faces culled for single-sided materials (glTF `doubleSided`
   false) and, for a closed mesh seen from outside, for opaque ones too (gl/culling.py);
2. the outlines: MToon's inverted hull (shaders/outline.*), front faces culled;
3. the BLEND materials, blended premultiplied over the rest: by render order
   (io/materials.py: transparentWithZWrite first, then the render queue), then each part
   back to front by the view depth of its bounding-box centre (as Unity and three.js sort
   transparent objects); depth written only for transparentWithZWrite.

Each material's parameters are uniforms set per draw (shaders/cel.glsl); its textures are
its own (straight alpha, the sampler's wrap and filters), sampled with the file's UVs.

Per-layer lookup AOVs (`<layer>.u`, `<layer>.v`, `<layer>.mask`, float) are packed four
to a float RGBA target (`lookup0`, `lookup1`, ...); `FrameArrays.exr` holds a view of
each in its own name.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import moderngl
import numpy as np

from ..errors import SpecError
from ..method.frame import Camera, Cel
from ..method.keys import Placement, placement_of
from ..method.material import MaterialShade, Texture
from ..method.proxies import CapsuleProxy, Proxy, as_proxy, gl_capsule, gl_offsets
from ..quality.choose import needs_mipmaps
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


def legacy_shading(mesh, cel: Cel, base: str, base_color) -> list[MaterialShade]:
    """The shading of a mesh drawn with one job-wide cel and base source, as the frame
    pass did before materials: `base_color` multiplies every base source; "texture"
    samples the material's texture or, for a MeshData made by hand, the atlas."""
    mats, _ = mesh.material_table()
    out = []
    for m in mats:
        tex = None
        if base == "texture":
            if m.base_texture is not None and mesh.uv0 is not None:
                t = mesh.textures[m.base_texture]
                tex = Texture(t.pixels, t.wrap, t.nearest)
            elif mesh.base_texture is not None:
                a = mesh.base_texture[..., 3:4]
                straight = mesh.base_texture.copy()
                straight[..., :3] = np.where(a > 0, straight[..., :3] / np.where(a > 0, a, 1), 0)
                straight[..., 3] = 1.0
                tex = Texture(straight)
        out.append(
            MaterialShade(
                cel=cel,
                factor=(*[float(c) for c in base_color], 1.0),
                use_texture=tex is not None,
                use_vertex=base == "vertex",
                texture=tex,
            )
        )
    return out


@dataclass
class _Draw:
    """A run of faces drawn in one call: first face, count, material, face-mask bits,
    blend object (part) index or -1."""

    first: int
    count: int
    material: int
    bits: int
    obj: int = -1


class FrameRenderer:
    """Renders frames of one mesh with fixed layers and targets on a warm context."""

    settings = None  # how the runner resolved env mode, face size and AA (runner.Settings)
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
        shading: list[MaterialShade] | None = None,
    ):
        self.ctx, self.programs = ctx, programs
        self.layers, self.cel, self.targets = layers, cel, targets
        self.shading = (
            shading if shading is not None else legacy_shading(mesh, cel, base, base_color)
        )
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
        sh = self.shading
        self.has_blend = any(m.alpha_mode == "BLEND" for m in sh)
        # Without anti-aliasing (and blending) the frame pass encodes the PNG itself.
        self.png_in_shade = t.aa == "none" and bool(t.png_bits) and not self.has_blend
        self.base = base
        mat_tex = any(
            m.texture is not None and (m.use_texture or m.alpha_mode != "OPAQUE") for m in sh
        )
        d: dict[str, object] = {
            "NUM_LAYERS": len(L),
            "NUM_PSEUDO": n_pseudo,
            "NUM_TARGETS": len(self.target_names) + self.png_in_shade,
            "TARGET_PNG": len(self.target_names) if self.png_in_shade else None,
            "ENV_CUBE": self.env_mode == "cube",
            "ENV_DIRECT": self.env_mode == "direct",
            "PERSPECTIVE": projection == "perspective",
            "MAT_TEXTURE": mat_tex,
            "BASE_VERTEX": any(m.use_vertex for m in sh) and mesh.colors is not None,
            "CEL_LINEAR": any(m.cel.ramp == "linear" for m in sh),
            "SHADE_TEXTURE": any(
                m.shade_from == "texture" and m.shade_texture is not None for m in sh
            ),
            "ALPHA_MASK": any(m.alpha_mode == "MASK" for m in sh),
            "ALPHA_BLEND": self.has_blend,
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
        self.outline_prog = None
        if any(m.outline is not None for m in sh):
            od = {
                k: v
                for k, v in d.items()
                if k.startswith("TARGET_")
                or k
                in (
                    "NUM_TARGETS",
                    "MAT_TEXTURE",
                    "BASE_VERTEX",
                    "CEL_LINEAR",
                    "SHADE_TEXTURE",
                    "ALPHA_MASK",
                )
            }
            self.outline_prog = self.programs.get("outline.vert", "outline.frag", od)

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
        ctx, L, d = self.ctx, self.layers, self.defines
        pos = (np.asarray(mesh.positions, dtype=np.float64) - self.origin).astype(np.float32)
        common = [
            (self._buffer(pos), "3f", "in_pos"),
            (self._buffer(mesh.normals.astype(np.float32)), "3f", "in_normal"),
        ]
        if d["MAT_TEXTURE"] or d["MASK_TEXTURE"]:
            uv = mesh.uv0 if mesh.uv0 is not None else mesh.uvs
            common.append((self._buffer(uv.astype(np.float32)), "2f", "in_uv"))
        if d["BASE_VERTEX"]:
            common.append((self._buffer(mesh.colors.astype(np.float32)), "4f", "in_color"))
        content = list(common)
        for i, lay in enumerate(L):
            if self.pslot[i] >= 0:
                po = gl_offsets(lay.pseudo, mesh.positions, radius)
                content.append((self._buffer(po), "3f", f"in_po{self.pslot[i]}"))
        faces = np.asarray(mesh.faces, dtype=np.uint32)
        self.n_faces = len(faces)
        faces = self._sort_draws(mesh, faces)
        ibo = self._buffer(faces)
        self.vao = ctx.vertex_array(self.prog, content, ibo, index_element_size=4, skip_errors=True)
        self._objs.append(self.vao)
        if self.outline_prog is not None:
            self.outline_vao = ctx.vertex_array(
                self.outline_prog, common, ibo, index_element_size=4, skip_errors=True
            )
            self._objs.append(self.outline_vao)

        # Material textures (straight alpha, their sampler's wrap and filter), a white
        # texel where a material has none: units 0 (base) and 1 (shade).
        self.units: dict[str, int] = {}
        unit = 0
        self._mat_tex: dict[int, moderngl.Texture] = {}
        if d["MAT_TEXTURE"]:
            self.units["u_base_tex"] = unit
            unit += 1
        if d["SHADE_TEXTURE"]:
            self.units["u_shade_tex"] = unit
            unit += 1
        self.white = self._texture(textures.constant(ctx, (1.0, 1.0, 1.0, 1.0))) if unit else None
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

    def _sort_draws(self, mesh, faces: np.ndarray) -> np.ndarray:
        """Sort the faces into draws (see the module docstring); returns the sorted faces.

        Opaque and alpha-cut faces first, by material, then by face-mask class (the class's
        bits are a uniform: no per-fragment mask lookup); then the blended ones by render
        order, part and mask class. Each blended part is one back-to-front sort unit."""
        L, sh = self.layers, self.shading
        n = self.n_faces
        _, face_mat = mesh.material_table()
        face_mat = np.asarray(face_mat, dtype=np.int64)
        bits = np.zeros(n, dtype=np.int64)
        if self.defines["MASK_FACES"]:
            for i, lay in enumerate(L):
                m = lay.face_mask if lay.face_mask is not None else np.ones(n, bool)
                bits |= m.astype(np.int64) << i
        blend_m = np.array([m.alpha_mode == "BLEND" for m in sh], bool)[face_mat]
        order_m = np.array([m.render_order for m in sh], np.int64)
        part = np.full(n, -1, np.int64)
        for j, idx in enumerate(mesh.groups.values()):
            part[idx] = j
        obj_key = np.where(blend_m, part, -1)
        keys = (bits, face_mat, obj_key, np.where(blend_m, order_m[face_mat], 0), blend_m)
        order = np.lexsort(keys)
        faces = faces[order]
        cols = np.stack([blend_m[order], face_mat[order], obj_key[order], bits[order]], 1)
        starts = np.flatnonzero(np.any(np.diff(cols, axis=0, prepend=-2) != 0, axis=1))
        ends = np.append(starts[1:], n)
        self.draws: list[_Draw] = []
        self.blend_objs: list[tuple[int, np.ndarray, list[_Draw]]] = []
        objs: dict[tuple, tuple] = {}
        pos = np.asarray(mesh.positions, dtype=np.float64) - self.origin
        for a, b in zip(starts, ends):
            dr = _Draw(int(a), int(b - a), int(cols[a, 1]), int(cols[a, 3]))
            if not cols[a, 0]:
                self.draws.append(dr)
                continue
            key = (int(order_m[dr.material]), int(cols[a, 2]), dr.material)
            if key not in objs:
                objs[key] = (key[0], [], [])
            objs[key][1].append(faces[a:b])
            objs[key][2].append(dr)
        for rorder, fl, drs in objs.values():
            v = pos[np.unique(np.concatenate(fl))]
            centre = (v.min(axis=0) + v.max(axis=0)) / 2.0
            self.blend_objs.append((rorder, centre, drs))
        # outlines: each outlined opaque material's faces (contiguous: sorted by material)
        self.outline_draws: list[_Draw] = []
        for mi, m in enumerate(sh):
            if m.outline is None or m.alpha_mode == "BLEND":
                continue
            runs = [dr for dr in self.draws if dr.material == mi]
            if runs:
                first = min(r.first for r in runs)
                self.outline_draws.append(_Draw(first, sum(r.count for r in runs), mi, 0))
        return faces

    def _texture_for(self, tex: Texture | None) -> moderngl.Texture:
        """The GL texture of a material texture (uploaded once), or the white texel."""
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
        put("u_shade_mode", {"base": 0, "flat": 1, "texture": 2}[m.shade_from])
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
        if aa or (t.png_bits and not self.png_in_shade):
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
            self.png_attachment = len(self.target_names) if (aa and t.exr) else 0
            if aa and t.exr:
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
        for name, unit in self.units.items():
            self._set(name, unit)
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
        self._draw_surfaces(self.draws, tm.culled)
        if self.outline_draws:
            self._draw_outlines(camera, view, proj, rot, light_world)
        if self.blend_objs:
            # back to front within each render order: the farthest (most negative z) first
            depth = lambda o: float((view[:3, :3] @ o[1] + view[:3, 3])[2])
            objs = sorted(self.blend_objs, key=lambda o: (o[0], depth(o)))
            ctx.enable(moderngl.BLEND)
            ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
            self._draw_surfaces([dr for o in objs for dr in o[2]], False, blend=True)
            ctx.disable(moderngl.BLEND)
            self.shade_fbo.depth_mask = True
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

    def _draw_surfaces(self, draws: list[_Draw], culled: bool, blend: bool = False):
        """The frame pass's draws: each with its material's uniforms and culling; blended
        ones write depth only for transparentWithZWrite."""
        cur = None
        mask_faces = self.defines["MASK_FACES"]
        for dr in draws:
            m = self.shading[dr.material]
            if dr.material != cur:
                self._use_material(self.prog, dr.material)
                self._cull(back=not m.double_sided or (culled and m.alpha_mode == "OPAQUE"))
                if blend:
                    self.shade_fbo.depth_mask = bool(m.z_write)
                cur = dr.material
            if mask_faces:
                self.prog["u_mask_bits"].value = dr.bits
            self.vao.render(moderngl.TRIANGLES, vertices=3 * dr.count, first=3 * dr.first)

    def _draw_outlines(self, camera: Camera, view, proj, rot, light_world):
        """MToon's inverted hulls (shaders/outline.*), front faces culled."""
        op = self.outline_prog
        f4 = lambda m: tuple(np.asarray(m, dtype=np.float64).T.reshape(-1))

        def put(name, value):
            if name in op:
                op[name].value = value

        put("u_modelview", f4(view))
        put("u_proj", f4(proj))
        put("u_view_rot", f4(rot.T))
        put("u_light", tuple(rot.T @ np.asarray(light_world, dtype=np.float64)))
        put("u_aspect_hw", camera.height / camera.width)
        for name, unit in self.units.items():
            put(name, unit)
        self._cull(back=False, front=True)
        for dr in self.outline_draws:
            ol = self.shading[dr.material].outline
            self._use_material(op, dr.material)
            put("u_ol_mode", {"world": 0, "1.0": 1, "0.x": 2}[ol.rule])
            put("u_ol_width", float(ol.width))
            put("u_ol_max_dist", float(min(ol.max_distance, 1e30)))
            put("u_ol_color", tuple(float(c) for c in ol.color))
            put("u_ol_mix", float(ol.lighting_mix))
            self.outline_vao.render(moderngl.TRIANGLES, vertices=3 * dr.count, first=3 * dr.first)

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

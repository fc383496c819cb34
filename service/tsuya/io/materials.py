"""Materials per primitive: what the frame pass needs to draw a part as its author sees it.

A `Material` holds the glTF 2.0 core material terms that change the picture in Tsuya:
the base colour factor and texture, `alphaMode` (OPAQUE, MASK with `alphaCutoff`, BLEND),
`doubleSided`, plus `KHR_materials_unlit` and the MToon parameters (io/mtoon.py).
`KHR_texture_transform` on the base colour texture is applied to the part's UVs when the
mesh loads (an affine map of the UVs is exact per vertex), and recorded here.

Textures are decoded once per glTF texture (image + sampler) into `TextureData`:
(H, W, 4) float32, linear (the sRGB transfer function removed, as glTF says for base
colour and MToon's shade texture), straight alpha, row 0 = the top of the image, with the
sampler's wrap modes and filters.

Meshes that are not glTF (OBJ, PLY, ...) get one material per part from what trimesh
reads (the MTL colour or texture), two-sided as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MeshError
from . import mtoon as mtoon_io
from .color import decode_lut
from .gltf import GltfDocument

ALPHA_MODES = ("OPAQUE", "MASK", "BLEND")
_WRAP: dict[object, str] = {10497: "repeat", 33071: "clamp", 33648: "mirror"}
_NEAREST_MAG = 9728
_MIPMAP_MIN = (9984, 9985, 9986, 9987)
_NO_MIPMAP_MIN = (9728, 9729)
_SRGB = decode_lut(256)


@dataclass(frozen=True)
class TextureData:
    """A decoded texture: pixels (H, W, 4) float32 linear straight alpha, row 0 = top;
    wrap (s, t) in "repeat" | "clamp" | "mirror"; nearest: magnify with NEAREST;
    mipmaps: the sampler minifies through mipmaps; name: the image's name."""

    pixels: np.ndarray
    wrap: tuple[str, str] = ("repeat", "repeat")
    nearest: bool = False
    mipmaps: bool = True
    name: str = ""


@dataclass
class Material:
    """One material as drawn. base_factor: (4,) linear RGBA; base_texture: index into
    MeshData.textures or None; texture_transform: the KHR_texture_transform applied to the
    UVs at load ({offset, rotation, scale}) or None; z_write: BLEND writes depth
    (MToon transparentWithZWrite); render_order: BLEND materials draw in ascending order
    (then back to front); source: "gltf", "vrm0" (VRM 0.x materialProperties) or "file"."""

    name: str
    alpha_mode: str = "OPAQUE"
    alpha_cutoff: float = 0.5
    double_sided: bool = True
    unlit: bool = False
    base_factor: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    base_texture: int | None = None
    texture_transform: dict | None = None
    mtoon: mtoon_io.MToon | None = None
    z_write: bool = False
    render_order: int = 0
    source: str = "file"

    def summary(self, textures: list[TextureData]) -> dict:
        """JSON-ready description (tsuya inspect, the manifest)."""
        tex = lambda i: None if i is None else (textures[i].name or f"texture {i}")
        out = {
            "name": self.name,
            "alpha_mode": self.alpha_mode,
            "double_sided": self.double_sided,
            "unlit": self.unlit,
            "base_color": [round(float(c), 6) for c in self.base_factor],
            "base_texture": tex(self.base_texture),
        }
        if self.alpha_mode == "MASK":
            out["alpha_cutoff"] = self.alpha_cutoff
        if self.texture_transform:
            out["texture_transform"] = self.texture_transform
        if self.mtoon is not None:
            m = self.mtoon
            out["mtoon"] = {
                "version": m.version,
                "shade_color": [round(c, 6) for c in m.shade_color],
                "shade_texture": tex(m.shade_texture),
                "ramp": [round(r, 6) for r in m.ramp],
                "outline": None
                if m.outline_mode == "none" or m.outline_width <= 0
                else {
                    "mode": m.outline_mode,
                    "width": m.outline_width,
                    "color": [round(c, 6) for c in m.outline_color],
                    "lighting_mix": m.outline_lighting_mix,
                },
            }
        return out


def pil_to_linear(image) -> np.ndarray:
    """PIL image (sRGB) -> (H, W, 4) float32 linear, straight alpha, row 0 = top."""
    if image.mode not in ("RGBA", "RGB", "L", "LA", "P", "PA"):
        image = image.convert("RGB")  # 16-bit / float modes: through 8-bit
    arr = np.asarray(image.convert("RGBA"), dtype=np.uint8)
    out = np.empty(arr.shape, np.float32)
    out[..., :3] = _SRGB[arr[..., :3]]
    out[..., 3] = arr[..., 3] / np.float32(255.0)
    return out


class GltfMaterials:
    """The materials of a glTF document, read on demand, with their textures."""

    def __init__(self, doc: GltfDocument, vrm_version: str | None):
        self.doc = doc
        self.vrm_version = vrm_version
        self.textures: list[TextureData] = []
        self._tex_index: dict[int, int] = {}
        self._materials: dict[int | None, int] = {}
        self.materials: list[Material] = []
        v0 = doc.extension("VRM") if vrm_version == "0.x" else None
        props = v0.get("materialProperties") if isinstance(v0, dict) else None
        self._v0_props = props if isinstance(props, list) else []

    def texture(self, gltf_index: int) -> int:
        """Index in `self.textures` of glTF `textures[gltf_index]` (decoded once)."""
        if gltf_index in self._tex_index:
            return self._tex_index[gltf_index]
        doc = self.doc
        tex = doc.list("textures")[gltf_index]
        img = doc.texture_image(gltf_index)
        samplers = doc.list("samplers")
        s = tex.get("sampler")
        smp = samplers[s] if isinstance(s, int) and 0 <= s < len(samplers) else {}
        src = tex.get("source")
        name = (doc.list("images")[src].get("name") or "") if isinstance(src, int) else ""
        data = TextureData(
            pil_to_linear(img),
            (_WRAP.get(smp.get("wrapS"), "repeat"), _WRAP.get(smp.get("wrapT"), "repeat")),
            smp.get("magFilter") == _NEAREST_MAG,
            smp.get("minFilter") not in _NO_MIPMAP_MIN,
            name or f"texture {gltf_index}",
        )
        self._tex_index[gltf_index] = len(self.textures)
        self.textures.append(data)
        return self._tex_index[gltf_index]

    def index(self, material: int | None) -> int:
        """Index in `self.materials` of glTF `materials[material]` (None: the default)."""
        if material not in self._materials:
            self._materials[material] = len(self.materials)
            self.materials.append(self._read(material))
        return self._materials[material]

    def _check_texture(self, info, where: str) -> int | None:
        if info is None:
            return None
        n = len(self.doc.list("textures"))
        idx = info.get("index") if isinstance(info, dict) else info
        if isinstance(idx, bool) or not isinstance(idx, int) or not 0 <= idx < n:
            raise MeshError(
                self.doc.field,
                f"{self.doc.path.name}: {where} names texture {idx!r}; the file has {n}",
            )
        if isinstance(info, dict) and int(info.get("texCoord", 0)) != 0:
            raise MeshError(
                self.doc.field,
                f"{self.doc.path.name}: {where} reads TEXCOORD_{info['texCoord']}; Tsuya reads TEXCOORD_0 only",
            )
        return idx

    def _read(self, i: int | None) -> Material:
        doc, field, fname = self.doc, self.doc.field, self.doc.path.name
        if i is None:
            # No material: white and opaque, as glTF's default material, but two-sided as
            # Tsuya draws every mesh that does not say otherwise (OBJ, PLY, ...); give the
            # primitive a material with doubleSided false to have its back faces culled.
            return Material("(default)", double_sided=True, source="gltf")
        mats = doc.list("materials")
        if not isinstance(i, int) or not 0 <= i < len(mats):
            raise MeshError(
                field, f"{fname}: a primitive names materials[{i}]; the file has {len(mats)}"
            )
        m = mats[i]
        where = f"materials[{i}]"
        name = str(m.get("name") or f"material {i}")
        pbr = m.get("pbrMetallicRoughness") or {}
        ext = m.get("extensions") or {}
        factor = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])
        if not isinstance(factor, list) or len(factor) != 4:
            raise MeshError(
                field, f"{fname}: {where}.pbrMetallicRoughness.baseColorFactor must be 4 numbers"
            )
        base_info = pbr.get("baseColorTexture")
        base_gltf = self._check_texture(base_info, f"{where}.pbrMetallicRoughness.baseColorTexture")
        transform = None
        if isinstance(base_info, dict):
            tt = (base_info.get("extensions") or {}).get("KHR_texture_transform")
            transform = _texture_transform(
                tt, f"{where}.pbrMetallicRoughness.baseColorTexture", fname, field
            )
        mat = Material(
            name=name,
            alpha_mode=m.get("alphaMode", "OPAQUE"),
            alpha_cutoff=m.get("alphaCutoff", 0.5),
            double_sided=bool(m.get("doubleSided", False)),
            unlit="KHR_materials_unlit" in ext,
            base_factor=tuple(factor),
            texture_transform=transform,
            source="gltf",
        )
        n_tex = len(doc.list("textures"))
        mt = ext.get("VRMC_materials_mtoon")
        if isinstance(mt, dict):
            mat.mtoon = mtoon_io.from_v1(
                mt, n_tex, f"{where}.extensions.VRMC_materials_mtoon", field, fname
            )
        props = self._v0_props[i] if i < len(self._v0_props) else None
        shader = str(props.get("shader", "")) if isinstance(props, dict) else ""
        if isinstance(props, dict) and (shader == "VRM/MToon" or shader.startswith("VRM/Unlit")):
            # 0.x: the materialProperties are what UniVRM draws (three-vrm's v0 compat)
            pw = f"extensions.VRM.materialProperties[{i}]"
            b = mtoon_io.v0_base(props, n_tex, pw, field, fname)
            mat.alpha_mode, mat.alpha_cutoff = b["alpha_mode"], b["alpha_cutoff"]
            mat.double_sided, mat.base_factor = b["double_sided"], b["base_factor"]
            if b["base_texture"] is not None:
                base_gltf = b["base_texture"]
            if b["texture_transform"] is not None:
                mat.texture_transform = b["texture_transform"]
            mat.source = "vrm0"
            if shader == "VRM/MToon":
                mat.mtoon = mtoon_io.from_v0(props, n_tex, pw, field, fname)
                mat.unlit = False
            else:
                mat.unlit, mat.z_write = True, b["z_write"]
        _check(mat, where, fname, field)
        if base_gltf is not None:
            mat.base_texture = self.texture(base_gltf)
        if mat.mtoon is not None and mat.mtoon.shade_texture is not None:
            from dataclasses import replace

            mat.mtoon = replace(mat.mtoon, shade_texture=self.texture(mat.mtoon.shade_texture))
        if mat.mtoon is not None:  # MToon takes precedence over KHR_materials_unlit
            mat.z_write, mat.unlit = mat.mtoon.transparent_z_write, False
        mat.render_order = _render_order(mat, self.vrm_version)
        return mat


def _texture_transform(tt, where: str, fname: str, field: str) -> dict | None:
    if tt is None:
        return None
    if not isinstance(tt, dict):
        raise MeshError(
            field, f"{fname}: {where}.extensions.KHR_texture_transform must be an object"
        )
    if int(tt.get("texCoord", 0)) != 0:
        raise MeshError(
            field,
            f"{fname}: {where} KHR_texture_transform reads TEXCOORD_{tt['texCoord']}; Tsuya reads TEXCOORD_0 only",
        )
    offset = [float(x) for x in tt.get("offset", (0.0, 0.0))]
    rotation = float(tt.get("rotation", 0.0))
    scale = [float(x) for x in tt.get("scale", (1.0, 1.0))]
    out = {"offset": offset, "rotation": rotation, "scale": scale}
    if len(offset) != 2 or len(scale) != 2 or not np.isfinite(offset + scale + [rotation]).all():
        raise MeshError(
            field,
            f"{fname}: {where} KHR_texture_transform needs finite offset[2], scale[2], rotation",
        )
    if out == {"offset": [0.0, 0.0], "rotation": 0.0, "scale": [1.0, 1.0]}:
        return None
    return out


def apply_texture_transform(uv_gl: np.ndarray, tt: dict | None) -> np.ndarray:
    """(n, 2) float64 UVs (OpenGL: v = 0 at the bottom row) through a KHR_texture_transform.

    The extension works in glTF's UV convention (v = 0 at the top): v is flipped, mapped
    by T * R * S (KHR_texture_transform README) with R = [[cos, sin], [-sin, cos]] (rows),
    the rotation the Khronos glTF-Sample-Viewer and three.js's `setUvTransform` apply
    (TextureTransformTest's green marker), and flipped back."""
    if tt is None:
        return uv_gl
    u = uv_gl[:, 0]
    v = 1.0 - uv_gl[:, 1]
    sx, sy = tt["scale"]
    c, s = np.cos(tt["rotation"]), np.sin(tt["rotation"])
    u2 = c * sx * u + s * sy * v + tt["offset"][0]
    v2 = -s * sx * u + c * sy * v + tt["offset"][1]
    return np.stack([u2, 1.0 - v2], axis=1)


def _check(mat: Material, where: str, fname: str, field: str) -> None:
    if mat.alpha_mode not in ALPHA_MODES:
        raise MeshError(
            field,
            f"{fname}: {where}.alphaMode {mat.alpha_mode!r} is not one of {', '.join(ALPHA_MODES)}",
        )
    c = mat.alpha_cutoff
    if isinstance(c, bool) or not isinstance(c, (int, float)) or not 0.0 <= c <= 1.0:
        raise MeshError(field, f"{fname}: {where}.alphaCutoff {c!r} is outside [0, 1]")
    mat.alpha_cutoff = float(c)
    f = mat.base_factor
    if (
        not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in f)
        or not np.isfinite(f).all()
    ):
        raise MeshError(
            field, f"{fname}: {where}: the base colour factor {list(f)!r} is not 4 finite numbers"
        )
    mat.base_factor = (float(f[0]), float(f[1]), float(f[2]), float(f[3]))


def _render_order(mat: Material, vrm_version: str | None) -> int:
    """The order key among BLEND materials. VRM 1.0 / glTF: transparentWithZWrite first,
    then renderQueueOffsetNumber (VRMC_materials_mtoon-1.0, "Render Queue"); VRM 0.x:
    Unity's render queue (3000, Transparent, when the file leaves it to the shader)."""
    if vrm_version == "0.x":
        q = mat.mtoon.render_queue if mat.mtoon is not None else -1
        return q if q >= 0 else 3000
    offset = mat.mtoon.render_queue if mat.mtoon is not None else 0
    return (0 if mat.z_write else 100) + offset

"""MToon parameters of a material, VRM 0.x and 1.0, as the frame pass uses them.

Modelled (what the avatars in the wild use, and the cel of METHOD.md can express):
the lit colour (the glTF base colour), the shade colour and shade texture, the shading
ramp from shift and toony, the outline (width mode, width, colour, lighting mix) and the
render order (transparent with z-write, render queue). Not modelled: rim lighting,
matcaps, emission, global illumination, normal maps, UV animation, the light colour
(Tsuya's light is white): the diffuse is the paper's cel term with the material's
colours, and the painted highlight goes over it.

Sources followed:

* VRM 1.0 `VRMC_materials_mtoon` (vrm-c/vrm-specification,
  specification/VRMC_materials_mtoon-1.0/README.md, "Lighting / Implementation"):
  `shading = linearstep(-1 + toony, 1 - toony, dot(N, L) + shift)`,
  `color = lerp(shadeColorFactor * shadeMultiplyTexture, baseColorFactor * baseColorTexture,
  shading)`; defaults shade [0, 0, 0], shift 0, toony 0.9; outline width in metres
  (worldCoordinates) or a ratio to the screen height (screenCoordinates), colour
  default [0, 0, 0], lighting mix default 1; vertex colours are ignored.
* VRM 0.x `materialProperties` of shader `VRM/MToon`, read as UniVRM's MToonCore.cginc
  shades them: N.L mapped linearly from `_ShadeShift` (all shade) to
  `lerp(1, _ShadeShift, _ShadeToony)` (all lit), denominator at least EPS_COL = 1e-5;
  `shade = _ShadeColor * _ShadeTexture`, `lit = _Color * _MainTex`. Colours in
  `vectorProperties` are Unity colours (sRGB-encoded; decoded here with the exact sRGB
  curve, as Unity's Color.linear does; three-vrm's v0 compat uses a 2.2 power).
  Alpha mode, cutoff, culling and the main texture transform come from the keywords and
  properties, as pixiv/three-vrm's VRMMaterialsV0CompatPlugin ports them
  (`_ALPHABLEND_ON` -> BLEND, `_ALPHATEST_ON` -> MASK with `_Cutoff`, `_CullMode` 0 ->
  double sided, `_MainTex` (offset, scale) with v flipped, `_ZWrite` 1 on a transparent
  material -> transparentWithZWrite, `_OutlineWidth` centimetres, `_OutlineColorMode`
  1 -> `_OutlineLightingMix` else 0).
* Outline widths: 0.x screen mode offsets clip space as UniVRM's MToon does
  (`vertex.xy += 0.01 * _OutlineWidth * normalize(clipNormal.xy) *
  min(vertex.w, _OutlineScaledMaxDistance) * (aspect on x) * saturate(1 - |viewNormal.z|)`);
  1.0 screen mode offsets along the normal by `width * viewDepth / projection[1][1]`, as
  three-vrm's mtoon.vert does. World mode offsets along the normal by the width in metres.
  See method/outline.py.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import MeshError
from .color import srgb_decode

EPS_COL = 1e-5  # UniVRM MToonCore.cginc: smallest ramp width
OUTLINE_MODES = ("none", "world", "screen")


@dataclass(frozen=True)
class MToon:
    """One material's MToon parameters (linear colours).

    ramp: (lo, hi), N.L at which the shade ends and the lit colour is full (a step when
    hi - lo <= EPS_COL); shade_texture: index into MeshData.textures or None (white);
    outline_rule: "0.x" or "1.0" (the screen-width formulas differ, see method/outline.py);
    outline_width: metres (world), the 1.0 ratio (screen, 1.0 rule) or 0.01 x the 0.x
    width (screen, 0.x rule); render_queue: the 1.0 renderQueueOffsetNumber, or the 0.x
    Unity render queue (only the order among transparent materials matters)."""

    version: str
    shade_color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shade_texture: int | None = None
    ramp: tuple[float, float] = (-0.1, 0.1)
    outline_mode: str = "none"
    outline_width: float = 0.0
    outline_color: tuple[float, float, float] = (0.0, 0.0, 0.0)
    outline_lighting_mix: float = 1.0
    outline_rule: str = "1.0"
    outline_max_distance: float = 1e30
    transparent_z_write: bool = False
    render_queue: int = 0


def _num(v, default: float, where: str, field: str, name: str) -> float:
    if v is None:
        return float(default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or abs(v) == float("inf"):
        raise MeshError(field, f"{name}: {where} must be a finite number, got {v!r}")
    return float(v)


def _color(
    v: object,
    default: tuple[float, float, float],
    where: str,
    field: str,
    name: str,
    srgb: bool,
) -> tuple[float, float, float]:
    if v is None:
        return (float(default[0]), float(default[1]), float(default[2]))
    if not isinstance(v, (list, tuple)) or len(v) < 3:
        raise MeshError(field, f"{name}: {where} must be a colour [r, g, b(, a)], got {v!r}")
    c = [_num(x, 0.0, where, field, name) for x in v[:3]]
    if srgb:
        c = [float(srgb_decode(max(0.0, x))) for x in c]
    return (c[0], c[1], c[2])


def _tex(v, n_textures: int, where: str, field: str, name: str) -> int | None:
    idx = v.get("index") if isinstance(v, dict) else v
    if idx is None:
        return None
    if isinstance(idx, bool) or not isinstance(idx, int) or not 0 <= idx < n_textures:
        raise MeshError(field, f"{name}: {where} names texture {idx!r}; the file has {n_textures}")
    return idx


def from_v1(ext: dict, n_textures: int, where: str, field: str, name: str) -> MToon:
    """A `VRMC_materials_mtoon` extension object (VRM 1.0)."""
    toony = _num(ext.get("shadingToonyFactor"), 0.9, f"{where}.shadingToonyFactor", field, name)
    shift = _num(ext.get("shadingShiftFactor"), 0.0, f"{where}.shadingShiftFactor", field, name)
    mode = ext.get("outlineWidthMode", "none")
    modes = {"none": "none", "worldCoordinates": "world", "screenCoordinates": "screen"}
    if mode not in modes:
        raise MeshError(
            field, f"{name}: {where}.outlineWidthMode {mode!r} is not one of {list(modes)}"
        )
    return MToon(
        version="1.0",
        shade_color=_color(
            ext.get("shadeColorFactor"), (0, 0, 0), f"{where}.shadeColorFactor", field, name, False
        ),
        shade_texture=_tex(
            ext.get("shadeMultiplyTexture"),
            n_textures,
            f"{where}.shadeMultiplyTexture",
            field,
            name,
        ),
        ramp=(-1.0 + toony - shift, 1.0 - toony - shift),
        outline_mode=modes[mode],
        outline_width=max(
            0.0,
            _num(ext.get("outlineWidthFactor"), 0.0, f"{where}.outlineWidthFactor", field, name),
        ),
        outline_color=_color(
            ext.get("outlineColorFactor"),
            (0, 0, 0),
            f"{where}.outlineColorFactor",
            field,
            name,
            False,
        ),
        outline_lighting_mix=_num(
            ext.get("outlineLightingMixFactor"),
            1.0,
            f"{where}.outlineLightingMixFactor",
            field,
            name,
        ),
        outline_rule="1.0",
        transparent_z_write=bool(ext.get("transparentWithZWrite", False)),
        render_queue=int(
            _num(
                ext.get("renderQueueOffsetNumber"),
                0,
                f"{where}.renderQueueOffsetNumber",
                field,
                name,
            )
        ),
    )


def v0_base(props: dict, n_textures: int, where: str, field: str, name: str) -> dict:
    """What a VRM 0.x `VRM/MToon` (or `VRM/Unlit*`) entry says about the glTF side of the
    material: alpha_mode, alpha_cutoff, double_sided, base_factor, base_texture and
    texture_transform (glTF KHR_texture_transform terms), as three-vrm ports them."""
    fl = props.get("floatProperties") or {}
    vec = props.get("vectorProperties") or {}
    kw = props.get("keywordMap") or {}
    tex = props.get("textureProperties") or {}
    shader = str(props.get("shader", ""))
    if shader.startswith("VRM/Unlit"):
        blend = shader in ("VRM/UnlitTransparent", "VRM/UnlitTransparentZWrite")
        cut = shader == "VRM/UnlitCutout"
        cull = 2.0
    else:
        blend, cut = bool(kw.get("_ALPHABLEND_ON", False)), bool(kw.get("_ALPHATEST_ON", False))
        cull = _num(fl.get("_CullMode"), 2, f"{where}.floatProperties._CullMode", field, name)
    color = vec.get("_Color", [1.0, 1.0, 1.0, 1.0])
    rgb = _color(color, (1, 1, 1), f"{where}.vectorProperties._Color", field, name, True)
    alpha = _num(
        color[3] if len(color) > 3 else 1.0, 1.0, f"{where}.vectorProperties._Color", field, name
    )
    st = vec.get("_MainTex")
    transform = None
    if isinstance(st, list) and len(st) == 4:
        off = [float(st[0]), float(st[1])]
        scale = [float(st[2]), float(st[3])]
        off[1] = 1.0 - scale[1] - off[1]  # Unity's v runs up, glTF's down
        if off != [0.0, 0.0] or scale != [1.0, 1.0]:
            transform = {"offset": off, "scale": scale, "rotation": 0.0}
    return {
        "alpha_mode": "BLEND" if blend else "MASK" if cut else "OPAQUE",
        "alpha_cutoff": _num(
            fl.get("_Cutoff"), 0.5, f"{where}.floatProperties._Cutoff", field, name
        ),
        "double_sided": cull == 0,
        "base_factor": (*rgb, alpha),
        "base_texture": _tex(
            tex.get("_MainTex"), n_textures, f"{where}.textureProperties._MainTex", field, name
        ),
        "texture_transform": transform,
        "z_write": _num(
            fl.get("_ZWrite"),
            1 if not blend else 0,
            f"{where}.floatProperties._ZWrite",
            field,
            name,
        )
        == 1,
    }


def from_v0(props: dict, n_textures: int, where: str, field: str, name: str) -> MToon:
    """A VRM 0.x `materialProperties` entry whose shader is `VRM/MToon`."""
    fl = props.get("floatProperties") or {}
    vec = props.get("vectorProperties") or {}
    tex = props.get("textureProperties") or {}
    kw = props.get("keywordMap") or {}
    g = lambda k, d: _num(fl.get(k), d, f"{where}.floatProperties.{k}", field, name)
    shift, toony = g("_ShadeShift", 0.0), g("_ShadeToony", 0.9)
    hi = 1.0 + (shift - 1.0) * toony  # lerp(1, shift, toony)
    mode_i = int(g("_OutlineWidthMode", 0))
    if mode_i not in (0, 1, 2):
        raise MeshError(
            field,
            f"{name}: {where}.floatProperties._OutlineWidthMode must be 0, 1 or 2, got {mode_i}",
        )
    mode = OUTLINE_MODES[mode_i]
    width = max(0.0, g("_OutlineWidth", 0.5)) * 0.01  # centimetres (world), or 0.01 x (screen)
    mix = g("_OutlineLightingMix", 1.0) if int(g("_OutlineColorMode", 0)) == 1 else 0.0
    blend = bool(kw.get("_ALPHABLEND_ON", False))
    return MToon(
        version="0.x",
        shade_color=_color(
            vec.get("_ShadeColor"),
            (0.97, 0.81, 0.86),
            f"{where}.vectorProperties._ShadeColor",
            field,
            name,
            True,
        ),
        shade_texture=_tex(
            tex.get("_ShadeTexture"),
            n_textures,
            f"{where}.textureProperties._ShadeTexture",
            field,
            name,
        ),
        ramp=(shift, max(hi, shift + EPS_COL)),
        outline_mode=mode,
        outline_width=width,
        outline_color=_color(
            vec.get("_OutlineColor"),
            (0, 0, 0),
            f"{where}.vectorProperties._OutlineColor",
            field,
            name,
            True,
        ),
        outline_lighting_mix=mix,
        outline_rule="0.x",
        outline_max_distance=max(0.0, g("_OutlineScaledMaxDistance", 1.0)),
        transparent_z_write=blend and g("_ZWrite", 0) == 1,
        render_queue=_queue(props.get("renderQueue")),
    )


def _queue(q) -> int:
    """A 0.x Unity render queue, -1 when absent or "from the shader"."""
    return q if isinstance(q, int) and not isinstance(q, bool) and q >= 0 else -1

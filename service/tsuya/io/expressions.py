"""A VRM's expressions and lookAt, read from the file (as three-vrm's
VRMExpressionLoaderPlugin and VRMLookAtLoaderPlugin read them).

* VRM 1.0 (VRMC_vrm-1.0/expressions.md): `expressions.preset` (known preset names only)
  and `expressions.custom` (a custom one may not take a preset's name); each with
  isBinary, overrideBlink / overrideLookAt / overrideMouth, morphTargetBinds (node,
  index, weight 0..1), materialColorBinds (material, type, targetValue, linear) and
  textureTransformBinds (material, scale, offset).
* VRM 0.x (specification/0.0, `blendShapeMaster.blendShapeGroups`): a group with a known
  `presetName` goes under the 1.0 name (joy -> happy, a -> aa, blink_l -> blinkLeft, ...),
  any other under its `name`; the first of two groups with one name wins. Binds name a
  glTF mesh (every node drawing it) and a weight 0..100 (divided by 100).
  `materialValues` name a material by its name: `_Color`, `_ShadeColor`,
  `_OutlineColor` (also `_EmissionColor`, `_RimColor`, which Tsuya does not draw) are
  colours, stored as Unity's sRGB-encoded values like the file's own materialProperties
  (io/mtoon.py), decoded here; `_MainTex_ST` is [scale x, y, offset x, y] with Unity's
  v upward, so offset.y becomes `1 - offset.y - scale.y` (three-vrm). 0.x has no
  overrides.
* lookAt: 1.0 `lookAt.type` (bone / expression), `offsetFromHeadBone` (default [0, 0.06,
  0]) and the four range maps (defaults 90 degrees in, 10 degrees or 1.0 out); 0.x
  `firstPerson.lookAtTypeName` (Bone / BlendShape), `firstPersonBoneOffset` (Unity's
  z turned: (x, y, -z)) and the degree maps' xRange / yRange. A 0.x degree map's
  `curve` is read as linear, as three-vrm does.

A bind that does not resolve (a node without a mesh, a target index the mesh lacks, a
material that is not there) makes its expression unusable, not the file: the problem is
kept (`Expression` `problem`) and reported when a job asks for that expression.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..method.expressions import (
    COLOR_KINDS,
    OVERRIDES,
    PRESETS,
    V0_PRESETS,
    ColorBind,
    Expression,
    MorphBind,
    UvBind,
)
from ..method.humanoid import LookAtMaps, RangeMap
from .color import srgb_decode
from .gltf import GltfDocument, as_object
from .rig import morph_count

_V0_COLORS = {
    "_Color": "color",
    "_EmissionColor": "emissionColor",
    "_ShadeColor": "shadeColor",
    "_RimColor": "rimColor",
    "_OutlineColor": "outlineColor",
}


@dataclass(frozen=True)
class LookAt:
    """A VRM's lookAt: kind "bone" or "expression"; offset (3,) from the head bone, in
    the file's frame; maps: the range maps."""

    kind: str
    offset: tuple[float, float, float]
    maps: LookAtMaps


@dataclass(frozen=True)
class Avatar:
    """What a VRM says about its face: expressions (name -> Expression, problem or not)
    and their problems (name -> reason), and the lookAt (None: the file has none)."""

    expressions: dict[str, Expression]
    problems: dict[str, str]
    look_at: LookAt | None


def _num(v, default: float) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else default


def _mesh_nodes(doc: GltfDocument) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}
    for i, n in enumerate(doc.list("nodes")):
        if isinstance(n.get("mesh"), int):
            out.setdefault(n["mesh"], []).append(i)
    return out


def _morph(doc, node_list, index, weight, where) -> tuple[list[MorphBind], str | None]:
    meshes = doc.list("meshes")
    nodes = doc.list("nodes")
    out = []
    for node in node_list:
        mesh = nodes[node].get("mesh")
        if not isinstance(mesh, int) or not 0 <= mesh < len(meshes):
            return [], f"{where} names node {node}, which has no mesh"
        n_t = morph_count(doc, mesh)
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < n_t:
            return [], f"{where} names morph target {index!r}; mesh {mesh} has {n_t}"
        out.append(MorphBind(node, index, weight))
    return out, None


def _v1(doc: GltfDocument, ext: dict) -> tuple[dict[str, Expression], dict[str, str]]:
    exprs, problems = {}, {}
    nodes = doc.list("nodes")
    n_mat = len(doc.list("materials"))
    root = as_object(ext.get("expressions"))
    for group in ("preset", "custom"):
        entries = as_object(root.get(group))
        for name, e in entries.items():
            if not isinstance(e, dict) or (group == "preset") != (name in PRESETS):
                continue  # an unknown preset, or a custom one named as a preset
            where = f"extensions.VRMC_vrm.expressions.{group}.{name}"
            morphs, colors, uvs, problem = [], [], [], None
            for k, b in enumerate(e.get("morphTargetBinds") or []):
                node = b.get("node")
                if (
                    isinstance(node, bool)
                    or not isinstance(node, int)
                    or not 0 <= node < len(nodes)
                ):
                    problem = f"{where}.morphTargetBinds[{k}] names node {node!r}"
                    continue
                got, why = _morph(
                    doc, [node], b.get("index"), _num(b.get("weight"), 1.0),
                    f"{where}.morphTargetBinds[{k}]",
                )  # fmt: skip
                morphs += got
                problem = problem or why
            for k, b in enumerate(e.get("materialColorBinds") or []):
                m, kind, tv = b.get("material"), b.get("type"), b.get("targetValue")
                ok = isinstance(m, int) and 0 <= m < n_mat and kind in COLOR_KINDS
                if not ok or not isinstance(tv, list) or len(tv) < 3:
                    problem = problem or f"{where}.materialColorBinds[{k}] is not a colour bind"
                    continue
                colors.append(ColorBind(m, kind, _rgba(tv)))
            for k, b in enumerate(e.get("textureTransformBinds") or []):
                m = b.get("material")
                if not (isinstance(m, int) and 0 <= m < n_mat):
                    problem = problem or f"{where}.textureTransformBinds[{k}] names material {m!r}"
                    continue
                uvs.append(UvBind(m, _pair(b.get("scale"), 1.0), _pair(b.get("offset"), 0.0)))
            ov = {k: e.get(k, "none") for k in ("overrideBlink", "overrideLookAt", "overrideMouth")}
            ov = {k: (v if v in OVERRIDES else "none") for k, v in ov.items()}
            exprs[name] = Expression(
                name, group == "preset", bool(e.get("isBinary", False)),
                ov["overrideBlink"], ov["overrideLookAt"], ov["overrideMouth"],
                tuple(morphs), tuple(colors), tuple(uvs),
            )  # fmt: skip
            if problem:
                problems[name] = problem
    return exprs, problems


def _rgba(tv) -> tuple[float, float, float, float]:
    c = [_num(x, 0.0) for x in tv[:4]]
    return (c[0], c[1], c[2], c[3] if len(c) > 3 else 1.0)


def _pair(v, default: float) -> tuple[float, float]:
    if isinstance(v, list) and len(v) >= 2:
        return (_num(v[0], default), _num(v[1], default))
    return (default, default)


def _v0(doc: GltfDocument, ext: dict) -> tuple[dict[str, Expression], dict[str, str]]:
    exprs, problems = {}, {}
    master = as_object(ext.get("blendShapeMaster"))
    by_mesh = _mesh_nodes(doc)
    n_mesh = len(doc.list("meshes"))
    mat_names: dict[str, list[int]] = {}
    for i, m in enumerate(doc.list("materials")):
        mat_names.setdefault(str(m.get("name", "")), []).append(i)
    for g_i, g in enumerate(master.get("blendShapeGroups") or []):
        if not isinstance(g, dict):
            continue
        preset = V0_PRESETS.get(str(g.get("presetName", "")).lower())
        name = preset or g.get("name")
        if not isinstance(name, str) or not name or name in exprs:
            continue
        where = f"extensions.VRM.blendShapeMaster.blendShapeGroups[{g_i}]"
        morphs, colors, uvs, problem = [], [], [], None
        for k, b in enumerate(g.get("binds") or []):
            mesh = b.get("mesh")
            if isinstance(mesh, bool) or not isinstance(mesh, int) or not 0 <= mesh < n_mesh:
                problem = problem or f"{where}.binds[{k}] names mesh {mesh!r}"
                continue
            got, why = _morph(
                doc, by_mesh.get(mesh, []), b.get("index"), _num(b.get("weight"), 100.0) / 100.0,
                f"{where}.binds[{k}]",
            )  # fmt: skip
            morphs += got
            problem = problem or why
        for k, mv in enumerate(g.get("materialValues") or []):
            prop, tv = mv.get("propertyName"), mv.get("targetValue")
            mats = mat_names.get(str(mv.get("materialName")), [])
            if not mats or not isinstance(tv, list) or len(tv) < 4:
                problem = problem or f"{where}.materialValues[{k}] names no material of the file"
                continue
            for m in mats:
                if prop == "_MainTex_ST":
                    sx, sy, ox, oy = (_num(x, 0.0) for x in tv[:4])
                    uvs.append(UvBind(m, (sx, sy), (ox, 1.0 - oy - sy)))
                elif prop in _V0_COLORS:
                    rgb = [float(srgb_decode(max(0.0, _num(x, 0.0)))) for x in tv[:3]]
                    rgba = (rgb[0], rgb[1], rgb[2], _num(tv[3], 1.0))
                    colors.append(ColorBind(m, _V0_COLORS[prop], rgba))
        exprs[name] = Expression(
            name, preset is not None, bool(g.get("isBinary", False)),
            morphs=tuple(morphs), colors=tuple(colors), uvs=tuple(uvs),
        )  # fmt: skip
        if problem:
            problems[name] = problem
    return exprs, problems


_MAPS = ("HorizontalInner", "HorizontalOuter", "VerticalDown", "VerticalUp")
# version -> (object, its type key, the expression type's name, range map prefix, keys)
_LOOK = {
    "1.0": ("lookAt", "type", "expression", "rangeMap", ("inputMaxValue", "outputScale")),
    "0.x": ("firstPerson", "lookAtTypeName", "BlendShape", "lookAt", ("xRange", "yRange")),
}


def _offset(la: dict, version: str) -> tuple[float, float, float]:
    if version == "1.0":
        off = la.get("offsetFromHeadBone")
        if isinstance(off, list) and len(off) >= 3:
            return (_num(off[0], 0.0), _num(off[1], 0.0), _num(off[2], 0.0))
    elif isinstance(la.get("firstPersonBoneOffset"), dict):
        o = la["firstPersonBoneOffset"]
        return (_num(o.get("x"), 0.0), _num(o.get("y"), 0.06), -_num(o.get("z"), 0.0))
    return (0.0, 0.06, 0.0)


def _look_at(ext: dict, version: str) -> LookAt | None:
    key, type_key, expression, prefix, (k_in, k_out) = _LOOK[version]
    la = ext.get(key)
    if not isinstance(la, dict):
        return None
    kind = "expression" if la.get(type_key) == expression else "bone"
    out = 1.0 if kind == "expression" else 10.0
    maps = []
    for m in _MAPS:
        d = as_object(la.get(prefix + m))
        maps.append(RangeMap(_num(d.get(k_in), 90.0), _num(d.get(k_out), out)))
    return LookAt(kind, _offset(la, version), LookAtMaps(*maps))


def read_avatar(doc: GltfDocument, version: str | None) -> Avatar:
    """The expressions and lookAt of a VRM document (none for a plain glTF)."""
    if version == "1.0":
        ext = doc.extension("VRMC_vrm") or {}
        exprs, problems = _v1(doc, ext)
    elif version == "0.x":
        ext = doc.extension("VRM") or {}
        exprs, problems = _v0(doc, ext)
    else:
        return Avatar({}, {}, None)
    return Avatar(exprs, problems, _look_at(ext, version))


def morph_names(doc: GltfDocument, mesh: int) -> list[str]:
    """The morph target names of a mesh (`extras.targetNames`, as exporters write them),
    or their indices as text."""
    m = doc.list("meshes")[mesh]
    names = (
        (m.get("extras") or {}).get("targetNames") if isinstance(m.get("extras"), dict) else None
    )
    n = morph_count(doc, mesh)
    if isinstance(names, list) and len(names) == n:
        return [str(x) for x in names]
    return [str(i) for i in range(n)]

"""A small VRoid-like avatar, made by code, in VRM 0.x and VRM 1.0.

What the avatar path meets in real files, small enough for fast tests (about 4000
triangles, 64 x 64 textures):

- a body, head, hair cap and hair buns sharing one colour atlas (VRoid's layout), with
  MToon shade colours (the atlas as the shade texture too, as VRoid exports it) and world
  outlines;
- hair cards (bangs, side locks): quads cut out of a strand texture (whole at the root,
  where a hair band crosses the bangs), `alphaMode` MASK, double sided;
- lashes: quads with a soft alpha, `alphaMode` BLEND, double sided;
- separate eye meshes (EyeL, EyeR): an eye white and a FLAT iris disc (one normal), the
  case the eye sparkle has to cope with; each eye sits on the face facing along its
  normal (a little outward, as anime eyes do), clear of the skin;
- humanoid bones in a node tree (T-pose), and the meta;
- a skin on those bones, a blink and a smile as morph targets, the expressions that
  drive them (and two that bind materials) and a lookAt of the eye bones (rigging.py).

VRM 0.x faces -Z (the whole avatar is turned 180 degrees about +Y in that file) and keeps
its materials in `extensions.VRM.materialProperties` (Unity colours, sRGB-encoded);
VRM 1.0 faces +Z with `VRMC_materials_mtoon`. Both say the same: the MToon ramps, colours
and outlines are chosen so that, once Tsuya turns the 0.x file around, the two variants
render alike (MToon 0.x's ramp from `_ShadeShift` to `lerp(1, _ShadeShift, _ShadeToony)`
is set to the 1.0 ramp from `-1 + toony - shift` to `1 - toony - shift`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from ..io.atomic import write_bytes
from ..io.color import srgb_encode
from . import rigging
from .glb import GlbBuilder
from .proportions import (
    BONES,
    EYE_GAP,
    EYE_WHITE_OUT,
    EYE_WHITE_RADII,
    HEAD_C,
    HEAD_R,
    HEAD_SCALE,
    IRIS_R,
    eye_frame,
)

# linear colours
SKIN = (0.93, 0.66, 0.56)
CLOTH = (0.10, 0.13, 0.32)
HAIR = (0.45, 0.16, 0.36)
EYE_WHITE = (0.92, 0.92, 0.95)
IRIS = (0.05, 0.30, 0.55)
LASH = (0.06, 0.03, 0.05)
OUTLINE = (0.12, 0.05, 0.08)
OUTLINE_WIDTH = 0.0015  # metres (world outlines)

CARD_ROOT = 0.35  # the top share of a hair card that is whole (not parted into strands)

# the atlas's quadrants (OpenGL UV centres): skin, cloth, hair, eye white
ATLAS_UV = {
    "skin": (0.25, 0.75),
    "cloth": (0.75, 0.75),
    "hair": (0.25, 0.25),
    "white": (0.75, 0.25),
}

META_NAME = "Tsuya demo avatar"

# MToon per material: (shade colour, 1.0 shift, 1.0 toony)
MTOON = {
    "Skin": ((0.80, 0.48, 0.45), -0.05, 0.90),
    "Cloth": ((0.05, 0.06, 0.20), 0.0, 0.85),
    "Hair": ((0.25, 0.08, 0.26), 0.0, 0.92),
    "HairCards": ((0.25, 0.08, 0.26), 0.0, 0.92),
    "EyeWhite": ((0.80, 0.80, 0.90), 0.5, 0.95),
    "Iris": ((0.03, 0.15, 0.35), 0.3, 0.95),
    "Lashes": ((0.04, 0.02, 0.04), 0.0, 0.90),
}


# ----------------------------------------------------------------------------- textures


def _rgba8(linear_rgb, alpha) -> np.ndarray:
    rgb = np.asarray(srgb_encode(np.clip(np.asarray(linear_rgb, np.float64), 0, 1)))
    out = np.concatenate([rgb, np.asarray(alpha, np.float64)[..., None]], axis=-1)
    return np.round(np.clip(out, 0, 1) * 255).astype(np.uint8)


def atlas_texture(n: int = 64) -> np.ndarray:
    """(n, n, 4) uint8: four solid quadrants (skin, cloth / hair, eye white), row 0 top."""
    img = np.zeros((n, n, 3))
    h = n // 2
    img[:h, :h], img[:h, h:], img[h:, :h], img[h:, h:] = SKIN, CLOTH, HAIR, EYE_WHITE
    return _rgba8(img, np.ones((n, n)))


def hair_card_texture(n: int = 64) -> np.ndarray:
    """(n, n, 4) uint8: a lock of hair, solid at its root (the top rows, where a hair
    band crosses it), parting into strands (opaque) with gaps and pointed tips
    (transparent) below."""
    x = (np.arange(n) + 0.5) / n
    y = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(x, y)
    strand = np.abs(((X * 5.0) % 1.0) - 0.5) * 2.0  # 0 at a strand's middle
    # whole above CARD_ROOT, then strands taper toward the tips (the bottom rows)
    t = np.clip((Y - CARD_ROOT) / (1.0 - CARD_ROOT), 0.0, 1.0)
    width = np.where(Y < CARD_ROOT, 2.0, 0.85 * (1.0 - t**1.5))
    a = (strand < width).astype(np.float64)
    shade = 0.85 + 0.15 * np.cos(X * np.pi * 10.0)
    return _rgba8(np.asarray(HAIR) * shade[..., None], a)


def lash_texture(w: int = 32, h: int = 16) -> np.ndarray:
    """(h, w, 4) uint8: a dark lash line whose alpha fades out downward and to the ends."""
    x = (np.arange(w) + 0.5) / w
    y = (np.arange(h) + 0.5) / h
    X, Y = np.meshgrid(x, y)
    a = np.clip(1.0 - Y * 1.2, 0, 1) * np.clip(np.sin(np.pi * X) * 2.0, 0, 1)
    return _rgba8(np.broadcast_to(LASH, (h, w, 3)), a)


def iris_texture(n: int = 32) -> np.ndarray:
    """(n, n, 4) uint8: an iris (dark rim, lighter below) with a pupil."""
    c = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    X, Y = np.meshgrid(c, c)
    r = np.sqrt(X**2 + Y**2)
    col = np.asarray(IRIS) * (0.6 + 0.7 * np.clip(Y, 0, 1))[..., None]
    col = np.where((r < 0.35)[..., None], 0.01, col)
    col = np.where((r > 0.85)[..., None], np.asarray(IRIS) * 0.4, col)
    return _rgba8(col, np.ones((n, n)))


# ----------------------------------------------------------------------------- geometry


def _part(tm: trimesh.Trimesh, uv=None):
    """(positions, normals, faces, uvs) of a trimesh, uvs constant (atlas) or per vertex."""
    pos = np.asarray(tm.vertices, np.float64)
    nrm = np.asarray(tm.vertex_normals, np.float64)
    faces = np.asarray(tm.faces, np.int64)
    if uv is not None and np.ndim(uv) == 1:
        uv = np.tile(np.asarray(uv, np.float64), (len(pos), 1))
    return pos, nrm, faces, uv


def _limb(a, b, r, sections=12) -> trimesh.Trimesh:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return trimesh.creation.cylinder(radius=r, segment=np.stack([a, b]), sections=sections)


def _concat(parts):
    pos, nrm, fcs, uvs, off = [], [], [], [], 0
    for p, n, f, u in parts:
        pos.append(p)
        nrm.append(n)
        fcs.append(f + off)
        uvs.append(u)
        off += len(p)
    return np.concatenate(pos), np.concatenate(nrm), np.concatenate(fcs), np.concatenate(uvs)


def _quad_grid(center, right, up, w, h, nu=2, nv=4, bend=0.0, normal=None):
    """A w x h grid of quads (nu x nv cells) centred at `center` in the plane of unit
    vectors right/up, bent back by `bend` at its sides; UVs span [0, 1] (v = 1 at top)."""
    c, r, u = (np.asarray(x, float) for x in (center, right, up))
    nrm = np.cross(r, u) if normal is None else np.asarray(normal, float)
    s = np.linspace(-0.5, 0.5, nu + 1)
    t = np.linspace(-0.5, 0.5, nv + 1)
    S, T = np.meshgrid(s, t)
    P = c + S[..., None] * w * r + T[..., None] * h * u - (S[..., None] ** 2) * bend * nrm
    pos = P.reshape(-1, 3)
    uv = np.stack([(S + 0.5).ravel(), (T + 0.5).ravel()], 1)
    faces = []
    for j in range(nv):
        for i in range(nu):
            a = j * (nu + 1) + i
            faces += [[a, a + 1, a + nu + 2], [a, a + nu + 2, a + nu + 1]]
    return pos, np.tile(nrm / np.linalg.norm(nrm), (len(pos), 1)), np.array(faces), uv


def _disc(center, radius, normal, segments=24):
    """A flat disc (triangle fan) facing `normal`: one normal for all its vertices."""
    c, n = np.asarray(center, float), np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    right = np.cross((0, 1, 0), n)
    right /= np.linalg.norm(right)
    up = np.cross(n, right)
    ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = c + radius * (np.cos(ang)[:, None] * right + np.sin(ang)[:, None] * up)
    pos = np.vstack([c, ring])
    uv = np.vstack([[0.5, 0.5], np.stack([0.5 + 0.5 * np.cos(ang), 0.5 + 0.5 * np.sin(ang)], 1)])
    faces = np.array([[0, 1 + i, 1 + (i + 1) % segments] for i in range(segments)])
    return pos, np.tile(n, (len(pos), 1)), faces, uv


def avatar_parts() -> dict[str, list[tuple[str, tuple]]]:
    """Mesh name -> [(material name, (positions, normals, faces, uvs))], facing +Z."""
    skin, cloth, hair, white = (ATLAS_UV[k] for k in ("skin", "cloth", "hair", "white"))
    body = []
    for x in (0.08, -0.08):
        body.append(_part(_limb((x, 0.05, 0), (x, 0.78, 0), 0.05), skin))
    for sgn in (1, -1):
        body.append(_part(_limb((0.12 * sgn, 1.20, 0), (0.62 * sgn, 1.20, 0), 0.035), skin))
    body.append(_part(_limb((0, 1.20, 0), (0, 1.34, 0), 0.035), skin))
    torso = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    torso.vertices *= [0.14, 0.24, 0.10]
    torso.apply_translation([0, 1.0, 0])
    head = trimesh.creation.icosphere(subdivisions=3, radius=HEAD_R)
    head.vertices *= HEAD_SCALE
    head.apply_translation(HEAD_C)

    cap = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v = np.asarray(cap.vertices)
    hairline = 0.35 * np.clip(v[:, 2], 0, 1) - 0.45 * np.clip(-v[:, 2], 0, 1) + 0.05
    keep = (v[:, 1] > hairline)[cap.faces].all(axis=1)
    cap.update_faces(keep)
    cap.remove_unreferenced_vertices()
    cap.vertices = cap.vertices * (HEAD_R * 1.08) * [0.97, 1.06, 1.02] + HEAD_C
    buns = []
    for x in (0.085, -0.085):
        b = trimesh.creation.icosphere(subdivisions=2, radius=0.042)
        b.apply_translation(HEAD_C + [x, 0.085, -0.04])
        buns.append(_part(b, hair))

    cards = [  # bangs, over the front edge of the cap and the forehead
        _quad_grid(
            HEAD_C + [dx, 0.05, HEAD_R * 1.16 - abs(dx) * 0.6],
            (1, 0, 0),
            (0, 1, 0),
            0.065,
            0.075,
            bend=0.12,
        )
        for dx in (-0.045, 0.0, 0.045)
    ]
    for sgn in (1, -1):  # side locks, hanging beside the face
        cards.append(
            _quad_grid(
                HEAD_C + [sgn * 0.105, -0.03, 0.03],
                (0, 0, 1),
                (0, 1, 0),
                0.05,
                0.14,
                nu=1,
                nv=4,
                normal=(sgn, 0, 0),
            )
        )
    lashes, eyes = [], {}
    for name, sgn in (("EyeL", 1), ("EyeR", -1)):
        s, n, right, up = eye_frame(sgn)
        # the eye white: a shallow lens sunk into the face along its normal n, so that it
        # shows an oval on the face; the flat iris in front of it (EYE_GAP clear of it)
        w = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        w.vertices = (
            s
            + (w.vertices * EYE_WHITE_RADII) @ np.stack([right, up, n])
            - n * (EYE_WHITE_RADII[2] - EYE_WHITE_OUT)
        )
        eyes[name] = [
            ("EyeWhite", _part(w, white)),
            ("Iris", _disc(s + n * (EYE_WHITE_OUT + EYE_GAP) - up * 0.002, IRIS_R, n)),
        ]
        # the lash along the top of the eye white, in the plane the face curves back
        # from (a few millimetres in front of the face and the white there), bent as it is
        top = s + up * (EYE_WHITE_RADII[1] - 0.004)
        lashes.append(_quad_grid(top, right, up, 0.05, 0.014, nu=2, nv=1, bend=0.012))
    return {
        "Body": [("Skin", _concat(body)), ("Cloth", _part(torso, cloth))],
        "Face": [("Skin", _part(head, skin))],
        "Hair": [("Hair", _concat([_part(cap, hair), *buns])), ("HairCards", _concat(cards))],
        "Lashes": [("Lashes", _concat(lashes))],
        **eyes,
    }


# ----------------------------------------------------------------------------- materials


_ALPHA = {"HairCards": ("MASK", 0.5), "Lashes": ("BLEND", None)}
_DOUBLE = {"Hair", "HairCards", "Lashes"}
_OUTLINED = {"Skin", "Cloth", "Hair"}


def _mtoon_v1(name: str, tex: int) -> dict:
    shade, shift, toony = MTOON[name]
    ext = {
        "specVersion": "1.0",
        "shadeColorFactor": list(shade),
        "shadeMultiplyTexture": {"index": tex},
        "shadingShiftFactor": shift,
        "shadingToonyFactor": toony,
        "transparentWithZWrite": False,
        "renderQueueOffsetNumber": 0,
    }
    if name in _OUTLINED:
        ext.update(
            outlineWidthMode="worldCoordinates",
            outlineWidthFactor=OUTLINE_WIDTH,
            outlineColorFactor=list(OUTLINE),
            outlineLightingMixFactor=1.0,
        )
    return ext


def _mtoon_v0(name: str, tex: int) -> dict:
    """A 0.x materialProperties entry with the same ramp, colours and outline as 1.0's."""
    shade, shift1, toony1 = MTOON[name]
    lo, hi = -1.0 + toony1 - shift1, 1.0 - toony1 - shift1
    toony0 = 1.0 - (hi - lo) / (1.0 - lo)
    mode, cutoff = _ALPHA.get(name, ("OPAQUE", None))
    srgb = lambda c: [float(x) for x in srgb_encode(np.asarray(c, np.float64))] + [1.0]
    return {
        "name": name,
        "shader": "VRM/MToon",
        "renderQueue": 3000 if mode == "BLEND" else 2450 if mode == "MASK" else 2000,
        "keywordMap": {"_ALPHABLEND_ON": mode == "BLEND", "_ALPHATEST_ON": mode == "MASK"},
        "tagMap": {"RenderType": "Transparent" if mode == "BLEND" else "Opaque"},
        "floatProperties": {
            "_Cutoff": cutoff if cutoff is not None else 0.5,
            "_ShadeShift": lo,
            "_ShadeToony": toony0,
            "_OutlineWidthMode": 1 if name in _OUTLINED else 0,
            "_OutlineWidth": OUTLINE_WIDTH * 100.0,  # centimetres
            "_OutlineColorMode": 1,
            "_OutlineLightingMix": 1.0,
            "_CullMode": 0 if name in _DOUBLE else 2,
            "_ZWrite": 0 if mode == "BLEND" else 1,
            "_BlendMode": {"OPAQUE": 0, "MASK": 1, "BLEND": 2}[mode],
        },
        "vectorProperties": {
            "_Color": [1.0, 1.0, 1.0, 1.0],
            "_ShadeColor": srgb(shade),
            "_OutlineColor": srgb(OUTLINE),
            "_MainTex": [0.0, 0.0, 1.0, 1.0],
        },
        "textureProperties": {"_MainTex": tex, "_ShadeTexture": tex},
    }


def build_avatar(version: str) -> bytes:
    """The avatar as GLB bytes: version "0.x" (faces -Z) or "1.0" (faces +Z)."""
    if version not in ("0.x", "1.0"):
        raise ValueError(f"version must be '0.x' or '1.0', not {version!r}")
    turn = np.array([-1.0, 1.0, -1.0]) if version == "0.x" else np.ones(3)
    g = GlbBuilder("tsuya demo avatar")
    tex = {
        "atlas": g.texture(atlas_texture(), "atlas"),
        "cards": g.texture(hair_card_texture(), "hair_cards"),
        "lash": g.texture(lash_texture(), "lashes"),
        "iris": g.texture(iris_texture(), "iris"),
    }
    tex_of = {"HairCards": "cards", "Lashes": "lash", "Iris": "iris"}
    mat_index: dict[str, int] = {}
    v0_props = []
    for name in MTOON:
        t = tex[tex_of.get(name, "atlas")]
        mode, cutoff = _ALPHA.get(name, ("OPAQUE", None))
        m = {
            "name": name,
            "pbrMetallicRoughness": {
                "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                "baseColorTexture": {"index": t},
                "metallicFactor": 0.0,
            },
            "alphaMode": mode,
            "doubleSided": name in _DOUBLE,
        }
        if cutoff is not None:
            m["alphaCutoff"] = cutoff
        if version == "1.0":
            m["extensions"] = {"VRMC_materials_mtoon": _mtoon_v1(name, t)}
        else:
            m["extensions"] = {"KHR_materials_unlit": {}}  # UniVRM's fallback for MToon
            v0_props.append(_mtoon_v0(name, t))
        mat_index[name] = g.material(m)

    bone_node: dict[str, int] = {}
    root = g.node("Root")
    for bone, (parent, p) in BONES.items():
        pw = np.asarray(p) * turn
        ppos = np.asarray(BONES[parent][1]) * turn if parent else np.zeros(3)
        bone_node[bone] = g.node(bone, pw - ppos, parent=bone_node[parent] if parent else root)
    skin = g.skin([bone_node[b] for b in rigging.JOINTS], rigging.inverse_binds(turn))
    mesh_node, mesh_index = {}, {}
    for mesh_name, prims in avatar_parts().items():
        ps = [
            g.primitive(
                pos * turn, nrm * turn, faces, mat_index[mat], uv,
                skin=rigging.skin_weights(mesh_name, mat, pos),
                targets=[d * turn for d in rigging.morph_targets(mesh_name, pos)],
            )
            for mat, (pos, nrm, faces, uv) in prims
        ]  # fmt: skip
        mesh_index[mesh_name] = g.mesh(mesh_name, ps, rigging.TARGETS.get(mesh_name, ()))
        mesh_node[mesh_name] = g.node(mesh_name, mesh=mesh_index[mesh_name], parent=root, skin=skin)

    if version == "1.0":
        g.uses("VRMC_vrm", "VRMC_materials_mtoon")
        g.doc["extensions"] = {
            "VRMC_vrm": {
                "specVersion": "1.0",
                "meta": {
                    "name": META_NAME,
                    "version": "1",
                    "authors": ["Tsuya"],
                    "licenseUrl": "https://vrm.dev/licenses/1.0/",
                    "avatarPermission": "everyone",
                    "commercialUsage": "corporation",
                    "creditNotation": "unnecessary",
                    "allowRedistribution": True,
                    "modification": "allowModificationRedistribution",
                },
                "humanoid": {"humanBones": {b: {"node": n} for b, n in bone_node.items()}},
                "expressions": rigging.expressions_v1(mesh_node, mat_index),
                "lookAt": rigging.look_at_v1(),
            }
        }
    else:
        g.uses("VRM", "KHR_materials_unlit")
        g.doc["extensions"] = {
            "VRM": {
                "exporterVersion": "tsuya-demo",
                "specVersion": "0.0",
                "meta": {
                    "title": META_NAME,
                    "version": "1",
                    "author": "Tsuya",
                    "allowedUserName": "Everyone",
                    "violentUssageName": "Disallow",
                    "sexualUssageName": "Disallow",
                    "commercialUssageName": "Allow",
                    "licenseName": "CC0",
                },
                "humanoid": {
                    "humanBones": [
                        {"bone": b, "node": n, "useDefaultValues": True}
                        for b, n in bone_node.items()
                    ]
                },
                "materialProperties": v0_props,
                "blendShapeMaster": rigging.blend_shapes_v0(mesh_index),
                "firstPerson": rigging.first_person_v0(bone_node["head"]),
            }
        }
    return g.to_bytes()


AVATAR_FILES = {"0.x": "avatar_vrm0.vrm", "1.0": "avatar_vrm1.vrm"}


def make_avatar_assets(out: Path) -> list[Path]:
    """Write avatar_vrm0.vrm and avatar_vrm1.vrm into `out`; returns their paths."""

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for version, name in AVATAR_FILES.items():
        write_bytes(out / name, build_avatar(version))
        paths.append(out / name)
    return paths

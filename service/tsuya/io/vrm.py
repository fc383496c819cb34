"""VRM avatars: which version, which way they face, their humanoid bones and their meta.

* Version: a `VRMC_vrm` extension is VRM 1.0, a `VRM` extension VRM 0.x, neither a
  plain glTF.
* Facing: VRM 0.x models face -Z ("VRM rules" of vrm-specification 0.0/README.md),
  VRM 1.0 models face +Z (VRMC_vrm-1.0/tpose.md, Definition 1.1), and so does glTF's
  convention for assets ("the front of an asset faces +Z"). Tsuya turns each mesh so that
  its face looks along +Z, where a camera at ry = 0 stands: 180 degrees about +Y for
  0.x, none otherwise (`facing_turn`).
* Humanoid bones: 0.x `humanoid.humanBones` is a list of {bone, node}; 1.0
  `humanoid.humanBones` a dict bone -> {node}. They are read in the rest pose as stored
  (each bone node's world position from the node tree; nothing is posed or skinned) and
  checked: a known bone name, a node that exists, no bone or node twice, and the bones
  both versions require (VRMC_vrm.humanoid.humanBones.schema.json `required`).
* Meta: the licence and rights fields a farm checks before it renders, under one set of
  names for both versions (`meta`), plus the file's own object (`raw`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import MeshError
from .gltf import GltfDocument, as_object

BONES = [
    "hips",
    "spine",
    "chest",
    "upperChest",
    "neck",
    "head",
    "leftEye",
    "rightEye",
    "jaw",
    "leftUpperLeg",
    "leftLowerLeg",
    "leftFoot",
    "leftToes",
    "rightUpperLeg",
    "rightLowerLeg",
    "rightFoot",
    "rightToes",
    "leftShoulder",
    "leftUpperArm",
    "leftLowerArm",
    "leftHand",
    "rightShoulder",
    "rightUpperArm",
    "rightLowerArm",
    "rightHand",
]
_FINGERS = [
    f"{side}{finger}{joint}"
    for side in ("left", "right")
    for finger, joints in (
        ("Thumb", ("Metacarpal", "Proximal", "Intermediate", "Distal")),
        ("Index", ("Proximal", "Intermediate", "Distal")),
        ("Middle", ("Proximal", "Intermediate", "Distal")),
        ("Ring", ("Proximal", "Intermediate", "Distal")),
        ("Little", ("Proximal", "Intermediate", "Distal")),
    )
    for joint in joints
]
KNOWN_BONES = frozenset(BONES + _FINGERS)  # 0.x and 1.0 names (0.x has ThumbIntermediate)
REQUIRED_BONES = [
    "hips",
    "spine",
    "head",
    "leftUpperLeg",
    "leftLowerLeg",
    "leftFoot",
    "rightUpperLeg",
    "rightLowerLeg",
    "rightFoot",
    "leftUpperArm",
    "leftLowerArm",
    "leftHand",
    "rightUpperArm",
    "rightLowerArm",
    "rightHand",
]


@dataclass
class VrmInfo:
    """What a VRM file says about itself: version ("0.x" or "1.0"), the meta under
    Tsuya's names (see `meta`), the file's own meta object, and the turn applied."""

    version: str
    meta: dict = field(default_factory=dict)
    raw_meta: dict = field(default_factory=dict)


def version(doc: GltfDocument) -> str | None:
    """ "1.0", "0.x" or None (plain glTF)."""
    if isinstance(doc.extension("VRMC_vrm"), dict):
        return "1.0"
    if isinstance(doc.extension("VRM"), dict):
        return "0.x"
    return None


def facing_turn(vrm_version: str | None) -> float:
    """Degrees about +Y that turn the file's front to +Z."""
    return 180.0 if vrm_version == "0.x" else 0.0


def _root(doc: GltfDocument, ver: str) -> tuple[dict, str]:
    return (
        (doc.extension("VRMC_vrm"), "extensions.VRMC_vrm")
        if ver == "1.0"
        else (
            doc.extension("VRM"),
            "extensions.VRM",
        )
    )


def bone_nodes(doc: GltfDocument, ver: str) -> dict[str, int]:
    """Humanoid bone name -> node index, checked (MeshError names the JSON path)."""
    f, name = doc.field, doc.path.name
    root, where = _root(doc, ver)
    hum = root.get("humanoid")
    if not isinstance(hum, dict):
        raise MeshError(f, f"{name}: {where}.humanoid is missing (a VRM needs its humanoid bones)")
    bones = hum.get("humanBones")
    n_nodes = len(doc.list("nodes"))
    pairs: list[tuple[object, object, str]] = []  # (bone, node, where) as the file gives them
    if ver == "1.0":
        if not isinstance(bones, dict):
            raise MeshError(f, f"{name}: {where}.humanoid.humanBones must be an object")
        for b, v in bones.items():
            pairs.append(
                (
                    b,
                    v.get("node") if isinstance(v, dict) else None,
                    f"{where}.humanoid.humanBones.{b}.node",
                )
            )
    else:
        if not isinstance(bones, list):
            raise MeshError(f, f"{name}: {where}.humanoid.humanBones must be a list")
        for i, v in enumerate(bones):
            v = v if isinstance(v, dict) else {}
            pairs.append((v.get("bone"), v.get("node"), f"{where}.humanoid.humanBones[{i}]"))
    out: dict[str, int] = {}
    by_node: dict[int, str] = {}
    for b, node, at in pairs:
        if not isinstance(b, str) or b not in KNOWN_BONES:
            raise MeshError(f, f"{name}: {at}: {b!r} is not a humanoid bone name")
        if b in out:
            raise MeshError(f, f"{name}: {at}: bone {b!r} is given twice")
        if isinstance(node, bool) or not isinstance(node, int) or not 0 <= node < n_nodes:
            raise MeshError(
                f,
                f"{name}: {at}: bone {b!r} names node {node!r}; the file has nodes 0..{n_nodes - 1}",
            )
        if node in by_node:
            raise MeshError(f, f"{name}: {at}: node {node} is both {by_node[node]!r} and {b!r}")
        out[b], by_node[node] = node, b
    missing = [b for b in REQUIRED_BONES if b not in out]
    if missing:
        raise MeshError(f, f"{name}: {where}.humanoid lacks required bones: {', '.join(missing)}")
    return out


def bone_positions(doc: GltfDocument, ver: str, world: list[np.ndarray]) -> dict[str, np.ndarray]:
    """Humanoid bone name -> (3,) float64 rest-pose world position (before any turn)."""
    out = {}
    for b, node in bone_nodes(doc, ver).items():
        p = np.asarray(world[node][:3, 3], dtype=np.float64)
        if not np.isfinite(p).all():
            raise MeshError(
                doc.field, f"{doc.path.name}: bone {b!r} (node {node}) has a non-finite position"
            )
        out[b] = p
    return out


_V0_COMMERCIAL: dict[object, str] = {"Allow": "allowed", "Disallow": "not allowed"}
_V0_REDISTRIBUTION = {"Redistribution_Prohibited": False, "Other": None}


def meta(doc: GltfDocument, ver: str) -> tuple[dict, dict]:
    """(meta under Tsuya's names, the file's meta object). Names: title, version, authors
    (list), contact, references (list), license (0.x licenseName / 1.0 licenseUrl),
    license_url, other_license_url, commercial_use, redistribution (True / False / None
    when the licence text decides), modification (1.0), avatar_permission, credit (1.0
    creditNotation), violent_use, sexual_use. Absent fields are None."""
    root, _ = _root(doc, ver)
    raw = as_object(root.get("meta"))
    g = raw.get
    if ver == "1.0":
        m = {
            "title": g("name"),
            "version": g("version"),
            "authors": list(g("authors") or []),
            "contact": g("contactInformation"),
            "references": list(g("references") or []),
            "copyright": g("copyrightInformation"),
            "license": g("licenseUrl"),
            "license_url": g("licenseUrl"),
            "other_license_url": g("otherLicenseUrl"),
            "commercial_use": g("commercialUsage", "personalNonProfit"),
            "redistribution": bool(g("allowRedistribution", False)),
            "modification": g("modification", "prohibited"),
            "avatar_permission": g("avatarPermission", "onlyAuthor"),
            "credit": g("creditNotation", "required"),
            "violent_use": bool(g("allowExcessivelyViolentUsage", False)),
            "sexual_use": bool(g("allowExcessivelySexualUsage", False)),
        }
    else:
        lic = g("licenseName")
        m = {
            "title": g("title"),
            "version": g("version"),
            "authors": [g("author")] if g("author") else [],
            "contact": g("contactInformation"),
            "references": [g("reference")] if g("reference") else [],
            "copyright": None,
            "license": lic,
            "license_url": None,
            "other_license_url": g("otherLicenseUrl") or None,
            "commercial_use": _V0_COMMERCIAL.get(
                g("commercialUssageName"), g("commercialUssageName")
            ),
            # the CC licences (and CC0) allow redistribution; the licence decides otherwise
            "redistribution": _V0_REDISTRIBUTION.get(lic, True) if lic else None,
            "modification": None,
            "avatar_permission": g("allowedUserName"),
            "credit": "required" if lic and lic.startswith("CC_BY") else None,
            "violent_use": g("violentUssageName") == "Allow" if g("violentUssageName") else None,
            "sexual_use": g("sexualUssageName") == "Allow" if g("sexualUssageName") else None,
        }
    return m, raw


def turn_y(points: np.ndarray, degrees: float) -> np.ndarray:
    """(n, 3) points (or vectors) turned `degrees` about +Y (exact for multiples of 90)."""
    d = float(degrees) % 360.0
    p = np.asarray(points, dtype=np.float64)
    if d == 0.0:
        return p
    exact = {90.0: (0.0, 1.0), 180.0: (-1.0, 0.0), 270.0: (0.0, -1.0)}
    c, s = exact.get(d, (np.cos(np.radians(d)), np.sin(np.radians(d))))
    out = p.copy()
    out[..., 0] = c * p[..., 0] + s * p[..., 2]
    out[..., 2] = -s * p[..., 0] + c * p[..., 2]
    return out

"""The demo avatar's skin and face, made by code: skin weights, a blink and a smile as
morph targets, and the expressions and lookAt that drive them, in both VRM versions.

* Skin: one joint per humanoid bone (proportions.BONES, in that order), inverse bind matrices
  from the bones' rest positions (no rotations). Limbs are weighted along their chains
  (hips-spine-chest up the torso, upper-lower-hand along each arm, upper-lower-foot down
  each leg, chest-neck-head up the neck), two bones blended smoothly over a few
  centimetres at each joint; the head, hair and lashes follow the head, each eye its eye
  bone (the lookAt is of type bone).
* Morph targets: each eye (its white and its iris, both primitives of EyeL / EyeR) has
  `blink` (its heights scaled to `BLINK_OPEN` toward the lash line: closed under the
  lash) and `smile` (scaled to `SMILE_OPEN`: half closed); the face has `smile` (the
  mouth's corners raised).
* Expressions: blink, blinkLeft, blinkRight (binary in 1.0, as Godette's 0.x blink_l /
  blink_r), happy (0.x joy: the face's and both eyes' smile; in 1.0 it blocks blink and
  blends lookAt), and two custom ones that bind materials: `blush` (the Skin base colour
  toward `BLUSH`) and `iris_up` (the Iris texture moved by `IRIS_SHIFT`).
* lookAt: the eye bones, with unequal range maps (LOOK_MAPS: degrees of the eyes at 90
  degrees of gaze) so that which map a direction uses shows.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..io.color import srgb_encode
from .proportions import BONES, EYE_WHITE_RADII, HEAD_C, HEAD_R, eye_frame

JOINTS = list(BONES)
BLINK_OPEN = 0.06
SMILE_OPEN = 0.45
LASH_LINE = EYE_WHITE_RADII[1] - 0.004  # the eye closes toward this height on its up axis
BLUSH = (1.0, 0.45, 0.45, 1.0)
IRIS_SHIFT = (0.0, -0.2)  # glTF UV offset (v down)
LOOK_MAPS = {"inner": (90.0, 8.0), "outer": (90.0, 12.0), "down": (90.0, 10.0), "up": (90.0, 6.0)}
LOOK_OFFSET = (0.0, 0.106, 0.1)  # from the head bone to between the eyes, facing +Z
TARGETS = {"Face": ["smile"], "EyeL": ["blink", "smile"], "EyeR": ["blink", "smile"]}


def _chain(t: np.ndarray, stops, bones, width: float) -> list[tuple[str, np.ndarray]]:
    """Weights of `bones` along a chain: bone k below stop k, blended across each stop."""
    t = np.asarray(t, dtype=np.float64)
    w = np.zeros((len(t), len(bones)))
    w[np.arange(len(t)), np.searchsorted(stops, t)] = 1.0
    for k, s in enumerate(stops):
        a = np.clip((t - (s - width)) / (2.0 * width), 0.0, 1.0)
        near = np.abs(t - s) < width
        w[near] = 0.0
        w[near, k] = 1.0 - a[near] * a[near] * (3.0 - 2.0 * a[near])
        w[near, k + 1] = 1.0 - w[near, k]
    return [(b, w[:, i]) for i, b in enumerate(bones)]


def _pack(n: int, parts: Sequence[tuple[np.ndarray, Sequence[tuple[str, Any]]]]):
    """(n, 4) joint indices, (n, 4) weights from (vertex mask, [(bone, weights)]) regions
    (a bone's weights: (n,) per vertex, or one number for all)."""
    full = np.zeros((n, len(JOINTS)))
    for mask, bw in parts:
        for b, w in bw:
            full[mask, JOINTS.index(b)] += w[mask] if np.ndim(w) else w
    order = np.argsort(-full, axis=1, kind="stable")[:, :4]
    weights = np.take_along_axis(full, order, axis=1)
    return np.where(weights > 0, order, 0).astype(np.uint16), weights.astype(np.float32)


def skin_weights(mesh: str, material: str, p: np.ndarray):
    """(joints, weights), each (n, 4), of a part's vertices `p` (+Z-facing positions)."""
    n = len(p)
    x, y = p[:, 0], p[:, 1]
    side = np.where(x >= 0, "left", "right")
    if mesh == "EyeL" or mesh == "EyeR":
        return _pack(n, [(np.ones(n, bool), [("leftEye" if mesh == "EyeL" else "rightEye", 1.0)])])
    if mesh != "Body":
        return _pack(n, [(np.ones(n, bool), [("head", 1.0)])])
    if material == "Cloth":
        torso = _chain(y, [0.92, 1.06], ["hips", "spine", "chest"], 0.05)
        return _pack(n, [(np.ones(n, bool), torso)])
    regions = []
    legs = y < 0.8
    arms = (y > 1.1) & (np.abs(x) >= 0.1)
    neck = ~legs & ~arms
    for sd in ("left", "right"):
        m = legs & (side == sd)
        regions.append(
            (m, _chain(-y, [-0.43, -0.07], [f"{sd}UpperLeg", f"{sd}LowerLeg", f"{sd}Foot"], 0.05))
        )
        m = arms & (side == sd)
        regions.append(
            (
                m,
                _chain(
                    np.abs(x), [0.38, 0.60], [f"{sd}UpperArm", f"{sd}LowerArm", f"{sd}Hand"], 0.04
                ),
            )
        )
    regions.append((neck, _chain(y, [1.22, 1.32], ["chest", "neck", "head"], 0.03)))
    return _pack(n, regions)


def inverse_binds(turn: np.ndarray) -> np.ndarray:
    """(J, 4, 4) inverse bind matrices: each bone's rest world translation undone."""
    out = np.tile(np.eye(4), (len(JOINTS), 1, 1))
    for j, b in enumerate(JOINTS):
        out[j, :3, 3] = -np.asarray(BONES[b][1]) * turn
    return out


def morph_targets(mesh: str, p: np.ndarray) -> list[np.ndarray]:
    """The part's morph target deltas (TARGETS[mesh] order), (n, 3) each, facing +Z."""
    if mesh in ("EyeL", "EyeR"):
        s, _, _, up = eye_frame(1 if mesh == "EyeL" else -1)
        h = (p - s) @ up
        # each height scaled toward the lash line: the eye closes under the lash
        return [
            ((LASH_LINE + (h - LASH_LINE) * k) - h)[:, None] * up for k in (BLINK_OPEN, SMILE_OPEN)
        ]
    if mesh == "Face":
        q = p - HEAD_C
        front = np.clip(q[:, 2] / HEAD_R, 0.0, 1.0) ** 4
        mouth = np.exp(-(((q[:, 1] + 0.05) / 0.018) ** 2))
        corners = np.minimum((q[:, 0] / 0.035) ** 2, 1.0)
        d = np.zeros_like(p)
        d[:, 1] = 0.008 * front * mouth * corners
        d[:, 2] = 0.002 * front * mouth * corners
        return [d]
    return []


def _v0_color(c) -> list[float]:
    return [float(x) for x in srgb_encode(np.asarray(c[:3], np.float64))] + [float(c[3])]


def expressions_v1(mesh_node: dict[str, int], material: dict[str, int]) -> dict:
    """`VRMC_vrm.expressions` (mesh_node: mesh name -> its node; material: name -> index)."""

    def bind(mesh, target, w=1.0):
        return {"node": mesh_node[mesh], "index": TARGETS[mesh].index(target), "weight": w}

    eyes = [bind("EyeL", "blink"), bind("EyeR", "blink")]
    return {
        "preset": {
            "blink": {"morphTargetBinds": eyes},
            "blinkLeft": {"isBinary": True, "morphTargetBinds": eyes[:1]},
            "blinkRight": {"isBinary": True, "morphTargetBinds": eyes[1:]},
            "happy": {
                "morphTargetBinds": [
                    bind("Face", "smile"), bind("EyeL", "smile"), bind("EyeR", "smile"),
                ],
                "overrideBlink": "block",
                "overrideLookAt": "blend",
            },
            "neutral": {},
        },
        "custom": {
            "blush": {
                "materialColorBinds": [
                    {"material": material["Skin"], "type": "color", "targetValue": list(BLUSH)}
                ]
            },
            "iris_up": {
                "textureTransformBinds": [
                    {"material": material["Iris"], "scale": [1.0, 1.0], "offset": list(IRIS_SHIFT)}
                ]
            },
        },
    }  # fmt: skip


def blend_shapes_v0(mesh_index: dict[str, int]) -> dict:
    """`VRM.blendShapeMaster` with the same expressions in 0.x terms (weights 0..100,
    Unity's sRGB colours, `_MainTex_ST` with v up)."""

    def bind(mesh, target, w=100.0):
        return {"mesh": mesh_index[mesh], "index": TARGETS[mesh].index(target), "weight": w}

    def group(name, preset, binds=(), values=(), binary=False):
        return {"name": name, "presetName": preset, "binds": list(binds),
                "materialValues": list(values), "isBinary": binary}  # fmt: skip

    sx, sy = 1.0, 1.0
    st = [sx, sy, IRIS_SHIFT[0], 1.0 - IRIS_SHIFT[1] - sy]  # three-vrm: oy' = 1 - oy - sy
    return {
        "blendShapeGroups": [
            group("Neutral", "neutral"),
            group("Blink", "blink", [bind("EyeL", "blink"), bind("EyeR", "blink")]),
            group("Blink_L", "blink_l", [bind("EyeL", "blink")], binary=True),
            group("Blink_R", "blink_r", [bind("EyeR", "blink")], binary=True),
            group("Joy", "joy", [bind("Face", "smile"), bind("EyeL", "smile"), bind("EyeR", "smile")]),
            group("blush", "unknown", values=[
                {"materialName": "Skin", "propertyName": "_Color", "targetValue": _v0_color(BLUSH)}
            ]),
            group("iris_up", "unknown", values=[
                {"materialName": "Iris", "propertyName": "_MainTex_ST", "targetValue": st}
            ]),
        ]
    }  # fmt: skip


def look_at_v1() -> dict:
    """`VRMC_vrm.lookAt`: the eye bones, LOOK_MAPS, LOOK_OFFSET."""
    m = {k: {"inputMaxValue": a, "outputScale": b} for k, (a, b) in LOOK_MAPS.items()}
    return {
        "type": "bone",
        "offsetFromHeadBone": list(LOOK_OFFSET),
        "rangeMapHorizontalInner": m["inner"],
        "rangeMapHorizontalOuter": m["outer"],
        "rangeMapVerticalDown": m["down"],
        "rangeMapVerticalUp": m["up"],
    }


def first_person_v0(head_node: int) -> dict:
    """`VRM.firstPerson`: the same lookAt in 0.x terms (Unity's z: the offset's z as is,
    turned by the reader; linear degree maps)."""

    def deg(k):
        a, b = LOOK_MAPS[k]
        return {"curve": [0, 0, 0, 1, 1, 1, 1, 0], "xRange": a, "yRange": b}

    return {
        "firstPersonBone": head_node,
        "firstPersonBoneOffset": dict(zip("xyz", LOOK_OFFSET)),
        "lookAtTypeName": "Bone",
        "lookAtHorizontalInner": deg("inner"),
        "lookAtHorizontalOuter": deg("outer"),
        "lookAtVerticalDown": deg("down"),
        "lookAtVerticalUp": deg("up"),
    }

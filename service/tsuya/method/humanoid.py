"""A humanoid pose as VRM defines it: normalised bone rotations, the named presets, the
rest-pose conversion onto a file's own bones, and the eye gaze (lookAt).

**Normalised rotations** (VRMC_vrm_animation-1.0/how_to_transform_human_pose.md;
three-vrm's `VRMHumanoidRig`). A pose gives each humanoid bone a rotation `N_b` in the
*normalised rig*: every bone at rest in the VRM T-pose with no rotation, the avatar facing
+Z, +Y up, +X its left. `N_b` is relative to the bone's humanoid parent (it turns with
it), so a bone's world rotation away from rest is `G_b = G_parent . N_b`. Onto the file's
own bones, whose rest rotations are arbitrary, a bone node with rest local rotation L,
whose parent node has the rest world rotation P, gets the local rotation

    L' = P^-1 . N_b . P . L                                     (`raw_local`)

(the spec's `L . W^-1 . N . W` with W = P . L, three-vrm's
`invParentWorldRotation * N * parentWorldRotation * boneRotation`). A bone the avatar
lacks (an optional one, such as upperChest) passes its rotation on to its children
(`carried`), as the document recommends; what has no bone below it is reported.

**VRM 0.x** files face -Z: rotations given in the +Z-facing rig turn onto a 0.x file by
conjugating with a half turn about +Y (`to_file`), which negates a quaternion's x and z,
as three-vrm's `createVRMAnimationClip` does for metaVersion '0'.

**Presets** (`PRESETS`; degrees, in the normalised rig):

* `rest`: nothing turned (the T-pose as stored);
* `a`: the A-pose of thumbnails: both upper arms lowered `A_POSE_ARMS` = 60 degrees from
  the horizontal (about +Z: left -60, right +60), elbows and hands straight;
* `relaxed`: standing at ease: upper arms lowered `RELAXED_ARMS` = 72 degrees, the
  elbows bent `RELAXED_ELBOWS` = 15 degrees forward (about +Y: left -15, right +15), the
  hands twisted `RELAXED_HANDS` = 10 degrees about their length (+X: the palms, which face
  the body once the arms are down, turn a little backward).

**LookAt** (VRMC_vrm-1.0/lookAt.md). Yaw and pitch are read in the lookAt space (the
head, offset by `offsetFromHeadBone`, with the head's rest world rotation taken out:
its axes are the model's at rest): yaw = atan2(x, z) (positive: toward +X, the avatar's
left), pitch = atan2(-y, sqrt(x^2 + z^2)) (positive: down). Each is clamped to the
range map's `inputMaxValue` and scaled to `outputScale` (`range_map`): degrees of the
eye bones (`eye_rotations`, the spec's table: inner / outer per eye and direction;
three-vrm swaps the vertical maps of the bone type, the spec is followed here) or
weights of the lookUp / lookDown / lookLeft / lookRight expressions
(`look_expressions`). An eye's normalised rotation is `Ry(yaw) . Rx(pitch)`
(Euler 'YXZ', three-vrm's `VRMLookAtBoneApplier`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from .angles import rot_y
from .rotation import fixed_xyz, yaw_pitch

# three-vrm VRMHumanBoneParentMap (from VRMC_vrm-1.0/humanoid.md): bone -> humanoid parent
PARENT: dict[str, str | None] = {
    "hips": None,
    "spine": "hips",
    "chest": "spine",
    "upperChest": "chest",
    "neck": "upperChest",
    "head": "neck",
    "leftEye": "head",
    "rightEye": "head",
    "jaw": "head",
    "leftUpperLeg": "hips",
    "leftLowerLeg": "leftUpperLeg",
    "leftFoot": "leftLowerLeg",
    "leftToes": "leftFoot",
    "rightUpperLeg": "hips",
    "rightLowerLeg": "rightUpperLeg",
    "rightFoot": "rightLowerLeg",
    "rightToes": "rightFoot",
    "leftShoulder": "upperChest",
    "leftUpperArm": "leftShoulder",
    "leftLowerArm": "leftUpperArm",
    "leftHand": "leftLowerArm",
    "rightShoulder": "upperChest",
    "rightUpperArm": "rightShoulder",
    "rightLowerArm": "rightUpperArm",
    "rightHand": "rightLowerArm",
}
for _side in ("left", "right"):
    for _finger, _joints in (
        ("Thumb", ("Metacarpal", "Proximal", "Distal")),
        ("Index", ("Proximal", "Intermediate", "Distal")),
        ("Middle", ("Proximal", "Intermediate", "Distal")),
        ("Ring", ("Proximal", "Intermediate", "Distal")),
        ("Little", ("Proximal", "Intermediate", "Distal")),
    ):
        _up = f"{_side}Hand"
        for _j in _joints:
            PARENT[f"{_side}{_finger}{_j}"] = _up
            _up = f"{_side}{_finger}{_j}"
# VRM 0.x (and 1.0-beta) name the thumb's joints Proximal, Intermediate, Distal; 1.0
# Metacarpal, Proximal, Distal (three-vrm VRMHumanoidLoaderPlugin's thumbBoneNameMap)
V0_THUMBS = {
    "leftThumbProximal": "leftThumbMetacarpal",
    "leftThumbIntermediate": "leftThumbProximal",
    "rightThumbProximal": "rightThumbMetacarpal",
    "rightThumbIntermediate": "rightThumbProximal",
}

EYES = ("leftEye", "rightEye")

A_POSE_ARMS = 60.0
RELAXED_ARMS = 72.0
RELAXED_ELBOWS = 15.0
RELAXED_HANDS = 10.0

PRESETS: dict[str, dict[str, np.ndarray]] = {
    "rest": {},
    "a": {
        "leftUpperArm": fixed_xyz(z=-A_POSE_ARMS),
        "rightUpperArm": fixed_xyz(z=A_POSE_ARMS),
    },
    "relaxed": {
        "leftUpperArm": fixed_xyz(z=-RELAXED_ARMS),
        "rightUpperArm": fixed_xyz(z=RELAXED_ARMS),
        "leftLowerArm": fixed_xyz(y=-RELAXED_ELBOWS),
        "rightLowerArm": fixed_xyz(y=RELAXED_ELBOWS),
        "leftHand": fixed_xyz(x=RELAXED_HANDS),
        "rightHand": fixed_xyz(x=RELAXED_HANDS),
    },
}

_HALF_TURN = rot_y(180.0)


def to_file(n: np.ndarray, version: str | None) -> np.ndarray:
    """A (3, 3) rotation of the +Z-facing normalised rig in the file's own frame: itself
    for VRM 1.0 and glTF, conjugated by a half turn about +Y for VRM 0.x (facing -Z)."""
    if version != "0.x":
        return n
    out: np.ndarray = _HALF_TURN @ n @ _HALF_TURN.T
    return out


def to_file_point(p: np.ndarray, version: str | None) -> np.ndarray:
    """A (3,) point or direction of the +Z-facing rig in the file's frame (0.x: x, z
    negated)."""
    p = np.asarray(p, dtype=np.float64)
    return p * np.array([-1.0, 1.0, -1.0]) if version == "0.x" else p


def raw_local(n: np.ndarray, parent_world: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(3, 3) `P^T . N . P . L`: the bone node's local rotation giving normalised rotation
    `n` (file frame), with P its parent node's rest world rotation and L its own rest
    local rotation."""
    out: np.ndarray = parent_world.T @ n @ parent_world @ local
    return out


T = TypeVar("T")


def v1_names(bones: dict[str, T], version: str | None) -> dict[str, T]:
    """Humanoid bone name -> value with VRM 1.0 names (the 0.x thumbs renamed)."""
    if version == "0.x" or any(b.endswith("ThumbIntermediate") for b in bones):
        return {V0_THUMBS.get(b, b): v for b, v in bones.items()}
    return dict(bones)


def carried(
    rotations: dict[str, np.ndarray], present: Iterable[str]
) -> tuple[dict[str, np.ndarray], list[str]]:
    """(rotations onto the bones in `present`, bones whose rotation reached none; VRM 1.0
    names). A missing bone's rotation is applied to its nearest present descendants
    before their own (`N_child' = N_missing . N_child`), so they turn as the full
    skeleton would. Bones not in the humanoid hierarchy count as lost."""
    have = set(present)
    out: dict[str, np.ndarray] = {}
    lost = [b for b in rotations if b not in PARENT]
    children: dict[str, list[str]] = {}
    for b, p in PARENT.items():
        if p is not None:
            children.setdefault(p, []).append(b)

    def reach(b: str) -> list[str]:
        if b in have:
            return [b]
        return [d for c in children.get(b, []) for d in reach(c)]

    for b in [b for b in PARENT if b in rotations]:  # parents first
        n = rotations[b]
        targets = reach(b)
        if not targets:
            lost.append(b)
        for t in targets:
            out[t] = out[t] @ n if t in out else n
    return out, lost


@dataclass(frozen=True)
class RangeMap:
    """VRM lookAt range map: |angle| clamped to input_max (degrees), scaled to output."""

    input_max: float = 90.0
    output: float = 10.0

    def __call__(self, value: float) -> float:
        m = max(self.input_max, 1e-3)  # lookAt.md: inputMaxValue 0 -> max(0.001, .)
        return min(abs(value), m) / m * self.output


@dataclass(frozen=True)
class LookAtMaps:
    """The four range maps of a VRM lookAt (rangeMapHorizontalInner, ...Outer,
    ...VerticalDown, ...VerticalUp)."""

    inner: RangeMap
    outer: RangeMap
    down: RangeMap
    up: RangeMap


def yaw_pitch_toward(d: Iterable[float]) -> tuple[float, float]:
    """(yaw, pitch) degrees of a direction `d` in lookAt space (+Z forward): lookAt.md's
    CalcYawPitch, yaw = atan2(x, z), pitch = atan2(-y, sqrt(x^2 + z^2))."""
    x, y, z = (float(c) for c in d)
    return float(np.degrees(np.arctan2(x, z))), float(np.degrees(np.arctan2(-y, np.hypot(x, z))))


def eye_rotations(yaw: float, pitch: float, maps: LookAtMaps) -> dict[str, np.ndarray]:
    """Normalised (3, 3) rotations of leftEye and rightEye for a gaze (lookAt.md, "Apply
    Yaw and Pitch to bone"): yaw > 0 (left) turns the left eye by its outer map and the
    right eye by its inner one, yaw < 0 the other way; pitch > 0 (down) by the down map,
    pitch < 0 by the up map."""
    p = maps.down(pitch) if pitch > 0 else -maps.up(pitch)
    left = maps.outer(yaw) if yaw > 0 else -maps.inner(yaw)
    right = maps.inner(yaw) if yaw > 0 else -maps.outer(yaw)
    return {"leftEye": yaw_pitch(left, p), "rightEye": yaw_pitch(right, p)}


def look_expressions(yaw: float, pitch: float, maps: LookAtMaps) -> dict[str, float]:
    """Weights of lookLeft, lookRight, lookDown, lookUp for a gaze (lookAt.md, "Apply Yaw
    and Pitch to expression": horizontal by the outer map)."""
    h, v = maps.outer(yaw), (maps.down(pitch) if pitch > 0 else maps.up(pitch))
    return {
        "lookLeft": h if yaw > 0 else 0.0,
        "lookRight": h if yaw < 0 else 0.0,
        "lookDown": v if pitch > 0 else 0.0,
        "lookUp": v if pitch < 0 else 0.0,
    }

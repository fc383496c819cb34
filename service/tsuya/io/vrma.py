"""VRM Animation files (.vrma, `VRMC_vrm_animation` 1.0): one pose at a time in seconds.

A .vrma is a GLB whose `VRMC_vrm_animation` extension maps nodes to humanoid bones,
expressions and a lookAt node; its first animation moves them (VRMC_vrm_animation-1.0
README). It is read as three-vrm's VRMAnimationLoaderPlugin reads it:

* a humanoid bone's rotation channel, sampled at t, becomes the normalised rotation
  `N = P . q . B^-1`, with B the bone's rest world rotation in the file and P its nearest
  humanoid parent's (or, for the hips, the hips' parent node's);
* the hips' translation channel becomes a position in the file's world
  (`hipsParentWorld . v`), later scaled by the avatar's rest hips height over the
  animation's (`rest_hips_y`), as createVRMAnimationClip does; translations of other
  bones are not allowed by the spec and are ignored;
* an expression node's translation x is its weight, clamped to [0, 1] (the spec);
* the lookAt node's rotation is the gaze: yaw and pitch of its Euler angles in the order
  'YXZ' ("Extrinsic ZXY", VRMLookAtQuaternionProxy).

Rotations come in the animation's +Z-facing normalised rig (VRM 1.0's T-pose frame);
`tsuya.method.humanoid.to_file` turns them onto a VRM 0.x avatar. Samplers interpolate
as glTF 2.0 says: STEP, LINEAR (rotations by slerp) and CUBICSPLINE (Hermite, with the
in- and out-tangents stored around each value); a time before the first key takes the
first value, after the last key the last.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SpecError
from ..method.humanoid import PARENT
from ..method.rotation import quat_matrix, rotation_part, slerp, yaw_pitch_of
from . import accessors
from .gltf import as_object, read_document
from .references import References

SPEC_VERSIONS = ("1.0", "1.0-draft")


@dataclass
class VrmaPose:
    """A .vrma sampled at one time. rotations: bone -> (3, 3) normalised rotation (VRM
    1.0 names, +Z-facing rig), only the bones the animation moves; hips: (3,) the hips'
    animated world position or None; rest_hips_y: the animation's rest hips height;
    expressions: name -> weight; look_at: (yaw, pitch) degrees or None; duration: seconds
    of the animation."""

    rotations: dict[str, np.ndarray]
    hips: np.ndarray | None
    rest_hips_y: float
    expressions: dict[str, float]
    look_at: tuple[float, float] | None
    duration: float


def _node_map(ext: dict, what: str) -> dict[int, str]:
    """node -> humanoid bone ("bones") or expression name ("expressions")."""
    sub = ext.get("humanoid" if what == "bones" else "expressions")
    sub = sub if isinstance(sub, dict) else {}
    groups = [sub.get("humanBones")] if what == "bones" else [sub.get("preset"), sub.get("custom")]
    out = {}
    for g in groups:
        for name, v in (g if isinstance(g, dict) else {}).items():
            if isinstance(v, dict) and isinstance(v.get("node"), int):
                out[v["node"]] = name
    return out


def sample(times: np.ndarray, values: np.ndarray, mode: str, t: float, rotation: bool):
    """The channel's (k,) value at time t (glTF 2.0 "Interpolation")."""
    n = len(times)
    cubic = mode == "CUBICSPLINE"
    v = values.reshape(n, 3, -1)[:, 1] if cubic else values
    if t <= times[0] or n == 1:
        out = v[0]
    elif t >= times[-1]:
        out = v[-1]
    else:
        i = int(np.searchsorted(times, t, side="right")) - 1
        td = float(times[i + 1] - times[i])
        u = (t - times[i]) / td
        if mode == "STEP":
            out = v[i]
        elif cubic:
            trip = values.reshape(n, 3, -1)
            b, a = trip[i, 2], trip[i + 1, 0]
            out = (
                (2 * u**3 - 3 * u**2 + 1) * v[i]
                + (u**3 - 2 * u**2 + u) * td * b
                + (-2 * u**3 + 3 * u**2) * v[i + 1]
                + (u**3 - u**2) * td * a
            )
        elif rotation:
            out = slerp(v[i], v[i + 1], u)
        else:
            out = v[i] + u * (v[i + 1] - v[i])
    out = np.asarray(out, dtype=np.float64)
    return out / np.linalg.norm(out) if rotation else out


def read_vrma(
    path: Path, time: float, field: str = "pose.vrma", refs: References | None = None
) -> VrmaPose:
    """The pose of the .vrma at `path` at `time` seconds (see the module docstring); the
    files it names are read through `refs` (io/references.py: confined in the service).
    Errors name `field` (a file that is not a VRM Animation) or `pose.time` (past its
    end)."""
    doc = read_document(Path(path), "glb", field, refs)
    name = Path(path).name
    ext = doc.extension("VRMC_vrm_animation")
    if not isinstance(ext, dict) or not doc.uses("VRMC_vrm_animation"):
        raise SpecError(field, f"{name} is not a VRM Animation (no VRMC_vrm_animation)")
    if ext.get("specVersion") not in SPEC_VERSIONS:
        raise SpecError(
            field, f"{name}: VRMC_vrm_animation specVersion {ext.get('specVersion')!r} is not 1.0"
        )
    animations = doc.list("animations")
    if not animations:
        raise SpecError(field, f"{name} has no animation")
    world = np.asarray(doc.node_world(), dtype=np.float64).reshape(-1, 4, 4)
    n_nodes = len(world)
    parent = np.full(n_nodes, -1, np.int64)
    for i, nd in enumerate(doc.list("nodes")):
        for c in nd.get("children", []) or []:
            parent[c] = i
    bones = _node_map(ext, "bones")  # node -> bone
    bone_node = {b: n for n, b in bones.items() if 0 <= n < n_nodes}
    exprs = _node_map(ext, "expressions")
    look = as_object(ext.get("lookAt"))
    look_node = look.get("node")
    rot = {b: rotation_part(world[n][:3, :3]) for b, n in bone_node.items()}
    hips = bone_node.get("hips")
    hips_parent = world[parent[hips]] if hips is not None and parent[hips] >= 0 else np.eye(4)
    rest_hips_y = float(world[hips][1, 3]) if hips is not None else 0.0

    anim = animations[0]
    samplers = anim.get("samplers") or []
    channels = []
    duration = 0.0
    for c_i, ch in enumerate(anim.get("channels") or []):
        tgt = ch.get("target") or {}
        s = ch.get("sampler")
        if not isinstance(s, int) or not 0 <= s < len(samplers):
            raise SpecError(field, f"{name}: animations[0].channels[{c_i}] names no sampler")
        smp = samplers[s]
        where = f"{name}: animations[0].samplers[{s}]"
        times = accessors.read(doc, smp.get("input"), f"{where}.input")[:, 0]
        values = accessors.read(doc, smp.get("output"), f"{where}.output")
        mode = smp.get("interpolation", "LINEAR")
        k = 3 if mode == "CUBICSPLINE" else 1
        if len(times) == 0 or len(values) != k * len(times) or np.any(np.diff(times) < 0):
            raise SpecError(field, f"{where}: its keys and values do not match")
        if not (np.isfinite(times).all() and np.isfinite(values).all()):
            raise SpecError(field, f"{where} has non-finite keys or values")
        duration = max(duration, float(times[-1]))
        channels.append((tgt.get("node"), tgt.get("path"), times, values, mode))
    if time > duration + 1e-9:  # the last key's own time, written in decimal, is inside
        raise SpecError(
            "pose.time", f"{time:g} s is past the end of {name}'s animation ({duration:g} s)"
        )

    rotations: dict[str, np.ndarray] = {}
    weights: dict[str, float] = {}
    hips_pos = None
    gaze = None
    for node, path_, times, values, mode in channels:
        if node in bones and path_ == "rotation":
            b = bones[node]
            if b in ("leftEye", "rightEye"):
                continue  # the spec: the eyes are the lookAt's
            q = sample(times, values, mode, time, rotation=True)
            p = _parent_rotation(b, rot, hips_parent)
            rotations[b] = p @ quat_matrix(q) @ rot[b].T
        elif node in bones and path_ == "translation" and bones[node] == "hips":
            v = sample(times, values, mode, time, rotation=False)
            hips_pos = (hips_parent @ np.append(v, 1.0))[:3]
        elif node in exprs and path_ == "translation":
            v = sample(times, values, mode, time, rotation=False)
            weights[exprs[node]] = float(np.clip(v[0], 0.0, 1.0))
        elif node == look_node and path_ == "rotation":
            gaze = yaw_pitch_of(quat_matrix(sample(times, values, mode, time, rotation=True)))
    return VrmaPose(rotations, hips_pos, rest_hips_y, weights, gaze, duration)


def _parent_rotation(bone: str, rot: dict, hips_parent: np.ndarray) -> np.ndarray:
    p = PARENT.get(bone)
    while p is not None and p not in rot:
        p = PARENT.get(p)
    return rot[p] if p is not None else rotation_part(hips_parent[:3, :3])

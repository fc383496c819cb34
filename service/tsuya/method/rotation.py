"""Rotations for posing: quaternions as glTF stores them, rotation matrices, Euler angles.

Quaternions are (..., 4) float64 `[x, y, z, w]` (glTF 2.0 "Transformations"), matrices
(3, 3) float64 acting on column vectors, right-handed, angles in degrees. The Euler
orders are the two the avatar conventions use:

* `fixed_xyz(x, y, z)`: about the fixed X, then Y, then Z axes, `Rz . Ry . Rx` (a pose's
  per-bone rotation in the job);
* `yaw_pitch(yaw, pitch)`: `Ry(yaw) . Rx(pitch)`, three.js's Euler order 'YXZ' with no
  roll, which VRM's lookAt (VRMC_vrm-1.0/lookAt.md: yaw about Y, pitch about X) and
  VRMC_vrm_animation's lookAt node ("Extrinsic ZXY", the same order) use; `yaw_pitch_of`
  is its inverse (three.js `Euler.setFromRotationMatrix(m, 'YXZ')`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ..constants import EULER_GIMBAL, SLERP_LINEAR
from .angles import rot_x, rot_y
from .vectors import FloatArray, normalize


def rot_z(deg: float) -> FloatArray:
    """(3, 3) rotation about +Z by `deg` degrees (right-handed)."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def quat_matrix(q: npt.ArrayLike) -> FloatArray:
    """(..., 3, 3) rotation of (..., 4) quaternions [x, y, z, w] (normalised here; a zero
    quaternion gives the identity)."""
    qa = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(qa, axis=-1, keepdims=True)
    qa = np.where(n > 0, normalize(qa), np.array([0.0, 0.0, 0.0, 1.0]))
    x, y, z, w = np.moveaxis(qa, -1, 0)
    m = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )  # fmt: skip
    matrices: FloatArray = m.reshape(qa.shape[:-1] + (3, 3))
    return matrices


def matrix_quat(m: npt.ArrayLike) -> FloatArray:
    """(4,) quaternion [x, y, z, w] with w >= 0 of a (3, 3) rotation (Shepperd's method)."""
    r = np.asarray(m, dtype=np.float64)
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + r[i, i] - r[j, j] - r[k, k], 0.0))
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i] = s / 4
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
    qa = np.asarray(q, dtype=np.float64)
    return -qa if qa[3] < 0 else qa


def slerp(q0: npt.ArrayLike, q1: npt.ArrayLike, t: float) -> FloatArray:
    """(4,) spherical linear interpolation from q0 to q1 along the shorter arc (glTF 2.0
    "Interpolation": LINEAR rotation channels)."""
    a = normalize(q0)
    b = normalize(q1)
    d = float(np.dot(a, b))
    if d < 0.0:
        b, d = -b, -d
    if d > 1.0 - SLERP_LINEAR:
        return normalize(a + t * (b - a))
    th = np.arccos(min(d, 1.0))
    out: FloatArray = (np.sin((1.0 - t) * th) * a + np.sin(t * th) * b) / np.sin(th)
    return out


def fixed_xyz(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> FloatArray:
    """(3, 3) rotation by `x` degrees about the fixed X axis, then `y` about Y, then `z`
    about Z: `Rz(z) . Ry(y) . Rx(x)`."""
    return rot_z(z) @ rot_y(y) @ rot_x(x)


def yaw_pitch(yaw: float, pitch: float) -> FloatArray:
    """(3, 3) `Ry(yaw) . Rx(pitch)`: +Z turned `pitch` degrees toward -Y (down), then
    `yaw` about +Y (toward +X)."""
    return rot_y(yaw) @ rot_x(pitch)


def yaw_pitch_of(m: npt.ArrayLike) -> tuple[float, float]:
    """(yaw, pitch) degrees of a rotation read in the Euler order 'YXZ' (the roll about Z
    dropped), as three.js `Euler.setFromRotationMatrix(m, 'YXZ')` gives y and x."""
    r = np.asarray(m, dtype=np.float64)
    pitch = np.arcsin(-np.clip(r[1, 2], -1.0, 1.0))
    if abs(r[1, 2]) < EULER_GIMBAL:
        yaw = np.arctan2(r[0, 2], r[2, 2])
    else:
        yaw = np.arctan2(-r[2, 0], r[0, 0])
    return float(np.degrees(yaw)), float(np.degrees(pitch))


def rotation_part(m: npt.ArrayLike) -> FloatArray:
    """(..., 3, 3) the rotation of (..., 3, 3) linear maps (the polar decomposition's
    orthogonal factor, with a reflection's sign moved into the scale): what a node's world
    matrix turns by, scale and shear aside."""
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=np.float64))
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, -1] *= d[..., None]
    result: FloatArray = u @ vt
    return result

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

from .angles import rot_x, rot_y


def rot_z(deg: float) -> np.ndarray:
    """(3, 3) rotation about +Z by `deg` degrees (right-handed)."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def quat_matrix(q) -> np.ndarray:
    """(..., 3, 3) rotation of (..., 4) quaternions [x, y, z, w] (normalised here; a zero
    quaternion gives the identity)."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(n > 0, q / np.where(n > 0, n, 1.0), np.array([0.0, 0.0, 0.0, 1.0]))
    x, y, z, w = np.moveaxis(q, -1, 0)
    m = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )  # fmt: skip
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_quat(m) -> np.ndarray:
    """(4,) quaternion [x, y, z, w] with w >= 0 of a (3, 3) rotation (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 0.0))
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = s / 4
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q, dtype=np.float64)
    return -q if q[3] < 0 else q


def slerp(q0, q1, t: float) -> np.ndarray:
    """(4,) spherical linear interpolation from q0 to q1 along the shorter arc (glTF 2.0
    "Interpolation": LINEAR rotation channels)."""
    a = np.asarray(q0, dtype=np.float64) / np.linalg.norm(q0)
    b = np.asarray(q1, dtype=np.float64) / np.linalg.norm(q1)
    d = float(np.dot(a, b))
    if d < 0.0:
        b, d = -b, -d
    if d > 1.0 - 1e-12:
        q = a + t * (b - a)
        return q / np.linalg.norm(q)
    th = np.arccos(min(d, 1.0))
    return (np.sin((1.0 - t) * th) * a + np.sin(t * th) * b) / np.sin(th)


def fixed_xyz(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    """(3, 3) rotation by `x` degrees about the fixed X axis, then `y` about Y, then `z`
    about Z: `Rz(z) . Ry(y) . Rx(x)`."""
    return rot_z(z) @ rot_y(y) @ rot_x(x)


def yaw_pitch(yaw: float, pitch: float) -> np.ndarray:
    """(3, 3) `Ry(yaw) . Rx(pitch)`: +Z turned `pitch` degrees toward -Y (down), then
    `yaw` about +Y (toward +X)."""
    return rot_y(yaw) @ rot_x(pitch)


def yaw_pitch_of(m) -> tuple[float, float]:
    """(yaw, pitch) degrees of a rotation read in the Euler order 'YXZ' (the roll about Z
    dropped), as three.js `Euler.setFromRotationMatrix(m, 'YXZ')` gives y and x."""
    m = np.asarray(m, dtype=np.float64)
    pitch = np.arcsin(-np.clip(m[1, 2], -1.0, 1.0))
    if abs(m[1, 2]) < 0.9999999:
        yaw = np.arctan2(m[0, 2], m[2, 2])
    else:
        yaw = np.arctan2(-m[2, 0], m[0, 0])
    return float(np.degrees(yaw)), float(np.degrees(pitch))


def rotation_part(m) -> np.ndarray:
    """(..., 3, 3) the rotation of (..., 3, 3) linear maps (the polar decomposition's
    orthogonal factor, with a reflection's sign moved into the scale): what a node's world
    matrix turns by, scale and shear aside."""
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=np.float64))
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, -1] *= d[..., None]
    return u @ vt

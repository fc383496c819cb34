"""Angles and directions, with the conventions of METHOD.md.

`dir(rx, ry) = Ry(ry) . Rx(rx) . (0, 0, 1) = (cos rx sin ry, -sin rx, cos rx cos ry)`:
start at +Z, rotate about X, then about Y. rx > 0 tilts the direction toward -Y.
All angles are degrees; vectors are float64.
"""

from __future__ import annotations

from typing import overload

import numpy as np
import numpy.typing as npt

from ..constants import POLE_EPS
from .vectors import FloatArray


@overload
def wrap(a: float) -> float: ...
@overload
def wrap(a: FloatArray) -> FloatArray | float: ...
def wrap(a: npt.ArrayLike) -> FloatArray | float:
    """Wrap degrees into [-180, 180): `a - 360 floor((a + 180) / 360)`. A scalar (a 0-d
    array included) gives a float, an array an array."""
    a = np.asarray(a, dtype=np.float64)
    out = a - 360.0 * np.floor((a + 180.0) / 360.0)
    # Floating error: (a + 180) / 360 can round up to an integer for a just below
    # 180 (giving out just below -180), or out can land exactly on 180.
    out = np.where(out < -180.0, out + 360.0, out)
    out = np.where(out >= 180.0, out - 360.0, out)
    return out if out.ndim else float(out)


def rot_x(deg: float) -> FloatArray:
    """(3, 3) rotation about +X by `deg` degrees (right-handed)."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def rot_y(deg: float) -> FloatArray:
    """(3, 3) rotation about +Y by `deg` degrees (right-handed)."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


def rotation(rx: float, ry: float) -> FloatArray:
    """(3, 3) `Ry(ry) . Rx(rx)`: maps +Z to `direction(rx, ry)`.

    Used as the camera-to-world rotation of a camera at angles (rx, ry): its up
    vector is continuous through the poles, so no look-at degenerates.
    """
    return rot_y(ry) @ rot_x(rx)


def direction(rx: npt.ArrayLike, ry: npt.ArrayLike) -> FloatArray:
    """Unit vector(s) `dir(rx, ry)`; broadcasts, shape (..., 3) float64."""
    x, y = np.broadcast_arrays(
        np.radians(np.asarray(rx, dtype=np.float64)), np.radians(np.asarray(ry, dtype=np.float64))
    )
    return np.stack([np.cos(x) * np.sin(y), -np.sin(x), np.cos(x) * np.cos(y)], axis=-1)


def angles(d: npt.ArrayLike, prev_ry: float | None = None) -> tuple[float, float]:
    """Angles (rx, ry) of a direction `d` (normalised here).

    `rx = asin(-d.y)`, `ry = atan2(d.x, d.z)`. At a pole (|d.y| within 1e-9 of 1)
    ry is undefined: `prev_ry` is kept (a sequence passes the previous frame's ry),
    else 0.
    """
    v = np.asarray(d, dtype=np.float64)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0.0:
        raise ValueError("direction must be a finite non-zero vector")
    v = v / n
    y = float(np.clip(v[1], -1.0, 1.0))
    rx = float(np.degrees(np.arcsin(-y)))
    if abs(abs(y) - 1.0) <= POLE_EPS:
        return (90.0 if y < 0 else -90.0), (prev_ry if prev_ry is not None else 0.0)
    ry = float(np.degrees(np.arctan2(v[0], v[2])))
    return rx, ry


def relative(view: tuple[float, float], light: tuple[float, float]) -> tuple[float, float]:
    """Relative rotation (drx, dry) of the light against the view, each wrapped to [-180, 180)."""
    return wrap(light[0] - view[0]), wrap(light[1] - view[1])

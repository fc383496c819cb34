"""Vectors: the float64 array type of method/ and the one normalisation, with its guard.

`FloatArray` is what method/ computes in (float64; shapes in each function's docstring).
`normalize(v)` is `v / |v|` along the last axis with one guard: a zero vector stays zero
(its length is taken as 1), so no NaN comes out of a normalisation. Where a caller needs a
threshold (a normal too short to trust), it compares the length itself and picks its
fallback (method/normals.py, method/aim.py).
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import numpy.typing as npt

FloatArray: TypeAlias = npt.NDArray[np.float64]
IntArray: TypeAlias = npt.NDArray[np.int64]
BoolArray: TypeAlias = npt.NDArray[np.bool_]


def normalize(v: npt.ArrayLike) -> FloatArray:
    """(..., k) float64 unit vectors along the last axis of `v`; a zero vector stays zero."""
    a = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    out: FloatArray = a / np.where(n > 0, n, 1.0)
    return out

"""Pseudo normals `N* = normalize(g(p))` and their blend with the model normal.

g(p) is a proxy's vector (method/proxies.py: `p - O` for the paper's sphere; the GL
pass uploads it per vertex with `proxies.gl_offsets`).
`Nb = normalize(gamma N* + (1 - gamma) N)`. Degenerate cases fall back to N:
|g(p)| tiny (p at O, or on a capsule's segment) or the blend nearly zero (N* close to -N
with gamma near 0.5). The GL shader (shaders/shade.frag) applies the same thresholds
(tsuya.constants).

`lookup` is a layer's environment lookup direction from these, the one formula the
reference (method/reference.py) and the aim solver (method/aim.py) share.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ..constants import BLEND_MIN, PSEUDO_MIN
from .vectors import FloatArray, normalize


def blend(n: npt.ArrayLike, p_minus_o: npt.ArrayLike, gamma: float) -> FloatArray:
    """Blended normals (..., 3) float64 from unit model normals n and p - O vectors."""
    nv = np.asarray(n, dtype=np.float64)
    if gamma <= 0.0:
        return nv
    po = np.asarray(p_minus_o, dtype=np.float64)
    plen = np.linalg.norm(po, axis=-1, keepdims=True)
    ns = np.where(plen > PSEUDO_MIN, normalize(po), nv)
    b = gamma * ns + (1.0 - gamma) * nv
    blen = np.linalg.norm(b, axis=-1, keepdims=True)
    return np.where(blen > BLEND_MIN, normalize(b), nv)


def reflect(i: FloatArray, n: FloatArray) -> FloatArray:
    """GLSL reflect: `i - 2 dot(n, i) n` on (..., 3) arrays."""
    out: FloatArray = i - 2.0 * np.sum(n * i, axis=-1, keepdims=True) * n
    return out


def lookup(
    n: FloatArray,
    i: FloatArray,
    pseudo: FloatArray,
    gamma: float,
    mode: str,
    space: str,
    rot: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """A layer's lookup of k samples: (Nb, d), each (k, 3) float64.

    n (k, 3): unit model normals, view space; i (k, 3): eye-to-point directions, view
    space; pseudo (k, 3): the proxy vectors g(p) in view space (any length); gamma: the
    blend; mode: "reflect" (d from `R = reflect(I, Nb)`) or "normal" (`R = Nb`); space:
    "view" (d = R) or "world" (d = rot R); rot (3, 3): the camera-to-world rotation.
    Nb is the blended normal; d is the direction the environment is looked up in."""
    nb = blend(n, pseudo, gamma)
    if mode == "reflect":
        r = reflect(i, nb)
    elif mode == "normal":
        r = nb
    else:
        raise ValueError(f"layer lookup must be 'reflect' or 'normal', not {mode!r}")
    if space == "view":
        return nb, r
    if space == "world":
        d: FloatArray = r @ np.asarray(rot, dtype=np.float64).T  # (rot R^T)^T
        return nb, d

    raise ValueError(f"layer space must be 'view' or 'world', not {space!r}")

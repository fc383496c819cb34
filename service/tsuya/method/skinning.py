"""Linear blend skinning and morph targets, as glTF 2.0 defines them ("Skins", "Morph
Targets"), in float64.

* Node transforms: `world_i = world_parent(i) . local_i`, parents first (`world_matrices`).
* Joint matrices: `M_j = world(joint_j) . inverseBindMatrix_j` (`joint_matrices`); the
  skinned mesh's own node transform is not applied (the glTF spec: "only the joint
  transforms are applied to the skinned mesh; the transform of the skinned mesh node
  MUST be ignored").
* A vertex with joints `j_k` and weights `w_k` (any number of sets, JOINTS_n/WEIGHTS_n,
  renormalised to sum 1 here: quantised weights rarely sum to 1 exactly) moves by the
  blended matrix `A = sum_k w_k M_jk` (`blend`): `p' = A p`. Its normal moves by the
  inverse transpose of A's linear part, `n' ~ A^-T n`, computed as the cofactor matrix
  times sign(det A) (the same direction where A is invertible, and defined where a blend
  has collapsed it), then normalised.
* Morph targets add weighted deltas to the base attribute before skinning:
  `p = p0 + sum_t w_t dp_t` (`morph`); normals the same, renormalised after.

Shapes: positions (n, 3), joints (n, k) int64 indices into the joint matrices, weights
(n, k), matrices (J, 4, 4); everything float64.
"""

from __future__ import annotations

from typing import overload

import numpy as np
import numpy.typing as npt

from ..constants import DIRECTION_MIN
from .vectors import FloatArray


def trs(t: npt.ArrayLike, r: npt.ArrayLike, s: npt.ArrayLike) -> FloatArray:
    """(4, 4) `T . R . S` from a translation (3,), rotation (3, 3) and scale (3,)."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(r, dtype=np.float64) * np.asarray(s, dtype=np.float64)[None, :]
    m[:3, 3] = t
    return m


def world_matrices(local: np.ndarray, parent: np.ndarray) -> np.ndarray:
    """(n, 4, 4) world matrices of n nodes from their (n, 4, 4) local matrices and (n,)
    parent indices (-1 for a root). The tree must be acyclic (io/gltf.py checks it)."""
    n = len(local)
    world = np.empty_like(np.asarray(local, dtype=np.float64))
    done = np.zeros(n, bool)
    for i in range(n):
        chain, j = [], i
        while j != -1 and not done[j]:
            chain.append(j)
            j = int(parent[j])
        m = np.eye(4) if j == -1 else world[j]
        for k in reversed(chain):
            m = m @ local[k]
            world[k] = m
            done[k] = True
    return world


def joint_matrices(
    world: np.ndarray, joints: npt.ArrayLike, inverse_bind: np.ndarray
) -> FloatArray:
    """(J, 4, 4) `world[joints[j]] . inverse_bind[j]`."""
    m: FloatArray = np.einsum(
        "jab,jbc->jac", world[np.asarray(joints, dtype=np.int64)], inverse_bind
    )
    return m


def normalized_weights(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((n, k) weights scaled to sum 1 per vertex, (n,) bool: vertices whose weights sum
    to zero, left all zero)."""
    w = np.asarray(weights, dtype=np.float64)
    total = w.sum(axis=1)
    empty = total <= 0.0
    out = np.divide(w, total[:, None], out=np.zeros_like(w), where=~empty[:, None])
    return out, empty


@overload
def blend(
    positions: np.ndarray,
    normals: np.ndarray,
    joints: np.ndarray,
    weights: np.ndarray,
    matrices: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]: ...
@overload
def blend(
    positions: np.ndarray,
    normals: None,
    joints: np.ndarray,
    weights: np.ndarray,
    matrices: np.ndarray,
) -> tuple[np.ndarray, None]: ...
def blend(
    positions: np.ndarray,
    normals: np.ndarray | None,
    joints: np.ndarray,
    weights: np.ndarray,
    matrices: np.ndarray,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Skinned (positions, normals) (n, 3): each vertex through `sum_k w_k M_jk` (weights
    as given: normalise them first). Normals by the blend's cofactor matrix (the
    inverse transpose up to a positive factor), normalised; a zero result keeps the
    input normal."""
    a = np.einsum("nk,nkab->nab", weights, matrices[joints])  # (n, 4, 4)
    lin = a[:, :3, :3]
    p = np.einsum("nab,nb->na", lin, positions) + a[:, :3, 3]
    if normals is None:
        return p, None
    return p, transform_normals(lin, normals)


def transform_normals(lin: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(n, 3) unit normals through (n, 3, 3) linear maps by their inverse transpose (the
    cofactor matrix times sign(det)); a normal that comes out zero stays as it was."""
    c0 = np.cross(lin[:, :, 1], lin[:, :, 2])  # cofactor columns: cof(A)[:, i]
    c1 = np.cross(lin[:, :, 2], lin[:, :, 0])
    c2 = np.cross(lin[:, :, 0], lin[:, :, 1])
    cof = np.stack([c0, c1, c2], axis=-1)
    det = np.einsum("na,na->n", lin[:, :, 0], c0)
    n = np.einsum("nab,nb->na", cof, normals) * np.where(det < 0, -1.0, 1.0)[:, None]
    return unit(n, normals)


def unit(v: np.ndarray, fallback: np.ndarray) -> FloatArray:
    """(n, 3) `v` normalised; rows too short to have a direction take `fallback`'s."""
    length = np.linalg.norm(v, axis=1)
    ok = length > DIRECTION_MIN
    out = np.array(fallback, dtype=np.float64, copy=True)
    out[ok] = v[ok] / length[ok][:, None]
    return out


def morph(base: np.ndarray, deltas: np.ndarray, weights: npt.ArrayLike) -> FloatArray:
    """(n, 3) `base + sum_t weights[t] deltas[t]`; deltas (t, n, 3)."""
    w = np.asarray(weights, dtype=np.float64)
    b = np.asarray(base, dtype=np.float64)
    if len(w) == 0:
        return b
    result: FloatArray = b + np.einsum("t,tna->na", w, deltas)
    return result

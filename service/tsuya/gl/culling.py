"""Back-face culling where it cannot change the image.

Two-sided meshes (hair cards, open shells) show their back faces, so the frame pass
draws both sides. A mesh whose every piece is closed and wound outward is different:
seen from outside all its pieces, the first surface a ray meets enters a piece, so it
is a front face, and every back face lies behind one. Culling back faces then skips their
vertex set-up and shading (about half the triangles) and leaves every pixel as it was.
"Outside" is checked per frame: the mesh's bounding sphere lies wholly beyond the near
plane, so the eye is outside every piece and the near plane cuts none open.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def closed_outward(positions: np.ndarray, faces: np.ndarray) -> bool:
    """True if every connected piece of the mesh is a closed surface, consistently wound
    and enclosing positive volume (outward normals by the right-hand rule).

    Vertices at the same position are one vertex here (meshes split them at normal and UV
    seams); only exact equality counts, since that is what rasterises without cracks.
    Faces with a repeated vertex have no area and are left out."""
    p = np.asarray(positions, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0 or len(p) == 0:
        return False
    q, inv = _merge_equal(p)
    f = inv[f]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
    if len(f) == 0:
        return False
    n = int(inv.max()) + 1
    a, b = f.ravel(), f[:, [1, 2, 0]].ravel()
    edges = np.sort(a * n + b)
    # closed and consistently wound: each directed edge once, and its reverse once
    if (np.diff(edges) == 0).any() or not np.array_equal(edges, np.sort(b * n + a)):
        return False
    _, label = connected_components(coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n, n)),
                                    directed=False)
    q = q - (q.min(axis=0) + q.max(axis=0)) / 2.0
    v0, v1, v2 = q[f[:, 0]], q[f[:, 1]], q[f[:, 2]]
    vol = np.einsum("ij,ij->i", v0, np.cross(v1, v2)) / 6.0
    piece = label[f[:, 0]]
    per_piece = np.bincount(piece, weights=vol)[np.unique(piece)]   # pieces that have faces
    scale = float(np.ptp(q, axis=0).max()) ** 3
    return bool((per_piece > 1e-9 * scale).all())


def _merge_equal(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of (n, 3) `p` and each row's index among them (np.unique(axis=0),
    by a lexsort: several times faster on large meshes)."""
    order = np.lexsort((p[:, 2], p[:, 1], p[:, 0]))
    sp = p[order]
    first = np.ones(len(p), dtype=bool)
    first[1:] = np.any(sp[1:] != sp[:-1], axis=1)
    inv = np.empty(len(p), dtype=np.int64)
    inv[order] = np.cumsum(first) - 1
    return sp[first], inv


def outside(view: np.ndarray, radius: float, near: float) -> bool:
    """True if a bounding sphere of `radius` about the view's origin lies wholly beyond
    the near plane (view: the (4, 4) origin-relative view matrix; the camera looks down -z)."""
    depth = -float(view[2, 3])
    return bool(depth - float(radius) > float(near) * (1.0 + 1e-6))

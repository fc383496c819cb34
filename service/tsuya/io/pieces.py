"""Connected pieces of a mesh: what a user picks a highlight mask from.

A piece is a connected set of faces of one part (one glTF primitive, hence one
material). Faces are connected when they share a vertex POSITION: meshes split vertices
at UV seams and hard edges, and those splits must not cut a hair cap in two, so vertices
at exactly equal positions are merged first (as `closed_outward` does). Pieces that touch
across parts (Godette's head runs through BodyMesh and FaceMesh) are split there, so a
piece never mixes materials.

Ids are stable for a file: pieces are numbered in the order of their first face.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


@dataclass(frozen=True)
class Piece:
    """id; faces: how many; bounds (2, 3) float64 (min, max corner); part and material
    names; first_face: the lowest face index (what orders the ids)."""

    id: int
    faces: int
    bounds: np.ndarray
    part: str
    material: str
    first_face: int

    def summary(self) -> dict:
        return {
            "id": self.id,
            "faces": self.faces,
            "bounds": np.round(self.bounds, 6).tolist(),
            "part": self.part,
            "material": self.material,
        }


@dataclass
class Pieces:
    """face_piece (m,) int32: the piece of every face; pieces: by id."""

    face_piece: np.ndarray
    pieces: list[Piece]

    def moved(self, positions: np.ndarray, faces: np.ndarray) -> Pieces:
        """The same pieces (ids, faces, parts) with their bounds taken from `positions`
        (a posed mesh keeps its rest pose's pieces)."""
        lo, hi = _bounds(self.face_piece, len(self.pieces), positions, faces)
        pieces = [replace(p, bounds=np.stack([lo[p.id], hi[p.id]])) for p in self.pieces]
        return Pieces(self.face_piece, pieces)

    def faces_of(self, ids) -> np.ndarray:
        """(m,) bool: the faces of the pieces `ids`."""
        want = np.zeros(len(self.pieces), bool)
        want[np.asarray(list(ids), dtype=np.int64)] = True
        return want[self.face_piece]


def merge_equal(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of (n, 3) `p` and each row's index among them (np.unique(axis=0),
    by a lexsort: several times faster on large meshes)."""
    order = np.lexsort((p[:, 2], p[:, 1], p[:, 0]))
    sp = p[order]
    first = np.ones(len(p), dtype=bool)
    first[1:] = np.any(sp[1:] != sp[:-1], axis=1)
    inv = np.empty(len(p), dtype=np.int64)
    inv[order] = np.cumsum(first) - 1
    return sp[first], inv


def find_pieces(mesh) -> Pieces:
    """The pieces of a `MeshData` (see the module docstring)."""
    faces = np.asarray(mesh.faces, dtype=np.int64)
    m = len(faces)
    _, inv = merge_equal(np.asarray(mesh.positions, dtype=np.float64))
    materials, face_mat = mesh.material_table()
    part = mesh.part_of_face()
    part_names = sorted({p for p in part if p is not None})
    part_id = np.array([part_names.index(p) if p is not None else -1 for p in part], np.int64)
    f = inv[faces]
    n = int(f.max()) + 1 if m else 0
    # a node per (merged vertex, part): pieces never cross parts
    key = f + n * (part_id[:, None] + 1)
    _, node = np.unique(key.ravel(), return_inverse=True)
    node = node.reshape(-1, 3)
    k = int(node.max()) + 1 if m else 0
    # faces and (vertex, part) nodes as one bipartite graph: components join faces
    # through the vertices they share
    rows = np.repeat(np.arange(m), 3)
    graph = coo_matrix((np.ones(3 * m, np.int8), (rows, m + node.ravel())), shape=(m + k, m + k))
    _, label = connected_components(graph, directed=False)
    face_label = label[:m]
    labels, first = np.unique(face_label, return_index=True)
    order = np.argsort(first)  # ids in the order of each piece's first face
    remap = np.empty(int(labels.max()) + 1 if m else 0, np.int64)
    remap[labels[order]] = np.arange(len(labels))
    face_piece = remap[face_label].astype(np.int32)
    counts = np.bincount(face_piece, minlength=len(first))
    lo, hi = _bounds(face_piece, len(first), mesh.positions, faces)
    firsts = np.sort(first)
    pieces = [
        Piece(
            id=i,
            faces=int(counts[i]),
            bounds=np.stack([lo[i], hi[i]]),
            part=str(part[firsts[i]]) if part[firsts[i]] is not None else "",
            material=materials[int(face_mat[firsts[i]])].name,
            first_face=int(firsts[i]),
        )
        for i in range(len(first))
    ]
    return Pieces(face_piece, pieces)


def _bounds(face_piece: np.ndarray, n: int, positions, faces) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) min and max corners of each piece's face vertices."""
    pos = np.asarray(positions, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    for c in range(3):
        np.minimum.at(lo, face_piece, pos[faces[:, c]])
        np.maximum.at(hi, face_piece, pos[faces[:, c]])
    return lo, hi

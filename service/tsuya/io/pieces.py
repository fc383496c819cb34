"""Connected pieces of a mesh: what a user picks a highlight mask from.

A piece is a connected set of faces of one part (one glTF primitive, hence one
material). Faces are connected when they share a vertex POSITION: meshes split vertices
at UV seams and hard edges, and those splits must not cut a hair cap in two, so vertices
at exactly equal positions are merged first (as `closed_outward` does). Pieces that touch
across parts (Godette's head runs through BodyMesh and FaceMesh) are split there, so a
piece never mixes materials.

Ids are stable for a file: pieces are numbered in the order of their first face.

Regions: where one piece holds several things (Godette's hair cap and bangs are one
surface), `split_piece` cuts it into regions: faces joined across their shared edges
(through merged positions, as pieces are) where the edge is no crease (the angle between
the two faces' planes at most `angle`: windings may disagree), no UV seam (both ends
have the same texture coordinates in both faces) or no colour edge (the faces' base
colours, material factor times texture at the face's UV centroid times its vertex
colours, differ by at most `tolerance` in every linear channel). Regions are numbered
in the order of their first face, so their ids are stable for a file and split
settings. `region_at` finds the region under a point (a click grows one).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..constants import REGION_ANGLE, REGION_TOLERANCE
from ..errors import SpecError
from ..method.aim import closest_face
from ..method.material import Texture, sample
from ..method.vectors import normalize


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


SPLITS = ("crease", "uv", "color")


@dataclass(frozen=True)
class Region:
    """One region of a split piece: id (within the piece), faces: how many; bounds
    (2, 3) float64; first_face: the lowest face index (what orders the ids)."""

    id: int
    faces: int
    bounds: np.ndarray
    first_face: int

    def summary(self) -> dict:
        return {"id": self.id, "faces": self.faces, "bounds": np.round(self.bounds, 6).tolist()}


@dataclass
class Split:
    """A piece cut into regions (see the module docstring): piece id, by, faces (k,)
    int64 the piece's faces (ascending), label (k,) int64 each one's region; regions by
    id; settings: the split's angle or tolerance."""

    piece: int
    by: str
    faces: np.ndarray
    label: np.ndarray
    regions: list[Region]
    settings: dict  # the split's angle (crease) or tolerance (color), as a mask names them

    def faces_of(self, region: int, n_faces: int) -> np.ndarray:
        """(n_faces,) bool: the faces of region `region`."""
        out = np.zeros(n_faces, bool)
        out[self.faces[self.label == region]] = True
        return out


def _face_colors(mesh, faces: np.ndarray) -> np.ndarray:
    """(k, 3) float64 linear base colour of each face at its UV centroid."""

    materials, face_mat = mesh.material_table()
    fv = np.asarray(mesh.faces, np.int64)[faces]
    out = np.empty((len(faces), 3))
    for mi in np.unique(face_mat[faces]):
        sel = np.flatnonzero(face_mat[faces] == mi)
        mt = materials[int(mi)]
        c = np.broadcast_to(np.asarray(mt.base_factor[:3], np.float64), (len(sel), 3)).copy()
        if mt.base_texture is not None and mesh.uv0 is not None:
            t = mesh.textures[mt.base_texture]
            uv = np.asarray(mesh.uv0, np.float64)[fv[sel]].mean(axis=1)
            c *= sample(Texture(t.pixels, t.wrap, t.nearest), uv)[:, :3]
        if mesh.colors is not None:
            c *= np.asarray(mesh.colors, np.float64)[fv[sel]].mean(axis=1)[:, :3]
        out[sel] = c
    return out


def split_piece(
    mesh, piece: int, by: str = "crease", angle: float = REGION_ANGLE,
    tolerance: float = REGION_TOLERANCE, field: str = "piece",
) -> Split:  # fmt: skip
    """Piece `piece` of a MeshData cut into regions `by` "crease" (`angle` degrees),
    "uv" or "color" (`tolerance`); see the module docstring. SpecError(field) for an
    unknown piece or split, or "uv" on a mesh without UVs."""
    pcs = mesh.pieces
    if not 0 <= piece < len(pcs.pieces):
        raise SpecError(
            field,
            f"no piece {piece}: the mesh has pieces 0..{len(pcs.pieces) - 1} (see `tsuya inspect`)",
        )
    if by not in SPLITS:
        raise SpecError(field, f"split by {by!r}: use {', '.join(SPLITS)}")
    if by == "uv" and mesh.uv0 is None:
        raise SpecError(field, f"a split by uv needs UVs, and {mesh.source} has none")
    faces = np.flatnonzero(pcs.face_piece == piece).astype(np.int64)
    k = len(faces)
    fv = np.asarray(mesh.faces, np.int64)[faces]  # (k, 3) vertex ids
    pos = np.asarray(mesh.positions, np.float64)
    _, inv = merge_equal(pos)
    fm = inv[fv]  # merged ids
    # half-edges (corner c to c + 1), each with its ends ordered by merged id
    a, b = fm, np.roll(fm, -1, axis=1)
    va, vb = fv, np.roll(fv, -1, axis=1)
    swap = a > b
    lo, hi = np.where(swap, b, a).ravel(), np.where(swap, a, b).ravel()
    vlo, vhi = np.where(swap, vb, va).ravel(), np.where(swap, va, vb).ravel()
    owner = np.repeat(np.arange(k), 3)
    order = np.lexsort((hi, lo))
    lo, hi, vlo, vhi, owner = lo[order], hi[order], vlo[order], vhi[order], owner[order]
    same = (lo[1:] == lo[:-1]) & (hi[1:] == hi[:-1]) & (owner[1:] != owner[:-1])
    i, j = np.flatnonzero(same), np.flatnonzero(same) + 1  # neighbours across an edge
    fa, fb = owner[i], owner[j]
    if by == "crease":
        tri = pos[fv]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n = normalize(n)
        # (rounding: faces exactly at the angle join)
        join = np.abs(np.sum(n[fa] * n[fb], axis=1)) >= np.cos(np.radians(angle)) - 1e-12
    elif by == "uv":
        uv = np.asarray(mesh.uv0, np.float64)
        join = np.all(uv[vlo[i]] == uv[vlo[j]], axis=1) & np.all(uv[vhi[i]] == uv[vhi[j]], axis=1)
    else:
        c = _face_colors(mesh, faces)
        join = np.max(np.abs(c[fa] - c[fb]), axis=1) <= tolerance
    graph = coo_matrix((np.ones(int(join.sum())), (fa[join], fb[join])), shape=(k, k))
    _, lab = connected_components(graph, directed=False)
    labels, first = np.unique(lab, return_index=True)  # faces ascend: first = lowest face
    remap = np.empty(len(labels), np.int64)
    remap[labels[np.argsort(first)]] = np.arange(len(labels))
    label = remap[lab]
    regions = []
    for r, f0 in enumerate(np.sort(first)):
        pts = pos[fv[label == r].ravel()]
        regions.append(
            Region(r, int((label == r).sum()), np.stack([pts.min(0), pts.max(0)]), int(faces[f0]))
        )
    settings = (
        {"angle": angle} if by == "crease" else {"tolerance": tolerance} if by == "color" else {}
    )
    return Split(piece, by, faces, label, regions, settings)


def region_at(split: Split, mesh, point) -> int:
    """The region of `split` holding the piece's face nearest `point` (3,) (mesh
    coordinates after the turn): a region grown from a click."""
    face, _ = closest_face(mesh.positions, mesh.faces, point, split.faces)
    return int(split.label[np.searchsorted(split.faces, face)])

"""The frame pass's draws: a mesh's faces sorted into runs drawn in one call each, in the
order glTF viewers and UniVRM use (pure numpy; tests/gl/test_draws.py checks it):

1. the OPAQUE and MASK materials, by material, then by face-mask class (the class's bits
   are a uniform: no per-fragment mask lookup);
2. the outlines: each outlined opaque material's faces as one run;
3. the BLEND materials by render order (io/materials.py: transparentWithZWrite first, then
   the render queue), each part of a material one unit that is sorted back to front per
   frame by the view depth of its bounding-box centre (`back_to_front`, as Unity and
   three.js sort transparent objects).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..io.meshes import MeshData
from ..method.material import MaterialShade


@dataclass(frozen=True)
class Draw:
    """A run of faces drawn in one call: first face, count, material, face-mask bits (bit
    i: layer i covers these faces)."""

    first: int
    count: int
    material: int
    bits: int


@dataclass(frozen=True)
class BlendUnit:
    """One blended part of one material: its render order, its bounding-box centre (3,)
    relative to the draw origin, and its draws."""

    order: int
    centre: np.ndarray
    draws: tuple[Draw, ...]


@dataclass(frozen=True)
class Draws:
    """faces (m, 3) uint32 in draw order; opaque: the OPAQUE and MASK runs; blend: the
    BLEND units; outlines: one run per outlined opaque material."""

    faces: np.ndarray
    opaque: tuple[Draw, ...]
    blend: tuple[BlendUnit, ...]
    outlines: tuple[Draw, ...]


def sort_draws(
    mesh: MeshData,
    shading: list[MaterialShade],
    face_masks: list[np.ndarray | None],
    origin: np.ndarray,
) -> Draws:
    """The draws of `mesh` under `shading` (one MaterialShade per material). face_masks:
    each layer's (m,) bool faces (None: every face), or [] where no layer masks faces (no
    mask classes); origin (3,): where the drawn positions are measured from."""
    n = len(mesh.faces)
    _, face_mat = mesh.material_table()
    face_mat = np.asarray(face_mat, dtype=np.int64)
    bits = np.zeros(n, dtype=np.int64)
    for i, fm in enumerate(face_masks):
        m = fm if fm is not None else np.ones(n, bool)
        bits |= m.astype(np.int64) << i
    blend_m = np.array([m.alpha_mode == "BLEND" for m in shading], bool)[face_mat]
    order_m = np.array([m.render_order for m in shading], np.int64)
    part = np.full(n, -1, np.int64)
    for j, idx in enumerate(mesh.groups.values()):
        part[idx] = j
    obj_key = np.where(blend_m, part, -1)
    keys = (bits, face_mat, obj_key, np.where(blend_m, order_m[face_mat], 0), blend_m)
    order = np.lexsort(keys)
    faces = np.asarray(mesh.faces, dtype=np.uint32)[order]
    cols = np.stack([blend_m[order], face_mat[order], obj_key[order], bits[order]], 1)
    starts = np.flatnonzero(np.any(np.diff(cols, axis=0, prepend=-2) != 0, axis=1))
    ends = np.append(starts[1:], n)
    opaque: list[Draw] = []
    units: dict[tuple, tuple[list, list]] = {}
    for a, b in zip(starts, ends):
        dr = Draw(int(a), int(b - a), int(cols[a, 1]), int(cols[a, 3]))
        if not cols[a, 0]:
            opaque.append(dr)
            continue
        key = (int(order_m[dr.material]), int(cols[a, 2]), dr.material)
        fl, drs = units.setdefault(key, ([], []))
        fl.append(faces[a:b])
        drs.append(dr)
    pos = np.asarray(mesh.positions, dtype=np.float64) - origin
    blend = []
    for (rorder, _, _), (fl, drs) in units.items():
        v = pos[np.unique(np.concatenate(fl))]
        blend.append(BlendUnit(rorder, (v.min(axis=0) + v.max(axis=0)) / 2.0, tuple(drs)))
    outlines = []
    for mi, mat in enumerate(shading):
        if mat.outline is None or mat.alpha_mode == "BLEND":
            continue
        runs = [dr for dr in opaque if dr.material == mi]  # contiguous: sorted by material
        if runs:
            first = min(r.first for r in runs)
            outlines.append(Draw(first, sum(r.count for r in runs), mi, 0))
    return Draws(faces, tuple(opaque), tuple(blend), tuple(outlines))


def back_to_front(blend: tuple[BlendUnit, ...], view: np.ndarray) -> list[Draw]:
    """The blended draws for a view matrix (4, 4): by render order, then the farthest
    unit (most negative view z of its centre) first."""
    depth = lambda u: float((view[:3, :3] @ u.centre + view[:3, 3])[2])
    return [dr for u in sorted(blend, key=lambda u: (u.order, depth(u))) for dr in u.draws]

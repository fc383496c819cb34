"""Draw sorting (gl/draws.py), without GL: every face drawn once, the opaque runs by
material and face-mask class, outlines per outlined opaque material, each blended part
one unit sorted back to front by its centre's view depth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from tsuya.gl.draws import back_to_front, sort_draws
from tsuya.io.materials import Material
from tsuya.io.meshes import MeshData
from tsuya.method.frame import Cel
from tsuya.method.material import MaterialShade, Outline

OPAQUE = MaterialShade(Cel(), (1.0, 1.0, 1.0, 1.0), False, False)
OUTLINED = replace(OPAQUE, outline=Outline("world", "world", 0.01, (0.0, 0.0, 0.0), 0.0))
BLEND = replace(OPAQUE, alpha_mode="BLEND")


def quads(n: int, z0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """n unit squares (two triangles each) at z = z0, z0 - 1, ...: (positions, faces)."""
    pos, faces = [], []
    for k in range(n):
        z = z0 - k
        base = len(pos)
        pos += [(0, 0, z), (1, 0, z), (1, 1, z), (0, 1, z)]
        faces += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return np.array(pos, np.float64), np.array(faces, np.uint32)


def mesh() -> MeshData:
    """Eight quads: 0-1 opaque material 1, 2-3 outlined material 0, 4-5 blended material
    2 in part "near", 6-7 the same material in part "far" (further along -z)."""
    pos, faces = quads(8)
    mats = [Material("outlined"), Material("opaque"), Material("glass")]
    face_mat = np.array([1] * 4 + [0] * 4 + [2] * 8, np.int32)
    groups = {
        "body": np.arange(0, 8),
        "near": np.arange(8, 12),
        "far": np.arange(12, 16),
    }
    return MeshData(
        pos,
        np.tile([0, 0, 1], (len(pos), 1)).astype(np.float32),
        faces,
        None,
        groups=groups,
        materials=mats,
        face_material=face_mat,
    )


SHADING = [OUTLINED, OPAQUE, BLEND]


def test_every_face_once_opaque_first_by_material():
    m = mesh()
    d = sort_draws(m, SHADING, [], np.zeros(3))
    assert sorted(map(tuple, d.faces.tolist())) == sorted(map(tuple, m.faces.tolist()))
    assert [(r.material, r.first, r.count) for r in d.opaque] == [(0, 0, 4), (1, 4, 4)]
    assert all(r.bits == 0 for r in d.opaque)
    # the outline: the outlined opaque material's faces, one run
    assert [(r.material, r.first, r.count) for r in d.outlines] == [(0, 0, 4)]
    # the blended faces after the opaque ones, one unit per part
    assert sorted(u.draws[0].first for u in d.blend) == [8, 12]
    assert {round(float(u.centre[2]), 6) for u in d.blend} == {-4.5, -6.5}


def test_face_masks_split_runs_into_classes():
    m = mesh()
    a = np.zeros(16, bool)
    a[[0, 1, 5]] = True  # layer 0 on three faces of the opaque material
    d = sort_draws(m, SHADING, [a, None], np.zeros(3))  # layer 1 on every face
    runs = [(r.material, r.count, r.bits) for r in d.opaque]
    assert runs == [(0, 3, 0b10), (0, 1, 0b11), (1, 2, 0b10), (1, 2, 0b11)]
    for r in d.opaque:  # the class's bits are those of every face of the run
        for f in d.faces[r.first : r.first + r.count]:
            i = next(k for k, g in enumerate(m.faces.tolist()) if g == f.tolist())
            assert bool(r.bits & 1) == a[i]


def test_blended_parts_back_to_front():
    d = sort_draws(mesh(), SHADING, [], np.zeros(3))
    view = np.eye(4)
    view[2, 3] = -1.0  # the camera at z = +1 looking down -z: "far" is the farther
    first = back_to_front(d.blend, view)[0]
    assert first.first == 12  # the far part first
    view[:3, :3] = np.diag([1.0, 1.0, -1.0])  # seen from the other side
    view[2, 3] = -10.0
    assert back_to_front(d.blend, view)[0].first == 8

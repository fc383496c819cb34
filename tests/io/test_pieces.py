"""Connected pieces (io/pieces.py): merged at equal positions (UV seams do not split),
never across parts; ids in the order of each piece's first face."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tests.support.avatars import demo_folder, godette
from tsuya.io.meshes import load_mesh


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demo_folder(tmp_path_factory)


def test_uv_seams_do_not_split(tmp_path):
    box = trimesh.creation.box()
    # every face its own three vertices (as a UV-seamed export stores a cube)
    soup = trimesh.Trimesh(
        box.triangles.reshape(-1, 3), np.arange(36).reshape(-1, 3), process=False
    )
    soup.export(tmp_path / "soup.ply")
    m = load_mesh(tmp_path / "soup.ply")
    assert len(m.positions) == 36
    assert len(m.pieces.pieces) == 1 and m.pieces.pieces[0].faces == 12


def test_demo_pieces(demo):
    m = load_mesh(demo / "avatar_vrm1.vrm")
    P = m.pieces
    parts = {(p.part, p.material) for p in P.pieces}  # a primitive per part: Hair, Hair_1
    assert ("Hair_1", "HairCards") in parts and ("Hair", "Hair") in parts
    cards = [p for p in P.pieces if p.material == "HairCards"]
    assert len(cards) == 5  # three bangs, two side locks: separate quads
    buns = [p for p in P.pieces if p.material == "Hair" and p.faces == 320]
    assert len(buns) == 2
    eyes = [p for p in P.pieces if p.part.startswith("Eye")]
    assert {p.material for p in eyes} == {"EyeWhite", "Iris"} and len(eyes) == 4
    # ids follow the first face; faces_of selects exactly a piece's faces
    firsts = [p.first_face for p in P.pieces]
    assert firsts == sorted(firsts)
    sel = P.faces_of([cards[0].id])
    assert sel.sum() == cards[0].faces and (P.face_piece[sel] == cards[0].id).all()
    assert sum(p.faces for p in P.pieces) == len(m.faces)


def test_godette_pieces():
    """The hair cap and its bangs are ONE connected surface in the file (piece 2, all of
    the fringe); the three buns are pieces of their own (34 on top, 35 and 36 at the sides);
    the head runs through BodyMesh and FaceMesh and is split there."""
    m = load_mesh(godette())
    P = m.pieces.pieces
    assert len(P) == 49
    cap = P[2]
    assert cap.part == "BodyMesh" and cap.faces == 139
    lo, hi = cap.bounds
    assert hi[1] > 1.38 and lo[1] < 1.0 and hi[2] > 0.2  # from the crown down over the brow
    buns = [P[i] for i in (34, 35, 36)]
    assert all(b.part == "FaceMesh" and b.faces == 80 for b in buns)
    assert buns[0].bounds[1][1] > 1.49  # the top bun
    assert {round(float(np.mean(b.bounds[:, 0])), 2) for b in buns[1:]} == {-0.18, 0.18}

"""Connected pieces (io/pieces.py): merged at equal positions (UV seams do not split),
never across parts; ids in the order of each piece's first face."""

from __future__ import annotations

import json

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


# ---------------------------------------------------------------- regions of a piece


def _strip(tmp_path):
    """Two unit quads side by side in the plane z = 0 (one piece: they meet at x = 1),
    the second on its own vertices with its own UVs (a seam at x = 1) and a blue texel
    where the first has a red one; a third quad folded up at 90 degrees off the first's
    far edge, on the first's vertices and UVs. Returns the loaded mesh."""
    from PIL import Image

    v = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],  # quad A
         [1, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0],  # quad B, its own vertices
         [0, 1, 1], [1, 1, 1]],  # quad C: A's top edge folded up
        float,
    )  # fmt: skip
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [3, 2, 9], [3, 9, 8]])
    uv = np.array(
        [[0.1, 0.1], [0.2, 0.1], [0.2, 0.2], [0.1, 0.2],
         [0.8, 0.1], [0.9, 0.1], [0.9, 0.2], [0.8, 0.2], [0.1, 0.3], [0.2, 0.3]]
    )  # fmt: skip
    img = np.zeros((4, 4, 3), np.uint8)
    img[:, :2] = (255, 0, 0)
    img[:, 2:] = (0, 0, 255)
    tm = trimesh.Trimesh(v, f, process=False)
    tm.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(img))
    tm.export(tmp_path / "strip.glb")
    return load_mesh(tmp_path / "strip.glb")


@pytest.mark.parametrize(
    "by,extra,want",
    [
        ("crease", {}, [[0, 1, 2, 3], [4, 5]]),  # the fold cuts C off; the seam does not
        ("crease", {"angle": 95.0}, [[0, 1, 2, 3, 4, 5]]),
        ("uv", {}, [[0, 1, 4, 5], [2, 3]]),  # the seam cuts B off; the fold keeps its UVs
        ("color", {}, [[0, 1, 4, 5], [2, 3]]),  # red A and C, blue B
        ("color", {"tolerance": 1.0}, [[0, 1, 2, 3, 4, 5]]),
    ],
)
def test_a_piece_splits_into_regions(tmp_path, by, extra, want):
    from tsuya.io.pieces import region_at, split_piece

    m = _strip(tmp_path)
    assert len(m.pieces.pieces) == 1
    sp = split_piece(m, 0, by, **extra)
    got = [sorted(sp.faces[sp.label == r.id].tolist()) for r in sp.regions]
    assert got == want and [r.faces for r in sp.regions] == [len(w) for w in want]
    assert region_at(sp, m, [1.9, 0.5, 0.01]) == int(sp.label[2])  # a point over quad B


def test_a_mask_takes_regions_by_number_or_seed(tmp_path):
    from tsuya.errors import SpecError
    from tsuya.scene import grown_region, layer_face_mask
    from tsuya.spec import Mask

    m = _strip(tmp_path)
    mask = Mask(regions=[{"piece": 0, "by": "uv", "region": 1}])
    assert np.flatnonzero(layer_face_mask(mask, m, "mask")).tolist() == [2, 3]
    mask = Mask(regions=[{"piece": 0, "seed": [0.5, 1.2, 0.6]}])  # by crease, on C
    assert np.flatnonzero(layer_face_mask(mask, m, "mask")).tolist() == [4, 5]
    mask = Mask(pieces=[0], exclude={"regions": [{"piece": 0, "by": "uv", "region": [1]}]})
    assert np.flatnonzero(layer_face_mask(mask, m, "mask")).tolist() == [0, 1, 4, 5]
    spec, faces = grown_region(m, [1.5, 0.5, 0.0], by="uv")  # the editor's click on B
    assert spec == {"piece": 0, "by": "uv", "seed": [1.5, 0.5, 0.0]}
    assert np.flatnonzero(faces).tolist() == [2, 3] and Mask(regions=[spec]).regions[0].by == "uv"
    with pytest.raises(SpecError) as e:
        layer_face_mask(Mask(regions=[{"piece": 0, "region": 5}]), m, "highlights[0].mask")
    assert e.value.field == "highlights[0].mask.regions[0].region" and "0..1" in e.value.reason
    with pytest.raises(SpecError) as e:
        layer_face_mask(Mask(regions=[{"piece": 3, "region": 0}]), m, "highlights[0].mask")
    assert e.value.field == "highlights[0].mask.regions[0].piece"


def test_region_fields_are_checked():
    from pydantic import ValidationError

    from tsuya.spec import PieceRegion

    for bad, why in (
        ({"piece": 0}, "give region"),
        ({"piece": 0, "region": 1, "seed": [0, 0, 0]}, "give region"),
        ({"piece": 0, "by": "uv", "angle": 20, "region": 0}, "angle is for by 'crease'"),
        ({"piece": 0, "tolerance": 0.2, "region": 0}, "tolerance is for by 'color'"),
    ):
        with pytest.raises(ValidationError, match=why):
            PieceRegion.model_validate(bad)


def test_godettes_bangs_are_regions_of_her_hair_cap():
    """Her hair cap and bangs are one piece (2); cut at its creases, the cap is region 0
    (the crown, down the back) and each front strand a region of its own: a mask of the
    strands takes the bangs alone."""
    from tsuya.io.pieces import split_piece

    m = load_mesh(godette(), turn="auto")
    sp = split_piece(m, 2, "crease")
    cap = sp.faces[sp.label == 0]
    assert len(cap) > 100 and len(sp.regions) == 11
    c = m.positions[m.faces[sp.faces]].mean(axis=1)  # face centroids
    front = [r.id for r in sp.regions if r.id and c[sp.label == r.id][:, 2].min() > 0.04]
    assert front == [1, 2, 3, 5, 6, 8, 10]
    bangs = np.isin(sp.label, front)
    assert c[bangs][:, 1].min() > 1.2 and c[bangs][:, 1].max() < 1.33  # over her forehead
    assert m.positions[m.faces[cap]][..., 1].max() > 1.38  # the crown stays with the cap


def test_inspect_lists_and_draws_the_regions(tmp_path):
    from tests.test_cli import tsuya

    _strip(tmp_path)
    r = tsuya("inspect", tmp_path / "strip.glb", "--split", "0", "--by", "uv", "--json",
              "--sheet", tmp_path / "sheet.png")  # fmt: skip
    assert r.returncode == 0, r.stderr
    (split,) = json.loads(r.stdout)["regions"]
    assert split["piece"] == 0 and split["by"] == "uv"
    assert [x["faces"] for x in split["regions"]] == [4, 2] and (tmp_path / "sheet.png").is_file()
    r = tsuya("inspect", tmp_path / "strip.glb", "--split", "0", "--angle", "95")
    assert r.returncode == 0 and "regions of piece 0 by crease (angle 95) (1)" in r.stdout
    r = tsuya("inspect", tmp_path / "strip.glb", "--split", "4")
    assert r.returncode == 2 and "split 4: no piece 4" in r.stderr

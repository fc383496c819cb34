"""`tsuya inspect` (meshinfo.py, sheet.py): parts, materials, pieces, bones and meta, in
text and JSON, and the piece sheet."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.support.avatars import demo_folder, godette
from tsuya.cli import main


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demo_folder(tmp_path_factory)


def test_inspect_json(demo, capsys):
    assert main(["inspect", str(demo / "avatar_vrm0.vrm"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["vrm"]["version"] == "0.x" and info["turn"] == 180.0
    mats = {m["name"]: m for m in info["materials"]}
    assert mats["HairCards"]["alpha_mode"] == "MASK" and mats["HairCards"]["alpha_cutoff"] == 0.5
    assert mats["Lashes"]["alpha_mode"] == "BLEND" and mats["Lashes"]["base_texture"] == "lashes"
    assert mats["Skin"]["mtoon"]["outline"]["mode"] == "world"
    assert sum(p["faces"] for p in info["pieces"]) == info["faces"]
    assert {p["part"] for p in info["pieces"]} == {p["name"] for p in info["parts"]}
    assert "head" in info["bones"] and len(info["bones"]) == 19


def _no_overlaps(labels):
    for k, a in enumerate(labels):
        for b in labels[k + 1 :]:
            ax0, ay0, ax1, ay1 = a.box
            bx0, by0, bx1, by1 = b.box
            assert not (ax0 < bx1 and bx0 < ax1 and ay0 < by1 and by0 < ay1), (a, b)


def test_inspect_text_and_sheet(tmp_path, capsys):
    """Godette: the listing, and a sheet of the whole figure and of her head from three
    sides, framed to what each shows, whose numbers never overlap; her eyes' and brows'
    small pieces (41-46, which crowded the full-body view) are numbered in the head's."""
    from PIL import Image

    from tsuya.io.meshes import load_mesh
    from tsuya.sheet import write_sheet

    path = godette()
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "VRM 0.x: 'Low-Poly Godette' by SirRichard94" in out
    assert "GodotLogo: 2 faces, BLEND" in out and "pieces (49)" in out
    sheet, labels = write_sheet(load_mesh(path), tmp_path / "sheet.png")
    img = np.asarray(Image.open(sheet).convert("RGB"))
    tiles = {}
    for lb in labels:
        tiles.setdefault(lb.tile, []).append(lb)
    assert list(tiles) == ["front", "side", "back", "head front", "head side", "head back"]
    for tile in tiles.values():
        _no_overlaps(tile)
    assert {41, 42, 43, 44, 45, 46} <= {lb.piece for lb in tiles["head front"]}
    # each number sits on its piece's colour, in the image as written
    from tsuya.sheet import piece_color

    for lb in tiles["head front"]:
        x0, y0, x1, y1 = lb.box
        patch = img[y0:y1, x0:x1].reshape(-1, 3).astype(float)
        hue = piece_color(lb.piece) / max(piece_color(lb.piece).max(), 1e-9)
        lit = patch / np.maximum(patch.max(axis=1, keepdims=True), 1.0)
        assert (np.abs(lit - hue).max(axis=1) < 0.08).any(), lb
    # the full views are framed tight: the figure fills the front tile's height
    front = img[48 : 48 + 560, : img.shape[1] // 4]
    rows = np.flatnonzero(front.min(axis=(1, 2)) < 200)
    assert rows[-1] - rows[0] > 0.85 * 560


def test_sheet_views_number_the_pieces(demo):
    from tsuya.io.meshes import load_mesh
    from tsuya.sheet import place_labels, render_view

    m = load_mesh(demo / "avatar_vrm1.vrm")
    img, ids = render_view(m, 0.0, 120, 160)
    assert img.shape == (160, 120, 3) and img.min() >= 0.0
    seen = set(np.unique(ids[ids >= 0]).tolist())
    cards = {p.id for p in m.pieces.pieces if p.material == "HairCards"}
    assert cards & seen  # the bangs show from the front
    labels = place_labels(ids, lambda i: (9 * len(str(i)), 14))
    assert labels
    boxes = [box for _, _, box in labels.values()]
    for i, (x, y, box) in labels.items():
        assert ids[y, x] == i  # each number sits on its piece
        assert box[0] >= 0 and box[1] >= 0 and box[2] <= 120 and box[3] <= 160
        assert (
            sum(b[0] < box[2] and box[0] < b[2] and b[1] < box[3] and box[1] < b[3] for b in boxes)
            == 1
        )


def test_inspect_sheet_from_the_command(demo, tmp_path, capsys):
    assert main(["inspect", str(demo / "avatar_vrm0.vrm"), "--sheet", str(tmp_path / "s.png")]) == 0
    assert capsys.readouterr().out.rstrip().endswith(f"sheet: {tmp_path / 's.png'}")
    assert (tmp_path / "s.png").stat().st_size > 10_000


def test_inspect_bad_file(tmp_path, capsys):
    (tmp_path / "x.vrm").write_bytes(b"nope")
    assert main(["inspect", str(tmp_path / "x.vrm")]) == 2
    assert "tsuya: error: mesh: cannot read x.vrm" in capsys.readouterr().err

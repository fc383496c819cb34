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


def test_inspect_text_and_sheet(tmp_path, capsys):
    path = godette()
    sheet = tmp_path / "sheet.png"
    assert main(["inspect", str(path), "--sheet", str(sheet)]) == 0
    out = capsys.readouterr().out
    assert "VRM 0.x: 'Low-Poly Godette' by SirRichard94" in out
    assert "GodotLogo: 2 faces, BLEND" in out and "pieces (49)" in out
    from PIL import Image

    img = np.asarray(Image.open(sheet).convert("RGB"))
    h, w = img.shape[:2]
    assert w > 2 * h  # three views side by side
    # each view shows the figure: coloured (not white) pixels in all three thirds
    for k in range(3):
        third = img[30:, k * w // 3 : (k + 1) * w // 3]
        assert (third.min(axis=-1) < 200).mean() > 0.05


def test_sheet_views_number_the_pieces(demo):
    from tsuya.io.meshes import load_mesh
    from tsuya.sheet import _label_points, render_view

    m = load_mesh(demo / "avatar_vrm1.vrm")
    img, ids = render_view(m, 0.0, 120, 160)
    assert img.shape == (160, 120, 3) and img.min() >= 0.0
    seen = set(np.unique(ids[ids >= 0]).tolist())
    cards = {p.id for p in m.pieces.pieces if p.material == "HairCards"}
    assert cards & seen  # the bangs show from the front
    labels = _label_points(ids)
    for i, (x, y) in labels.items():
        assert ids[y, x] == i  # each number sits on its piece


def test_inspect_bad_file(tmp_path, capsys):
    (tmp_path / "x.vrm").write_bytes(b"nope")
    assert main(["inspect", str(tmp_path / "x.vrm")]) == 2
    assert "tsuya: error: mesh: cannot read x.vrm" in capsys.readouterr().err

"""`tsuya bench --quick`: the report is produced with both peers, and the measured errors
are within the bench's stated tolerances (tsuya.bench.tolerances). Speed is reported,
never asserted. The automatic settings' held-out rows are in the report."""

from __future__ import annotations

import csv
import json

import pytest

from tsuya.bench.tolerances import TOLERANCES, check_tolerances
from tsuya.cli import main


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    assert main(["bench", "--quick", "--quiet", "--out", str(out)]) == 0
    return out, json.loads((out / "bench-quick.json").read_text())


def test_quick_report_exists(quick):
    out, res = quick
    md = (out / "bench-quick.md").read_text()
    assert (out / "bench-quick.png").stat().st_size > 10_000
    rows = list(csv.DictReader((out / "bench-quick.csv").read_text().splitlines()))
    assert len(rows) == len(res["rows"]) >= 10
    assert res["seconds"] > 0 and f"in {res['seconds']:.0f} s" in md  # reported, not bounded
    # the machine and GL renderer are named; both peers and the ratios are there
    assert res["machine"]["gl"]["GL_RENDERER"] in md
    peers = {r.get("peer") for r in res["rows"]}
    assert {"tsuya", "floor"} <= peers
    assert "Tsuya / floor frame time" in md
    if "pyrender" in peers:
        assert "Tsuya fps / pyrender fps" in md
    for r in res["rows"]:
        assert r["frame_ms"] > 0 and r["fps"] > 0
    # the warm preview: a p50 and p95 from request to PNG bytes, quoted against the target
    pv = [r for r in res["rows"] if r["group"] == "preview"]
    assert len(pv) == 1 and 0 < pv[0]["frame_ms"] <= pv[0]["p95_ms"] and pv[0]["triangles"] > 0
    assert "Warm preview" in md and "target p50 ≤ 30 ms" in md
    # previews at the defaults (bench/previews.py): the head and the character
    pd = [r for r in res["rows"] if r["group"] == "preview_defaults"]
    assert {r["scene"] for r in pd} >= {"head"} and len(pd) == 2
    assert all(0 < r["frame_ms"] <= r["p95_ms"] for r in pd)
    assert "## Previews at the defaults" in md


def test_quick_errors_within_tolerances(quick):
    _, res = quick
    measured = [r for r in res["rows"] if "p999_int" in r]
    assert len(measured) >= 8
    assert all(r["finite"] for r in measured)
    assert not check_tolerances(res["rows"])
    assert {("cube", "none"), ("direct", "ssaa")} <= set(TOLERANCES)


def test_defaults_in_the_manifest(quick):
    _, res = quick
    auto = [r for r in res["rows"] if r["group"] == "auto"]
    assert {r["scene"] for r in auto} == {"sphere", "head"}
    for r in auto:
        assert r["env"].startswith("auto ") and r["aa"].startswith("auto ")
        assert r["env"] == "auto direct" or r["face_size"] in (32, 64, 128, 256, 512, 1024, 2048)


def test_quick_report_has_the_verification(quick):
    out, res = quick
    md = (out / "bench-quick.md").read_text()
    ver = res["verify"]
    assert {r["case"] for r in ver} == {"glyph", "band_full"}
    assert {r["setting"] for r in ver} == {"auto", "today"}
    for r in ver:
        if r["setting"] == "auto":
            assert r["predicted"] > 0 and r["p999_hl"] <= r["tolerance"], r
    assert "Held-out verification" in md and "The bound against the measurement" in md
    assert (out / "accuracy.png").stat().st_size > 10_000


def test_quick_character_row(quick):
    """The character row (bench/character.py): the avatar through the full method and its
    cost variants (outlines, BLEND, posed), pyrender on the same file where installed, in the report; frame 0
    against the float64 reference within the bounds tests/gl/test_materials.py holds the
    frame pass to (at 128² a larger share of pixels sits on an edge or a minified texel)."""
    out, res = quick
    rows = [r for r in res["rows"] if r["group"] == "character"]
    peers = {r["peer"] for r in rows}
    assert {"tsuya", "tsuya-no-outlines", "tsuya-blend-opaque", "tsuya-posed", "tsuya-png"} <= peers
    assert all(r["setup_s"] > 0 for r in rows if r["peer"].startswith("tsuya"))
    full = next(r for r in rows if r["peer"] == "tsuya")
    no_ol = next(r for r in rows if r["peer"] == "tsuya-no-outlines")
    assert full["outlines"] and not no_ol["outlines"]
    # the keys move every layer along u over a constant background: the first frame draws
    # the cubes (the eyes share one), the turn at lookup keeps them (gl/envmap.py)
    assert all(
        r["frame_ms"] > 0 and 1 <= r["cube_rebuilds"] <= 3 for r in rows if "cube_rebuilds" in r
    )
    acc = full["accuracy"]
    assert acc["finite"] and acc["covered_px"] > 1000
    assert acc["off_share"] < 0.05 and acc["rmse_rest"] < 0.006, acc
    md = (out / "bench-quick.md").read_text()
    assert "## Character: a VRM avatar" in md and "outlines cost" in md and "BLEND cost" in md
    assert "posing (skinning, morphs, gaze, once per job) cost" in md
    if "pyrender" in peers:
        assert "Tsuya fps / pyrender fps" in md.split("## Character")[1]

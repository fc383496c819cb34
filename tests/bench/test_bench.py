"""`tsuya bench --quick`: the report is produced with both peers, and the measured errors
are within the bench's stated tolerances (tsuya.bench.run.TOLERANCES). Speed is reported,
never asserted. And the automatic cube size, fitted on the sphere scene, verified on
scenes it was not fitted on."""

from __future__ import annotations

import csv
import json

import pytest

from tsuya.bench import measure, scenes
from tsuya.bench.run import TOLERANCES, check_tolerances
from tsuya.cli import main
from tsuya.cubesize import choose_face_size, load_model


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
    assert res["seconds"] < 60 * 2  # reported; the budget is one minute on this machine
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


def test_quick_errors_within_tolerances(quick):
    _, res = quick
    measured = [r for r in res["rows"] if "p999_int" in r]
    assert len(measured) >= 8
    assert all(r["finite"] for r in measured)
    assert not check_tolerances(res["rows"])
    assert {("cube", "none"), ("direct", "ssaa")} <= set(TOLERANCES)


def test_auto_face_size_in_the_manifest(quick):
    _, res = quick
    auto = [r for r in res["rows"] if r["group"] == "auto"]
    assert auto and all(
        r["env"].startswith("auto") and r["face_size"] in (32, 64, 128, 256, 512, 1024, 2048)
        for r in auto
    )


def test_model_choices_are_monotone():
    m = load_model()
    # a tighter tolerance never picks a smaller face; a larger image never a smaller one
    sizes = [
        choose_face_size(512, [0.3], t)["face_size"] for t in (0.2, 0.1, 0.05, 0.03, 0.02, 0.01)
    ]
    assert sizes == sorted(sizes)
    # where the floor a/n is above the tolerance, the choice says so
    low = choose_face_size(32, [0.3], 0.02)
    assert not low["met"] and low["floor"] > 0.02
    # no face larger than the shading resolution (it would need mipmaps, which blur)
    assert all(
        choose_face_size(n, [0.05], 0.001)["face_size"] <= max(n, 32) for n in (16, 100, 128, 300)
    )
    assert choose_face_size(2048, [0.3], 0.02)["met"]
    assert m.predict(64, 512, 0.3) > m.predict(256, 512, 0.3) > m.floor(512)


# Scenes the model was not fitted on (the fit: the sphere, aa none, footprint 0.15/0.3):
# the bumpy head mesh with its ray-cast reference, a supersampled sphere with a flat
# footprint. The measured error of the chosen size must meet the tolerance (within the
# fit's spread: 25 %).
@pytest.mark.parametrize(
    "scene, res, aa, fp, tol",
    [
        ("head", 256, {"mode": "none"}, (0.25, 0.25), 0.06),
        ("sphere", 192, {"mode": "ssaa", "samples": 2}, (0.5, 0.2), 0.04),
    ],
    ids=["head256", "sphere_ssaa_flat"],
)
def test_auto_face_size_meets_tolerance_off_the_fit_scene(
    renderer, tmp_path, scene, res, aa, fp, tol
):
    spec = scenes.job_spec(
        tmp_path,
        scene,
        res,
        {"mode": "cube", "face_size": "auto", "tolerance": tol},
        aa,
        1,
        level=5,
        footprint=fp,
    )
    r = measure.run_job(renderer, tmp_path, spec)
    choice = r["manifest"]["env"]["face_size_auto"]
    assert choice["tolerance"] == tol and choice["face_size"] == r["manifest"]["env"]["face_size"]
    assert choice["met"]
    e = measure.errors(tmp_path, r, scene, ss=3)
    # the same scene without a cube (direct lookup): its own error (geometry, aliasing) is a
    # floor no face size removes; the cube may not add more than the tolerance allows
    spec["env"] = {"mode": "direct"}
    e_direct = measure.errors(tmp_path, measure.run_job(renderer, tmp_path, spec), scene, ss=3)
    print(
        f"{scene} {res} {aa['mode']}: face {choice['face_size']} predicted {choice['predicted_p999']:.4f} "
        f"measured {e['p999_int']:.4f}, direct {e_direct['p999_int']:.4f} (tol {tol})"
    )
    assert e["p999_int"] <= 1.25 * max(tol, e_direct["p999_int"])
    # and the size is not wasteful: half of it is predicted to miss the tolerance (or is below 32)
    half = choice["face_size"] // 2
    if half >= 32:
        assert load_model().predict(half, choice["shading_resolution"], min(fp)) > tol


def test_quick_character_row(quick):
    """The character row (bench/character.py): the avatar through the full method and its
    two cost variants, pyrender on the same file where installed, in the report; frame 0
    against the float64 reference within the bounds tests/gl/test_materials.py holds the
    frame pass to (at 128² a larger share of pixels sits on an edge or a minified texel)."""
    out, res = quick
    rows = [r for r in res["rows"] if r["group"] == "character"]
    peers = {r["peer"] for r in rows}
    assert {"tsuya", "tsuya-no-outlines", "tsuya-blend-opaque"} <= peers
    full = next(r for r in rows if r["peer"] == "tsuya")
    no_ol = next(r for r in rows if r["peer"] == "tsuya-no-outlines")
    assert full["outlines"] and not no_ol["outlines"]
    assert all(
        r["frame_ms"] > 0 and r["cube_rebuilds"] >= r["frames"]
        for r in rows
        if "cube_rebuilds" in r
    )
    acc = full["accuracy"]
    assert acc["finite"] and acc["covered_px"] > 1000
    assert acc["off_share"] < 0.05 and acc["rmse_rest"] < 0.006, acc
    md = (out / "bench-quick.md").read_text()
    assert "## Character: a VRM avatar" in md and "outlines cost" in md and "BLEND cost" in md
    if "pyrender" in peers:
        assert "Tsuya fps / pyrender fps" in md.split("## Character")[1]

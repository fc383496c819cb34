"""Goldens: the sample jobs as they are against tests/goldens/ (reduced goldens: PNG at a
quarter size), `render --check/--update`, keyed by renderer fingerprint (exact on the
same one, thresholds elsewhere), a changed job named field by field and still compared,
and the pytest plugin (`tsuya_golden` fixture, `--tsuya-update-goldens`, `--tsuya-out`).

Regenerate the sample goldens (every frame): `pytest tests/farm/test_goldens.py
--tsuya-update-goldens`, or `tsuya render jobs/NAME.json --check tests/goldens/NAME
--update --golden-scale 0.25 --golden-files png`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.support.paths import GOLDENS, ROOT
from tsuya.farm import goldens
from tsuya.farm.pytest_plugin import assert_matches_golden
from tsuya.spec import load_job

BIN = Path(sys.executable).parent
TSUYA = [str(BIN / "tsuya")] if (BIN / "tsuya").is_file() else [sys.executable, "-m", "tsuya"]
# frame numbers checked on each run (an update renders and keeps every frame)
SAMPLES = {"turntable": [1, 12, 24], "light_sweep": [1, 8, 16], "avatar_turntable": [1]}


def sample(name: str):
    if not (ROOT / "jobs" / "assets" / "head.glb").is_file():
        pytest.skip("demo assets missing: run `make demo` (or `tsuya demo --out jobs/assets`)")
    return load_job(ROOT / "jobs" / f"{name}.json")


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_sample_job_matches_goldens(name, engine, request):
    """The README's `tsuya render jobs/NAME.json --check tests/goldens/NAME`, on a few frames."""
    update = request.config.getoption("--tsuya-update-goldens")
    assert_matches_golden(
        sample(name),
        GOLDENS / name,
        frames=None if update else SAMPLES[name],
        engine=engine,
        update=update,
        golden_scale=0.25,
        golden_files="png",
    )
    meta = json.loads(next((GOLDENS / name).glob("*/golden.json")).read_text())
    job = sample(name).spec
    assert meta["job"] == json.loads(job.model_dump_json())  # the goldens are of the job as shipped
    assert len(meta["frames"]) == job.frame_count() and meta["factor"] == 4


def test_goldens_stay_small():
    total = sum(p.stat().st_size for p in GOLDENS.rglob("*") if p.is_file())
    assert 0 < total < 600_000


def tsuya(*args) -> subprocess.CompletedProcess:
    return subprocess.run([*TSUYA, *map(str, args)], capture_output=True, text=True, timeout=240)


@pytest.fixture
def ball_job(tmp_path) -> Path:
    import trimesh

    from tsuya.io.images import write_png

    trimesh.creation.icosphere(subdivisions=2).export(tmp_path / "ball.obj")
    write_png(tmp_path / "dot.png", np.full((8, 8, 4), 255, np.uint8))
    job = {
        "version": 1,
        "name": "ball",
        "mesh": {"path": "ball.obj"},
        "resolution": [40, 32],
        "highlights": [{"texture": "dot.png", "footprint": [0.3, 0.3]}],
        "sequence": {"kind": "turntable", "frames": 3, "degrees": 90},
        "outputs": {"dir": "renders", "name": "ball", "exr": {"aovs": ["Z"]}, "png": {"bits": 8}},
    }
    (tmp_path / "job.json").write_text(json.dumps(job))
    return tmp_path / "job.json"


def test_render_check_and_update(ball_job, tmp_path):
    gold = tmp_path / "goldens"
    r = tsuya("render", ball_job, "--check", gold, "--quiet")
    assert r.returncode == 2 and "no goldens in" in r.stderr  # nothing to check against yet
    r = tsuya("render", ball_job, "--check", gold, "--update", "--quiet")
    assert r.returncode == 0, r.stderr
    sets = [d for d in gold.iterdir() if d.is_dir()]
    assert len(sets) == 1
    meta = json.loads((sets[0] / "golden.json").read_text())
    index = json.loads((gold / "goldens.json").read_text())
    assert index["reference"] == sets[0].name == goldens.set_key(meta["fingerprint"])
    assert sorted(p.name for p in sets[0].glob("ball.*")) == [
        f"ball.000{n}.{e}" for n in (1, 2, 3) for e in ("exr", "png")
    ]
    # same fingerprint: exact
    r = tsuya("render", ball_job, "--check", gold, "--frames", "2-3", "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "check: 2 frames against" in r.stdout and "(exact): PASS" in r.stdout
    # a golden that differs by one 8-bit step in one pixel fails the exact check ...
    from tsuya.io.images import read_pixels_raw, write_png

    png = sets[0] / "ball.0002.png"
    px, _ = read_pixels_raw(png)
    codes = np.round(px * 255).astype(np.uint8)
    codes[16, 20, 0] ^= 1
    write_png(png, codes)
    r = tsuya("render", ball_job, "--check", gold, "--quiet")
    assert r.returncode == 1 and "check: frame 2: FAILURE" in r.stdout
    assert (ball_job.parent / "renders" / "golden_diff" / "ball.0002.png.diff.png").is_file()
    # ... and passes as another fingerprint would see it: the default thresholds
    other = gold / "other-renderer"
    sets[0].rename(other)
    (gold / "goldens.json").write_text(json.dumps(dict(index, reference="other-renderer")))
    r = tsuya("render", ball_job, "--check", gold, "--quiet")
    assert r.returncode == 0 and "against other-renderer (thresholds): PASS" in r.stdout
    # a changed job does not match its goldens: the fields are named, the pixels compared
    job = json.loads(ball_job.read_text())
    job["highlights"][0]["gamma"] = 0.5
    ball_job.write_text(json.dumps(job))
    r = tsuya("render", ball_job, "--check", gold, "--quiet")
    assert r.returncode == 1
    assert "(thresholds, job differs): FAILURE" in r.stdout
    assert "(highlights[0].gamma: 1.0 -> 0.5)" in r.stdout and "--update to accept" in r.stdout
    assert "check: pixels: 3 PASS" in r.stdout and "check: frame 2: PASS:" in r.stdout, r.stdout
    job["resolution"] = [44, 32]
    ball_job.write_text(json.dumps(job))
    r = tsuya("render", ball_job, "--check", gold, "--quiet")
    assert r.returncode == 1 and "resolution[0]: 40 -> 44" in r.stdout
    assert "check: frame 1: MISMATCH: " in r.stdout and "size 44x32 vs 40x32" in r.stdout


def test_reduced_goldens_exact_and_thresholds(ball_job, tmp_path):
    """--golden-scale 0.5 --golden-files png: half-size PNGs only; the exact check still
    sees a one-step change in one full-size pixel (the recorded hashes), the thresholds
    compare the reduced frames; a changed job still compares them, with a diff."""
    gold = tmp_path / "g"
    r = tsuya(
        "render",
        ball_job,
        "--check",
        gold,
        "--update",
        "--golden-scale",
        "0.5",
        "--golden-files",
        "png",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    (key,) = [d for d in gold.iterdir() if d.is_dir()]
    assert sorted(p.name for p in key.glob("ball.*")) == [f"ball.000{n}.png" for n in (1, 2, 3)]
    from tsuya.io.images import read_pixels_raw

    px, _ = read_pixels_raw(key / "ball.0002.png")
    assert px.shape == (16, 20, 4)
    meta = json.loads((key / "golden.json").read_text())
    assert (meta["scale"], meta["factor"], meta["files"]) == (0.5, 2, "png")
    r = tsuya("render", ball_job, "--check", gold, "--quiet")
    assert r.returncode == 0 and "(exact): PASS" in r.stdout, r.stdout
    # one full-size pixel one step off: the hash says so, even where the box hides it
    meta["frames"][1]["pixel_sha256"]["png"] = "0" * 64
    (key / "golden.json").write_text(json.dumps(meta))
    r = tsuya("render", ball_job, "--check", gold, "--quiet")
    assert (
        r.returncode == 1
        and "check: frame 2: FAILURE" in r.stdout
        and "pixel hash differs" in r.stdout
    )
    # another renderer: the thresholds on the reduced frames
    key.rename(gold / "other")
    (gold / "goldens.json").write_text(json.dumps({"reference": "other"}))
    r = tsuya("render", ball_job, "--check", gold, "--quiet")
    assert r.returncode == 0 and "against other (thresholds): PASS" in r.stdout
    job = json.loads(ball_job.read_text())
    job["light"] = {"rx": 70, "ry": 120}
    ball_job.write_text(json.dumps(job))
    r = tsuya("render", ball_job, "--check", gold, "--quiet")
    assert r.returncode == 1 and "light.rx: " in r.stdout and " -> 70" in r.stdout
    assert "check: frame 2: FAILURE" in r.stdout
    assert (ball_job.parent / "renders" / "golden_diff" / "ball.0002.png.diff.png").is_file()
    # shaping goldens needs --update; a scale that is not 1/k is refused
    r = tsuya("render", ball_job, "--check", gold, "--golden-scale", "0.5", "--quiet")
    assert r.returncode == 2 and "add --update" in r.stderr
    r = tsuya("render", ball_job, "--check", gold, "--update", "--golden-scale", "0.3", "--quiet")
    assert r.returncode == 2 and r.stderr.startswith("tsuya: error: golden-scale: must be 1/k")


def test_pytest_plugin_in_a_users_suite(ball_job, tmp_path):
    """A user's suite: one line with the `tsuya_golden` fixture (the pytest11 entry point),
    frames numbered as the CLI numbers them; a failure keeps its renders and diffs in
    --tsuya-out and names the flag that updates."""
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "test_mine.py").write_text(
        "def test_ball(tsuya_golden):\n"
        f"    tsuya_golden({str(ball_job)!r}, {str(tmp_path / 'g')!r}, frames=[1, 3])\n"
    )
    run = lambda *a: subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *a],
        capture_output=True,
        text=True,
        cwd=suite,
        timeout=240,
    )
    r = run()
    assert r.returncode == 1 and "no goldens in" in r.stdout
    assert "make them with pytest --tsuya-update-goldens" in r.stdout
    r = run("--tsuya-update-goldens")
    assert r.returncode == 0, r.stdout
    (key,) = [d for d in (tmp_path / "g").iterdir() if d.is_dir()]
    assert sorted(p.name for p in key.glob("*.png")) == ["ball.0001.png", "ball.0003.png"]
    r = run()
    assert r.returncode == 0, r.stdout
    assert "1 passed" in r.stdout
    # a golden one step off in one pixel: the test fails, its frames and diffs are kept
    from tsuya.io.images import read_pixels_raw, write_png

    px, _ = read_pixels_raw(key / "ball.0003.png")
    codes = np.round(px * 255).astype(np.uint8)
    codes[16, 20, 0] ^= 1
    write_png(key / "ball.0003.png", codes)
    out = tmp_path / "kept"
    r = run("--tsuya-out", out)
    assert r.returncode == 1 and "check: frame 3: FAILURE" in r.stdout
    (folder,) = out.iterdir()
    assert f"frames and diffs kept in {folder}" in r.stdout
    assert (folder / "ball.0003.png").is_file()
    assert (folder / "golden_diff" / "ball.0003.png.diff.png").is_file()
    # a changed job names the pytest flag, not the CLI's
    job = json.loads(ball_job.read_text())
    job["highlights"][0]["gamma"] = 0.5
    ball_job.write_text(json.dumps(job))
    r = run("--tsuya-out", out)
    assert r.returncode == 1 and "(pytest --tsuya-update-goldens to accept the new job)" in r.stdout

"""Goldens: the sample jobs (small) against tests/goldens/, `render --check/--update`,
keyed by renderer fingerprint (exact on the same one, thresholds elsewhere), and the
pytest plugin (`tsuya_golden` fixture, `--tsuya-update-goldens`).

Regenerate the sample goldens: `pytest tests/test_goldens.py --tsuya-update-goldens`."""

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
from tsuya.spec import parse_spec

BIN = Path(sys.executable).parent
TSUYA = [str(BIN / "tsuya")] if (BIN / "tsuya").is_file() else [sys.executable, "-m", "tsuya.cli"]
# the sample jobs at 96 x 96 (cube faces 64), a few frames each: 0-based frame indices
SAMPLES = {"turntable": [0, 11, 23], "light_sweep": [0, 5, 10, 15], "avatar_turntable": [0]}


def small(name: str):
    if not (ROOT / "jobs" / "assets" / "head.glb").is_file():
        pytest.skip("demo assets missing: run `make demo` (or `tsuya demo --out jobs/assets`)")
    d = json.loads((ROOT / "jobs" / f"{name}.json").read_text())
    d["resolution"] = [96, 96]
    d["env"]["face_size"] = 64
    return parse_spec(d, ROOT / "jobs")


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_sample_job_matches_goldens(name, renderer, request):
    """One line per job: render it small and assert it matches tests/goldens/NAME."""
    update = request.config.getoption("--tsuya-update-goldens")
    assert_matches_golden(
        small(name), GOLDENS / name, frames=SAMPLES[name], renderer=renderer, update=update
    )


def test_goldens_stay_small():
    total = sum(p.stat().st_size for p in GOLDENS.rglob("*") if p.is_file())
    assert 0 < total < 400_000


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
    # a changed job does not match its goldens
    job = json.loads(ball_job.read_text())
    job["resolution"] = [44, 32]
    ball_job.write_text(json.dumps(job))
    r = tsuya("render", ball_job, "--check", gold, "--quiet")
    assert r.returncode == 1 and "run --update" in r.stdout


def test_pytest_plugin_in_a_users_suite(ball_job, tmp_path):
    """A user's suite: one line with the `tsuya_golden` fixture (the pytest11 entry point)."""
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "test_mine.py").write_text(
        "def test_ball(tsuya_golden):\n"
        f"    tsuya_golden({str(ball_job)!r}, {str(tmp_path / 'g')!r}, frames=[0, 2])\n"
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
    r = run("--tsuya-update-goldens")
    assert r.returncode == 0, r.stdout
    r = run()
    assert r.returncode == 0, r.stdout
    assert "1 passed" in r.stdout

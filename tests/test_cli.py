"""The `tsuya` command, run as a subprocess (the installed console script)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tests.support.paths import DOCS, ROOT
from tsuya.io.images import read_pixels_raw, write_png
from tsuya.method.angles import relative
from tsuya.spec import HighlightLayer, json_schema, key_path, keys_schema, load_keys

_SCRIPT = Path(sys.executable).with_name("tsuya")
TSUYA = [str(_SCRIPT)] if _SCRIPT.is_file() else [sys.executable, "-m", "tsuya.cli"]


def tsuya(*args, cwd=None, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*TSUYA, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=timeout
    )


KEYS = {
    "version": 1,
    "interpolation": "smooth",
    "v_range": [0.2, 0.8],
    "keys": [
        {"view": {"rx": 0, "ry": 0}, "light": {"rx": -30, "ry": -60}, "u": 0.3, "v": 0.35},
        {"view": {"rx": 0, "ry": 0}, "light": {"rx": 0, "ry": 0}, "u": 0.5, "v": 0.5},
        {"view": {"rx": 0, "ry": 0}, "light": {"rx": 40, "ry": 90}, "u": 0.9, "v": 0.7},
    ],
}


@pytest.fixture
def job_dir(tmp_path) -> Path:
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.export(tmp_path / "ball.obj")
    write_png(tmp_path / "dot.png", np.full((8, 8, 4), 255, np.uint8))
    (tmp_path / "keys.json").write_text(json.dumps(KEYS))
    job = {
        "version": 1,
        "name": "cli",
        "mesh": {"path": "ball.obj"},
        "resolution": [48, 32],
        "highlights": [{"texture": "dot.png", "keys": "keys.json"}],
        "sequence": {"kind": "turntable", "frames": 3, "degrees": 90},
        "outputs": {"dir": "renders", "name": "ball", "exr": {"aovs": ["Z"]}, "png": None},
    }
    (tmp_path / "job.json").write_text(json.dumps(job))
    return tmp_path


def write_job(d: Path, change: dict, name="bad.json") -> Path:
    job = json.loads((d / "job.json").read_text())
    job.update(change)
    (d / name).write_text(json.dumps(job))
    return d / name


def test_render_writes_frames_and_manifest(job_dir):
    r = tsuya("render", job_dir / "job.json")
    assert r.returncode == 0
    # not a terminal: one progress line per frame on stderr (for farms), nothing else
    assert r.stderr.splitlines() == [f"tsuya: frame {k}/3 done (frame {k})" for k in (1, 2, 3)]
    out = job_dir / "renders"
    assert sorted(p.name for p in out.iterdir()) == [
        "ball.0001.exr",
        "ball.0002.exr",
        "ball.0003.exr",
        "manifest.json",
    ]
    assert r.stdout.startswith("3 frames in ")
    assert str(out) in r.stdout
    m = json.loads((out / "manifest.json").read_text())
    assert [f["frame"] for f in m["frames"]] == [1, 2, 3]
    px, info = read_pixels_raw(out / "ball.0002.exr")
    assert px.shape == (32, 48, 5)
    assert int(np.count_nonzero(~np.isfinite(px))) == 0
    assert 0.1 < float((px[..., info["channels"].index("A")] > 0.5).mean()) < 0.5


def test_render_frames_subset_and_out(job_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli_out")
    r = tsuya("render", job_dir / "job.json", "--frames", "2-3", "--out", out, "--quiet")
    assert r.returncode == 0
    assert sorted(p.name for p in out.glob("*.exr")) == ["ball.0002.exr", "ball.0003.exr"]
    assert r.stdout.startswith("2 frames in ")
    r = tsuya("render", job_dir / "job.json", "--frames", "1", "--out", out, "--quiet")
    assert r.returncode == 0
    m = json.loads((out / "manifest.json").read_text())
    assert [f["frame"] for f in m["frames"]] == [1, 2, 3]
    assert m["last_run"]["frames"] == 1
    assert not (job_dir / "renders").exists()


def one_error_line(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("tsuya: error: ")
    return lines[0].removeprefix("tsuya: error: ")


@pytest.mark.parametrize(
    "change, field, phrase",
    [
        ({"resolution": [0, 32]}, "resolution[0]", "greater than or equal to 1"),
        ({"mesh": {"path": "nowhere.obj"}}, "mesh.path", "file not found"),
        # the CLI may name files outside the job folder (the service may not: test_scene)
        ({"mesh": {"path": "../missing/ball.obj"}}, "mesh.path", "file not found"),
        (
            {"highlights": [{"texture": "dot.png", "gamma": 1.5}]},
            "highlights[0].gamma",
            "less than or equal to 1",
        ),
        ({"sequence": {"kind": "spin"}}, "sequence", "does not match any of the expected tags"),
        ({"colour": 1}, "colour", "Extra inputs are not permitted"),
        ({"version": 2}, "version", "unsupported spec version"),
    ],
)
def test_bad_spec_is_one_line_exit_2(job_dir, change, field, phrase):
    msg = one_error_line(tsuya("render", write_job(job_dir, change)))
    assert msg.startswith(f"{field}: ")
    assert phrase in msg


def test_bad_key_file_is_one_line(job_dir):
    (job_dir / "nan.json").write_text(
        '{"keys": [{"view": {"rx": 0, "ry": 0}, "light": {"rx": 0, "ry": 0}, "u": NaN, "v": 0.5}]}'
    )
    msg = one_error_line(
        tsuya(
            "render",
            write_job(job_dir, {"highlights": [{"texture": "dot.png", "keys": "nan.json"}]}),
        )
    )
    assert msg.startswith("highlights[0].keys: not valid JSON")
    assert "NaN is not allowed" in msg


def test_bad_mesh_is_one_line(job_dir):
    (job_dir / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n")
    msg = one_error_line(tsuya("render", write_job(job_dir, {"mesh": {"path": "nan.obj"}})))
    assert msg.startswith("mesh.path: ")
    assert "non-finite positions" in msg


def test_unreadable_job_file_is_one_line(job_dir):
    (job_dir / "broken.json").write_text("{ not json")
    msg = one_error_line(tsuya("render", job_dir / "broken.json"))
    assert msg.startswith("job: not valid JSON")
    msg = one_error_line(tsuya("render", job_dir / "missing.json"))
    assert msg.startswith("job: file not found")


@pytest.mark.parametrize(
    "frames, phrase",
    [("7", "outside the job's frames 1-3"), ("x", "cannot read 'x'"), ("3-1", "empty range")],
)
def test_bad_frames_is_one_line(job_dir, frames, phrase):
    msg = one_error_line(tsuya("render", job_dir / "job.json", "--frames", frames))
    assert msg.startswith("frames: ")
    assert phrase in msg
    assert not (job_dir / "renders").exists()


@pytest.mark.parametrize(
    "view, light",
    [
        ((0.0, 0.0), (-30.0, -60.0)),
        ((0.0, 0.0), (-10.0, 20.0)),
        ((15.0, 170.0), (-20.0, -150.0)),
        ((0.0, 0.0), (40.0, 150.0)),
    ],
)
def test_keys_prints_the_interpolated_position(job_dir, view, light):
    r = tsuya("keys", job_dir / "keys.json", "--view", *view, "--light", *light)
    assert (r.returncode, r.stderr) == (0, "")
    out = json.loads(r.stdout)
    path = key_path(HighlightLayer(texture="-"), load_keys(job_dir / "keys.json"), "keys")
    drx, dry = relative(view, light)
    u, v = path.at(drx, dry)
    assert (out["drx"], out["dry"]) == pytest.approx((drx, dry))
    assert out["u"] == pytest.approx(u, abs=1e-9)
    assert out["v"] == pytest.approx(v, abs=1e-9)
    assert (out["interpolation"], out["keys"]) == ("smooth", 3)
    assert 0.2 <= out["v"] <= 0.8


def test_keys_at_a_key_and_relative(job_dir):
    r = tsuya("keys", job_dir / "keys.json", "--relative", -30, -60)
    out = json.loads(r.stdout)
    assert (out["u"], out["v"]) == pytest.approx((0.3, 0.35), abs=1e-9)
    # no keys: the fixed position
    (job_dir / "none.json").write_text('{"version": 1}')
    out = json.loads(tsuya("keys", job_dir / "none.json", "--fixed", 0.25, 0.75).stdout)
    assert (out["u"], out["v"], out["keys"]) == (0.25, 0.75, 0)


def test_keys_prints_the_footprint_shape_when_keyed(job_dir):
    shaped = {
        "version": 1,
        "interpolation": "linear",
        "keys": [
            {"view": {"rx": 0, "ry": 0}, "light": {"rx": 0, "ry": -60}, "u": 0.4, "v": 0.5,
             "rotation": 30, "opacity": 0.2},
            {"view": {"rx": 0, "ry": 0}, "light": {"rx": 0, "ry": 60}, "u": 0.6, "v": 0.5,
             "rotation": -30, "scale": [2, 0.5]},
        ],
    }  # fmt: skip
    (job_dir / "shaped.json").write_text(json.dumps(shaped))
    out = json.loads(tsuya("keys", job_dir / "shaped.json", "--relative", 0, 30).stdout)
    assert out["u"] == pytest.approx(0.55) and out["rotation"] == pytest.approx(-15.0)
    assert out["scale"] == [2.0, 0.5] and out["opacity"] == 0.2
    plain = json.loads(tsuya("keys", job_dir / "keys.json", "--relative", 0, 30).stdout)
    assert "rotation" not in plain  # files without shape keys print as before


def test_keys_conflict_is_one_line(job_dir):
    bad = dict(
        KEYS,
        keys=KEYS["keys"]
        + [{"view": {"rx": 0, "ry": 0}, "light": {"rx": 0, "ry": 360}, "u": 0.6, "v": 0.5}],
    )
    (job_dir / "conflict.json").write_text(json.dumps(bad))
    msg = one_error_line(tsuya("keys", job_dir / "conflict.json"))
    assert msg.startswith("keys: keys[1] and keys[3]")


def test_render_help():
    r = tsuya("render", "--help")
    assert r.returncode == 0
    assert r.stdout.startswith("usage: tsuya render")
    for opt in ("--frames", "--out", "--quiet", "job"):
        assert opt in r.stdout


def test_schema_writes_json_schemas(tmp_path):
    r = tsuya("schema", "--out", tmp_path / "schemas")
    assert r.returncode == 0
    job = json.loads((tmp_path / "schemas" / "job.schema.json").read_text())
    keys = json.loads((tmp_path / "schemas" / "keys.schema.json").read_text())
    assert job == json_schema() and keys == keys_schema()
    assert job["title"] == "JobSpec" and job["type"] == "object"
    assert job["required"] == ["mesh"]
    assert {"mesh", "camera", "highlights", "sequence", "outputs"} <= set(job["properties"])
    assert keys["title"] == "KeyFile" and "keys" in keys["properties"]
    # every $ref points at a definition that exists
    text = json.dumps(job)
    for ref in {p.split('"')[0] for p in text.split('"$ref": "#/$defs/')[1:]}:
        assert ref in job["$defs"]
    try:
        import jsonschema
    except ImportError:
        return
    jsonschema.Draft202012Validator.check_schema(job)
    jsonschema.Draft202012Validator.check_schema(keys)
    for f in sorted((ROOT / "jobs").glob("*.json")):
        jsonschema.validate(json.loads(f.read_text()), job)


def test_committed_schemas_match_the_code():
    """docs/*.schema.json are what users read: they must be what the code validates
    (regenerate with `tsuya schema --out docs`)."""
    docs = DOCS
    assert json.loads((docs / "job.schema.json").read_text()) == json_schema()
    assert json.loads((docs / "keys.schema.json").read_text()) == keys_schema()
    pytest.importorskip("fastapi")
    from tsuya.server import service_schema

    # FastAPI writes the same API with other details from version to version (an upload's
    # contentMediaType, the validation error's fields): docs/openapi.json is what the
    # image's FastAPI writes (docker/requirements.lock), so an older one cannot match it
    locked = re.search(r"^fastapi==([\d.]+)", (ROOT / "docker/requirements.lock").read_text(), re.M)
    assert locked is not None
    if _release(metadata.version("fastapi"))[:2] < _release(locked[1])[:2]:
        pytest.skip(f"docs/openapi.json is FastAPI {locked[1]}'s (the lock's); this is older")
    assert json.loads((docs / "openapi.json").read_text()) == service_schema()


def _release(version: str) -> tuple[int, ...]:
    return tuple(int(x) for x in re.findall(r"\d+", version)[:3])


def test_an_output_folder_that_is_a_file_is_one_line_and_exit_3(job_dir):
    """An I/O failure (here: --out names a file) is a render failure a farm can act on:
    exit 3 and one line, never a traceback."""
    blocker = job_dir / "not_a_folder"
    blocker.write_text("x")
    r = tsuya("render", job_dir / "job.json", "--out", blocker / "sub", "--quiet")
    assert r.returncode == 3
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tsuya: error: io: ")
    assert "not_a_folder" in lines[0] and "Traceback" not in r.stderr


# ------------------------------------------------------------------ version, logs, farms


def test_version_and_python_m(engine):
    r = tsuya("--version")
    from tsuya import __version__

    assert (r.returncode, r.stdout) == (0, f"tsuya {__version__}\n")
    r = subprocess.run(
        [sys.executable, "-m", "tsuya", "--version", "-v"], capture_output=True, text=True
    )
    assert r.returncode == 0 and r.stdout.startswith(f"tsuya {__version__}\n")
    # (the session's engine: the same GL as the child process's)
    assert f"renderer: {engine.fingerprint}\n" in r.stdout
    r = tsuya()
    assert r.returncode == 2 and "a command is needed" in r.stderr


def test_log_level_and_json_logs(job_dir):
    r = tsuya(
        "render", job_dir / "job.json", "--quiet", "--log-level", "info", "--log-format", "json"
    )
    assert r.returncode == 0, r.stderr
    recs = [json.loads(x) for x in r.stderr.splitlines()]
    assert [x["msg"].split(":")[0] for x in recs] == ["render cli", recs[1]["msg"].split(":")[0]]
    assert recs[0]["level"] == "info" and recs[0]["logger"] == "tsuya.cli"
    assert recs[0]["frames"] == 3 and recs[1]["seconds"] > 0
    # JSON is all of stderr: the progress lines and the one error line too
    r = tsuya("render", job_dir / "job.json", "--log-format", "json", "--progress", "lines")
    assert r.returncode == 0, r.stderr
    recs = [json.loads(x) for x in r.stderr.splitlines()]
    assert [(x["logger"], x["done"], x["total"], x["frame"]) for x in recs] == [
        ("tsuya.progress", k, 3, k) for k in (1, 2, 3)
    ]
    assert recs[0]["msg"] == "frame 1/3 done (frame 1)" and recs[0]["level"] == "info"
    r = tsuya("render", job_dir / "job.json", "--frames", "9", "--log-format", "json")
    assert r.returncode == 2
    (rec,) = [json.loads(x) for x in r.stderr.splitlines()]
    assert (rec["level"], rec["field"], rec["exit_code"]) == ("error", "frames", 2)
    assert rec["msg"] == f"frames: {rec['reason']}" and "outside the job's frames" in rec["reason"]
    # before the command too; the default level (warning) logs nothing on success
    r = tsuya("--log-level", "info", "render", job_dir / "job.json", "--quiet")
    assert "INFO tsuya.cli: render cli: 3 frames" in r.stderr
    assert tsuya("render", job_dir / "job.json", "--quiet").stderr == ""
    # debug: the one error line, and the traceback logged
    r = tsuya("render", job_dir / "missing.json", "--log-level", "debug")
    assert r.returncode == 2 and "tsuya: error: job: file not found" in r.stderr
    assert "Traceback" in r.stderr and "DEBUG tsuya.cli: render failed" in r.stderr


def test_openjd_progress_detected_or_forced(job_dir):
    """Under Open Job Description (its session sets OPENJD_SESSION_WORKING_DIR) progress
    is its protocol on stdout; `--progress openjd` forces it; an error is openjd_fail."""
    env = {**__import__("os").environ, "OPENJD_SESSION_WORKING_DIR": str(job_dir)}
    r = subprocess.run(
        [*TSUYA, "render", str(job_dir / "job.json")], capture_output=True, text=True, env=env
    )
    assert r.returncode == 0 and r.stderr == ""
    lines = r.stdout.splitlines()
    assert lines[:3] == [
        "openjd_status: rendering 3 frames of cli",
        "openjd_progress: 33.3",
        "openjd_status: frame 1/3 done (frame 1)",
    ]
    assert lines[5:7] == ["openjd_progress: 100.0", "openjd_status: frame 3/3 done (frame 3)"]
    r = tsuya("render", job_dir / "job.json", "--progress", "openjd", "--frames", "2")
    assert r.stdout.splitlines()[1:3] == [
        "openjd_progress: 100.0",
        "openjd_status: frame 1/1 done (frame 2)",
    ]
    r = subprocess.run(
        [*TSUYA, "render", str(job_dir / "job.json"), "--frames", "9"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 2
    assert r.stdout == "openjd_fail: frames: frame 9 is outside the job's frames 1-3\n"


BLOCKER = """
import sys, importlib.abc
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, Block())
from tsuya.cli import main
sys.exit(main(sys.argv[1:]))
"""


def without(modules: set[str], *args) -> subprocess.CompletedProcess:
    """`tsuya ARGS` with `modules` impossible to import (as if their extra were missing)."""
    return subprocess.run(
        [sys.executable, "-c", BLOCKER.format(blocked=modules), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    "blocked, args, line, code",
    [
        (
            {"matplotlib"},
            ["assemble", "JOB"],
            "tsuya: error: assemble needs matplotlib: pip install 'tsuya[farm]'",
            3,
        ),
        (
            {"flip_evaluator"},
            ["compare", "A", "A", "--flip"],
            "tsuya: error: compare --flip needs flip_evaluator: pip install 'tsuya[farm]'",
            4,
        ),
        (
            {"pydantic_settings"},
            ["serve"],
            "tsuya: error: serve needs pydantic_settings: pip install 'tsuya[service]'",
            3,
        ),
        (
            {"fastapi"},
            ["worker"],
            "tsuya: error: worker needs fastapi: pip install 'tsuya[service]'",
            3,
        ),
        (
            {"embreex", "rtree"},
            ["bench", "--quick"],
            "tsuya: error: bench needs embreex or rtree: pip install 'tsuya[bench]'",
            3,
        ),
        (
            {"embreex", "rtree"},
            ["inspect", "MESH", "--sheet", "SHEET"],
            "tsuya: error: inspect --sheet needs embreex or rtree: pip install 'tsuya[inspect]'",
            3,
        ),
        (
            {"matplotlib"},
            ["bench", "--quick"],
            "tsuya: error: bench needs matplotlib: pip install 'tsuya[bench]'",
            3,
        ),
    ],
)
def test_missing_optional_package_is_one_line(job_dir, blocked, args, line, code):
    png = job_dir / "dot.png"
    known = {"JOB": job_dir / "job.json", "A": png, "MESH": job_dir / "ball.obj"}
    args = [{**known, "SHEET": job_dir / "sheet.png"}.get(x, x) for x in args]
    r = without(blocked, *args)
    assert (r.returncode, r.stderr) == (code, line + "\n")


def test_missing_package_reached_late_is_one_line_too(job_dir):
    """A package found missing only when a command imports it (not in its up-front
    list) still gives the one line, with compare's file-error code."""
    r = without({"OpenImageIO"}, "compare", job_dir / "dot.png", job_dir / "dot.png")
    assert r.returncode == 4 and r.stderr.startswith("tsuya: error: compare needs OpenImageIO")
    assert "Traceback" not in r.stderr


def test_a_folder_it_may_not_write_names_the_uid_and_the_way_out(job_dir, monkeypatch, capsys):
    """A folder tsuya may not write (in the image: a host folder mounted in, owned by
    another uid than the image's 10001) is one line that names the folder, the uid that
    tried, and `--user`; for serve and worker the storage folder is checked up front."""
    import errno
    import os

    from tsuya.cli import _io_message, main

    line = _io_message(PermissionError(errno.EACCES, "Permission denied", "/shots/tt"))
    assert line.startswith("io: Permission denied: /shots/tt is not writable by uid ")
    assert f"uid {os.getuid()} (gid {os.getgid()})" in line and '--user "$(id -u)' in line
    assert _io_message(OSError(errno.ENOSPC, "No space left on device", "/x")) == (
        "io: No space left on device (/x)"
    )
    store = job_dir / "store"
    real_access = os.access
    monkeypatch.setattr(
        os, "access", lambda p, mode: False if Path(p) == store else real_access(p, mode)
    )
    assert main(["worker", "--storage", str(store)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"tsuya: error: storage: {store} is not writable by {line.split(' by ')[1]}"]

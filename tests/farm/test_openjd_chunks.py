"""Render farms: --frames and --chunk K/N, chunks merging into one manifest (in any order,
concurrently, reruns rewriting the same bytes), determinism whatever the thread count
and chunking, progress lines and exit codes, and the Open Job Description template
checked and run end to end with `openjd`."""

from __future__ import annotations

import functools
import json
import operator
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.support.paths import ROOT
from tsuya.errors import SpecError
from tsuya.sequence import chunk_frames, parse_chunk, parse_frame_ranges

BIN = Path(sys.executable).parent
TSUYA = [str(BIN / "tsuya")] if (BIN / "tsuya").is_file() else [sys.executable, "-m", "tsuya.cli"]
OPENJD = shutil.which("openjd", path=str(BIN)) or shutil.which("openjd")
TEMPLATE = ROOT / "jobs" / "openjd" / "tsuya_render.yaml"
PROGRESS = re.compile(r"^tsuya: frame (\d+)/(\d+) done \(frame (\d+)\)$")


def tsuya(*args, env=None, timeout=240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*TSUYA, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )


def sample_job(d: Path, frames: int = 6, res: int = 64) -> Path:
    """The sample turntable, small: its assets and keys copied next to a variant job file."""
    if not (ROOT / "jobs" / "assets" / "head.glb").is_file():
        pytest.skip("demo assets missing: run `make demo` (or `tsuya demo --out jobs/assets`)")
    shutil.copytree(ROOT / "jobs" / "assets", d / "assets", dirs_exist_ok=True)
    shutil.copytree(ROOT / "jobs" / "keys", d / "keys", dirs_exist_ok=True)
    job = json.loads((ROOT / "jobs" / "turntable.json").read_text())
    job["resolution"] = [res, res]
    job["env"]["face_size"] = 64
    job["sequence"]["frames"] = frames
    (d / "job.json").write_text(json.dumps(job))
    return d / "job.json"


def strip(frames: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in ("timings_ms",)} for r in frames]


# ------------------------------------------------------------------ frame selection


def test_frame_ranges_and_chunks():
    assert parse_frame_ranges("1-100:2,150", 200, 1)[:3] == [1, 3, 5]  # frame numbers
    assert parse_frame_ranges("1-100:2,150", 200, 1)[-1] == 150
    assert len(parse_frame_ranges("1-100:2,150", 200, 1)) == 51
    assert parse_frame_ranges("12,10-11", 5, 10) == [10, 11, 12]  # numbered from first_frame
    with pytest.raises(SpecError, match="frame 15 is outside the job's frames 10-14"):
        parse_frame_ranges("15", 5, 10)
    frames = list(range(10))
    for n in (1, 2, 3, 4, 7, 10, 13):
        chunks = [chunk_frames(frames, k, n) for k in range(1, n + 1)]
        assert functools.reduce(operator.iadd, chunks, []) == frames  # each frame once, in order
        sizes = [len(c) for c in chunks]
        assert max(sizes) - min(sizes) <= 1
        for c in chunks:  # contiguous
            assert c == list(range(c[0], c[0] + len(c))) if c else True
    assert chunk_frames([4, 8, 15, 16, 23, 42], 2, 3) == [15, 16]
    assert parse_chunk("3/8") == (3, 8)
    for bad in ("0/3", "4/3", "3", "a/b", "1/0"):
        with pytest.raises(SpecError):
            parse_chunk(bad)


def test_bad_chunk_and_render_failure_exit_codes(tmp_path):
    job = sample_job(tmp_path, frames=2, res=32)
    r = tsuya("render", job, "--chunk", "4/3")
    assert r.returncode == 2 and r.stderr.startswith("tsuya: error: chunk: ")
    assert len(r.stderr.splitlines()) == 1
    r = tsuya("render", job, "--chunk", "1/3")  # 2 frames: chunk 1 of 3 is empty, nothing to do
    assert r.returncode == 0 and "no frames" in r.stdout
    r = tsuya("render", job, env={"TSUYA_GL_BACKEND": "nope"})
    assert r.returncode == 3 and len(r.stderr.splitlines()) == 1
    assert r.stderr.startswith("tsuya: error: gl.backend: ")


# ------------------------------------------------------------------ chunks, merging, determinism


def test_chunks_merge_deterministic_across_threads_and_reruns(tmp_path):
    """One full render on 1 llvmpipe thread; the same job as 3 chunks on 2 threads, run
    at the same time into one folder (the manifest lock), out of order; then a rerun of
    one chunk. Same pixels (hashes and files), one complete manifest, same bytes."""
    job = sample_job(tmp_path, frames=6)
    full, chunked = tmp_path / "full", tmp_path / "chunked"
    r = tsuya("render", job, "--out", full, "--quiet", env={"LP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    procs = [
        subprocess.Popen(
            [
                *TSUYA,
                "render",
                str(job),
                "--out",
                str(chunked),
                "--chunk",
                f"{k}/3",
                "--progress",
                "lines",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "LP_NUM_THREADS": "2"},
        )
        for k in (3, 1, 2)
    ]
    outs = [p.communicate(timeout=240) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], outs
    for _, err in outs:  # farm-parsable progress, one line per frame
        lines = err.splitlines()
        assert len(lines) == 2 and all(PROGRESS.match(x) for x in lines), err
    m_full = json.loads((full / "manifest.json").read_text())
    m_chunk = json.loads((chunked / "manifest.json").read_text())
    assert [r["frame"] for r in m_chunk["frames"]] == [1, 2, 3, 4, 5, 6]
    assert strip(m_chunk["frames"]) == [
        {k: v for k, v in r.items() if k != "cube_rebuilds"} | {"cube_rebuilds": c["cube_rebuilds"]}
        for r, c in zip(strip(m_full["frames"]), m_chunk["frames"])
    ]
    assert [r["pixel_sha256"] for r in m_chunk["frames"]] == [
        r["pixel_sha256"] for r in m_full["frames"]
    ]
    assert m_chunk["fingerprints"] == [m_full["fingerprint"]]
    from tsuya.io.images import read_pixels_raw

    for r in m_full["frames"]:
        for name in r["files"].values():
            a, _ = read_pixels_raw(full / name)
            b, _ = read_pixels_raw(chunked / name)
            np.testing.assert_array_equal(a, b)
    # a rerun of a chunk rewrites the same bytes, and the manifest keeps every frame
    before = {
        p.name: p.read_bytes() for p in chunked.iterdir() if p.name.startswith("turntable.000")
    }
    r = tsuya(
        "render", job, "--out", chunked, "--chunk", "2/3", "--quiet", env={"LP_NUM_THREADS": "1"}
    )
    assert r.returncode == 0
    after = {
        p.name: p.read_bytes() for p in chunked.iterdir() if p.name.startswith("turntable.000")
    }
    assert before == after
    m2 = json.loads((chunked / "manifest.json").read_text())
    assert strip(m2["frames"]) == [
        dict(x, cube_rebuilds=y["cube_rebuilds"])
        for x, y in zip(strip(m_chunk["frames"]), m2["frames"])
    ]
    assert m2["last_run"]["frames"] == 2
    assert not [p for p in chunked.iterdir() if p.name.startswith(".")]  # no lock or temp files
    # assemble: the manifest is complete, the pictures get written
    r = tsuya("assemble", job, "--out", chunked)
    assert r.returncode == 0, r.stderr
    assert (chunked / "contact_sheet.png").is_file() and (chunked / "keymap.png").is_file()


def test_assemble_reports_missing_frames(tmp_path):
    job = sample_job(tmp_path, frames=4, res=32)
    assert tsuya("render", job, "--frames", "1,3", "--quiet").returncode == 0
    r = tsuya("assemble", job)
    assert (
        r.returncode == 3
        and r.stderr.strip()
        == f"tsuya: error: assemble: 2 frames missing from {(tmp_path / 'out' / 'turntable').resolve()}: 2,4"
    )


# ------------------------------------------------------------------ Open Job Description

needs_openjd = pytest.mark.skipif(
    OPENJD is None, reason="openjd-cli not installed (pip install openjd-cli)"
)


@needs_openjd
def test_openjd_check():
    r = subprocess.run(
        [OPENJD, "check", str(TEMPLATE)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "passes validation" in r.stdout


@needs_openjd
def test_openjd_run_end_to_end(tmp_path):
    """`openjd run` on a subset of the job's frames (2-5 of 6): the Render chunks render
    those, and Assemble checks and pictures those, not all six."""
    job = sample_job(tmp_path, frames=6, res=32)
    out = tmp_path / "farm"
    r = subprocess.run(
        [
            OPENJD,
            "run",
            str(TEMPLATE),
            "--run-dependencies",
            "--output",
            "json",
            "-p",
            f"JobFile={job}",
            "-p",
            f"OutDir={out}",
            "-p",
            "Frames=2-5",
            "-p",
            "ChunkSize=2",
            "-p",
            f"Tsuya={TSUYA[0]}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    res = json.loads(r.stdout)
    assert res["status"] == "success"
    logs = "\n".join(x.get("message", "") for x in res["logs"])
    # tsuya found it runs under OpenJD: its progress and status lines, one per frame
    done = re.findall(r"^openjd_status: frame \d+/\d+ done \(frame (\d+)\)$", logs, re.M)
    assert sorted(map(int, done)) == [2, 3, 4, 5]
    assert re.findall(r"^openjd_progress: ([\d.]+)$", logs, re.M).count("100.0") == 2  # 2 chunks
    m = json.loads((out / "manifest.json").read_text())
    assert [f["frame"] for f in m["frames"]] == [2, 3, 4, 5]
    assert (out / "contact_sheet.png").is_file() and (out / "keymap.png").is_file()
    assert sorted(p.name for p in out.glob("turntable.*.png")) == [
        f"turntable.{n:04d}.png" for n in range(2, 6)
    ]
    # the Assemble step as the template runs it: the subset is complete, the whole is not
    r = tsuya("assemble", job, "--frames", "2-5", "--out", out)
    assert r.returncode == 0, r.stderr
    r = tsuya("assemble", job, "--frames", "1-5", "--out", out)
    assert r.returncode == 3 and f"1 frames missing from {out}: 1" in r.stderr

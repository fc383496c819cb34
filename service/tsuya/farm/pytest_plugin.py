"""A pytest plugin: assert a render against its goldens in one line.

Installed with tsuya (entry point `pytest11: tsuya`), so any test suite gets:

* the fixture ``tsuya_golden``: ``tsuya_golden("jobs/shot.json", "tests/goldens/shot")``
  renders the job (all frames, or ``frames=[1, 12]`` / ``frames="1-8"``, numbered as the
  CLI numbers them, from ``outputs.first_frame``) and fails the test with the compare
  report unless it matches the goldens (exact on the same renderer fingerprint,
  thresholds elsewhere; see `tsuya.farm.goldens`). A job may be given as a path, a
  `tsuya.spec.Job`, or a dict with ``base=`` its folder.
* a failing render keeps its frames and diff images (``golden_diff/``) in
  ``--tsuya-out DIR``/TEST (default: ``tsuya/`` under pytest's temporary base, which
  outlives the run: pytest keeps the last three); the failure message names the folder.
  A passing test's folder is removed.
* ``pytest --tsuya-update-goldens`` rewrites the goldens of this fingerprint instead
  (``golden_scale=``, ``golden_files=`` for reduced goldens, as ``render --update``).
* the fixture ``tsuya_engine``: the process's warm GL engine (`tsuya.rendering.engine`).
* the function ``assert_matches_golden(job, golden_dir, ...)`` for use outside fixtures.

pytest loads this plugin in every run where tsuya is installed, whatever the project:
importing it imports nothing of tsuya's (no numpy, no GL); each function imports what it
needs when it first runs.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path

import pytest

UPDATE_FLAG = "--tsuya-update-goldens"


def _as_job(job, base=None):
    from ..spec import Job, load_job, parse_spec

    if isinstance(job, Job):
        return job
    if isinstance(job, dict):
        if base is None:
            raise ValueError(
                "a job given as a dict needs base= (the folder its paths are relative to)"
            )
        return parse_spec(job, Path(base))
    return load_job(job)


def assert_matches_golden(
    job,
    golden_dir,
    *,
    frames=None,
    base=None,
    out_dir=None,
    engine=None,
    update: bool = False,
    golden_scale: float = 1.0,
    golden_files: str = "all",
):
    """Render `job` (frame numbers `frames`, as the CLI numbers them; all by default) and
    assert that it matches the goldens in `golden_dir`, or with `update` rewrite them.
    Frames and diffs go to `out_dir` (kept) or a temporary folder (removed); `engine`:
    the GL engine (default the process's). Returns the goldens report (None after an
    update)."""
    from ..rendering.batch import render_job
    from ..sequence import pick_frames
    from . import goldens

    j = _as_job(job, base)
    n, first = j.spec.frame_count(), j.spec.outputs.first_frame
    picked = pick_frames(frames, n, first)
    with tempfile.TemporaryDirectory(prefix="tsuya-golden-") as tmp:
        out = Path(out_dir) if out_dir is not None else Path(tmp)
        manifest = render_job(j, frames=picked, out_dir=out, engine=engine)
        if update:
            goldens.update(golden_dir, manifest, out, golden_scale, golden_files)
            return None
        numbers = picked if picked is not None else list(range(first, first + n))
        rep = goldens.check(
            golden_dir,
            manifest,
            out,
            frames=numbers,
            diff_dir=out / "golden_diff",
            update_hint=f"pytest {UPDATE_FLAG}",
        )
        if not rep.ok:
            kept = f"\nframes and diffs kept in {out}" if out_dir is not None else ""
            pytest.fail(
                "render does not match its goldens:\n" + "\n".join(rep.lines()) + kept,
                pytrace=False,
            )
        return rep


def pytest_addoption(parser):
    group = parser.getgroup("tsuya")
    group.addoption(
        UPDATE_FLAG,
        action="store_true",
        default=False,
        help="tsuya_golden: rewrite the goldens of this renderer fingerprint instead of checking",
    )
    group.addoption(
        "--tsuya-out",
        metavar="DIR",
        default=None,
        help="tsuya_golden: keep failing renders and diffs in DIR/TEST "
        "(default: tsuya/ under pytest's temporary base)",
    )


@pytest.fixture(scope="session")
def tsuya_engine():
    """The process's warm GL engine (tsuya.rendering.engine), for the test session."""
    from ..rendering.engine import shared

    return shared().open()


@pytest.fixture(scope="session")
def _tsuya_out(request, tmp_path_factory) -> Path:
    given = request.config.getoption("--tsuya-out")
    return Path(given).resolve() if given else tmp_path_factory.getbasetemp() / "tsuya"


@pytest.fixture
def tsuya_golden(request, tsuya_engine, _tsuya_out):
    """`tsuya_golden(job, golden_dir, frames=None, base=None, golden_scale=1.0,
    golden_files="all")`: render and assert (or update, with --tsuya-update-goldens)."""
    update = request.config.getoption(UPDATE_FLAG)
    folder = _tsuya_out / re.sub(r"[^A-Za-z0-9_.-]+", "_", request.node.nodeid)[-120:]

    def check(job, golden_dir, frames=None, base=None, golden_scale=1.0, golden_files="all"):
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        rep = assert_matches_golden(
            job,
            golden_dir,
            frames=frames,
            base=base,
            out_dir=folder,
            engine=tsuya_engine,
            update=update,
            golden_scale=golden_scale,
            golden_files=golden_files,
        )
        shutil.rmtree(folder, ignore_errors=True)  # it passed: nothing worth keeping
        return rep

    return check

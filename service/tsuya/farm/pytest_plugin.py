"""A pytest plugin: assert a render against its goldens in one line.

Installed with tsuya (entry point `pytest11: tsuya`), so any test suite gets:

* the fixture ``tsuya_golden``: ``tsuya_golden("jobs/shot.json", "tests/goldens/shot")``
  renders the job (all frames, or ``frames=[...]`` 0-based indices) into a temporary
  folder and fails the test with the compare report unless it matches the goldens
  (exact on the same renderer fingerprint, thresholds elsewhere; see `tsuya.goldens`).
  A job may be given as a path, a `tsuya.spec.Job`, or a dict with ``base=`` its folder.
* ``pytest --tsuya-update-goldens`` rewrites the goldens of this fingerprint instead.
* the fixture ``tsuya_renderer``: one warm GL context for the session.
* the function ``assert_matches_golden(job, golden_dir, ...)`` for use outside fixtures.

Importing this module imports no GL: the renderer is made on first use.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest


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
    job, golden_dir, *, frames=None, base=None, out_dir=None, renderer=None, update: bool = False
):
    """Render `job` and assert that it matches the goldens in `golden_dir` (or, with
    `update`, rewrite them). Returns the goldens report (None after an update)."""
    from ..runner import render_job
    from . import goldens

    j = _as_job(job, base)
    with tempfile.TemporaryDirectory(prefix="tsuya-golden-") as tmp:
        out = Path(out_dir) if out_dir is not None else Path(tmp)
        manifest = render_job(j, frames=frames, out_dir=out, renderer=renderer)
        if update:
            goldens.update(golden_dir, manifest, out)
            return None
        first = j.spec.outputs.first_frame
        numbers = [
            first + i for i in (frames if frames is not None else range(j.spec.frame_count()))
        ]
        rep = goldens.check(golden_dir, manifest, out, frames=numbers)
        if not rep.ok:
            pytest.fail(
                "render does not match its goldens:\n" + "\n".join(rep.lines()), pytrace=False
            )
        return rep


def pytest_addoption(parser):
    group = parser.getgroup("tsuya")
    group.addoption(
        "--tsuya-update-goldens",
        action="store_true",
        default=False,
        help="tsuya_golden: rewrite the goldens of this renderer fingerprint instead of checking",
    )


@pytest.fixture(scope="session")
def tsuya_renderer():
    """One warm tsuya Renderer (GL context) for the test session."""
    from ..runner import Renderer

    r = Renderer()
    yield r
    r.release()


@pytest.fixture
def tsuya_golden(request, tsuya_renderer):
    """`tsuya_golden(job, golden_dir, frames=None, base=None)`: render and assert."""
    update = request.config.getoption("--tsuya-update-goldens")

    def check(job, golden_dir, frames=None, base=None):
        from ..gl.context import make_current

        make_current(tsuya_renderer.ctx)
        return assert_matches_golden(
            job, golden_dir, frames=frames, base=base, renderer=tsuya_renderer, update=update
        )

    return check

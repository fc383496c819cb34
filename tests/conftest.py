"""Shared fixtures: the process's warm GL `engine` (tsuya.rendering.engine), and
`failure_dir` for diff images; in CI a test skipped for want of the shared assets fails
(tests/support/ci.py)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from tests.support.ci import pytest_runtest_makereport  # noqa: F401  (the hook)

FAILURES = Path(__file__).parent / "_failures"
# float64 references computed once per content and code (tsuya.bench.refcache)
os.environ.setdefault(
    "TSUYA_REFERENCE_CACHE", str(Path(__file__).parents[1] / ".cache" / "reference")
)
# the pilot's measured settings (tsuya.rendering.pilot), kept per content and code
os.environ.setdefault("TSUYA_CACHE", str(Path(__file__).parents[1] / ".cache"))


# Tests that take tens of seconds each by themselves and whose subject changes rarely:
# `make test` leaves them out, `make test-slow` (and CI) runs them. Node id prefixes.
SLOW = (
    "tests/test_container.py",  # builds the image's venv steps
    "tests/hard_cases/test_hc_inputs.py::test_8192x4096_background",
    "tests/test_accuracy.py::test_auto_antialiases_a_sharp_cel_terminator",  # 16x16 refs
    "tests/test_accuracy.py::test_auto_meets_a_tight_tolerance_on_the_poles_and_the_seam",
    "tests/test_accuracy.py::test_the_defaults_meet_the_tolerance_on_the_sample_characters"
    "[godette_posed_turntable",  # the posed Godette: the unposed one runs in `make test`
    "tests/api/test_faults.py",  # kills workers, the API, Redis and PostgreSQL mid-job
    "tests/api/test_scale.py",
    "tests/api/test_clock.py::test_skewed_worker_clocks_steal_nothing",
    "tests/api/test_multihost.py",
    "tests/api/test_load.py",
    "tests/api/test_fanout.py",
    "tests/bench/test_bench.py",  # a whole quick bench
    "tests/test_docs.py::test_block_runs",  # each block from a fresh demo set-up
    "tests/web/test_editor_godette.py",  # Chromium on the shared Godette
    "tests/web/test_editor_direct.py",
)


def pytest_collection_modifyitems(config, items):
    """Marks the SLOW tests `slow`."""
    for item in items:
        if item.nodeid.startswith(SLOW):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def engine():
    """The process's GL engine (context + program cache), opened for the whole session."""
    from tsuya.rendering.engine import shared

    e = shared().open()
    yield e
    e.close()


@pytest.fixture(autouse=True)
def _gl_error_check(request):
    """For tests that use `engine`: the test runs in one turn of it (its context current
    on the test's thread, as a direct use of `engine.ctx` needs), and GL_NO_ERROR after."""
    if "engine" not in request.fixturenames:
        yield
        return
    e = request.getfixturevalue("engine")
    with e.current() as ctx:
        for _ in range(8):  # drain a flag left by someone else: it is not this test's
            if ctx.error == "GL_NO_ERROR":
                break
        yield
        err = ctx.error
    assert err == "GL_NO_ERROR", f"GL error flag set after {request.node.name}: {err}"


class FailureDir:
    """tests/_failures/<test name>/, created on first write. Images: (H, W, C) float, linear,
    row 0 = top; written as 8-bit sRGB PNG (alpha dropped)."""

    def __init__(self, test_name: str):
        self.path = FAILURES / re.sub(r"[^A-Za-z0-9_.-]+", "_", test_name)

    def save(self, name: str, img: np.ndarray, scale: float = 1.0) -> Path:
        from PIL import Image

        from tsuya.io.color import to_srgb8

        a = np.asarray(img, dtype=np.float64)
        if a.ndim == 2:
            a = a[..., None]
        a = a[..., :3] * scale
        if a.shape[2] == 1:
            a = np.repeat(a, 3, axis=2)
        self.path.mkdir(parents=True, exist_ok=True)
        p = self.path / f"{name}.png"
        Image.fromarray(to_srgb8(a)).save(p)
        return p

    def save_diff(
        self, name: str, reference: np.ndarray, got: np.ndarray, scale: float = 10.0
    ) -> Path:
        """Writes <name>_reference, <name>_gl and <name>_diff (|diff| max over channels x scale)."""
        self.save(f"{name}_reference", reference)
        self.save(f"{name}_gl", got)
        d = np.abs(np.asarray(got, np.float64) - np.asarray(reference, np.float64))
        d = d.max(axis=-1) if d.ndim == 3 else d
        return self.save(f"{name}_diff", d, scale)


@pytest.fixture
def failure_dir(request) -> FailureDir:
    """Where this test writes its diff images when it fails (nothing is written otherwise)."""
    return FailureDir(request.node.name)

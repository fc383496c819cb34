"""In CI (`CI` set to true, as `.ci/run` does), a test skipped for want of the shared
assets (`../shared` beside the checkout: Godette, the real meshes) fails instead: CI
must run them, and a clone without them would otherwise pass while running none.

Loaded by tests/conftest.py; usable on its own as `pytest -p tests.support.ci`.
"""

from __future__ import annotations

import os
import re

import pytest

# what every shared-asset skip says ("shared asset missing: PATH", "the shared assets
# are not beside the checkout")
SHARED_SKIP = re.compile(r"\bshared assets?\b", re.IGNORECASE)


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if not (rep.skipped and in_ci()) or hasattr(rep, "wasxfail"):
        return
    reason = rep.longrepr[2] if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
    reason = reason.removeprefix("Skipped: ")
    if SHARED_SKIP.search(reason):
        rep.outcome = "failed"
        rep.longrepr = (
            f"skipped in CI (CI={os.environ['CI']}): {reason}. CI runs every test: put the "
            "shared assets beside the checkout (../shared)"
        )

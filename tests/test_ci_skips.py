"""CI fails on a shared-asset skip (tests/support/ci.py): with CI=true a test that skips
because ../shared is missing is a failure; other skips stay skips, and without CI the
shared-asset skip is a skip."""

from __future__ import annotations

pytest_plugins = ["pytester"]

TESTS = """
import pytest

def test_needs_godette():
    pytest.skip("shared asset missing: ../shared/assets/godette_vrm/Godette_vrm_v4.vrm")

@pytest.mark.skipif(True, reason="the shared assets are not beside the checkout")
def test_needs_spot():
    pass

def test_needs_a_browser():
    pytest.skip("/usr/bin/chromium is absent")

def test_runs():
    assert True
"""


def test_shared_asset_skips_fail_in_ci(pytester, monkeypatch):
    pytester.makepyfile(test_sample=TESTS)
    monkeypatch.setenv("CI", "true")
    args = ["-p", "tests.support.ci", "-p", "no:cacheprovider"]
    args += ["-W", "ignore::pytest.PytestAssertRewriteWarning"]  # the plugin is imported here
    r = pytester.runpytest(*args)
    r.assert_outcomes(passed=1, skipped=1, failed=1, errors=1)
    r.stdout.fnmatch_lines(["*skipped in CI (CI=true): shared asset missing*"])
    monkeypatch.delenv("CI")
    r = pytester.runpytest(*args)
    r.assert_outcomes(passed=1, skipped=3)

"""Fixtures of the key editor tests: a real `tsuya serve` on loopback, headless Chromium."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.support.service import Server
from tests.web.support import new_page

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    """`tsuya serve --workers 0` (API only: jobs are queued, not rendered), no tokens."""
    s = Server(tmp_path_factory.mktemp("ui-storage"), workers=0).start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is absent (Debian package chromium): the editor tests drive it")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, service):
    with new_page(browser, 1480, 980) as pg:
        yield pg


@pytest.fixture(scope="module")
def client(service):
    """An HTTP client of the module's service (two minutes a request: renders)."""
    with service.client(timeout=120) as c:
        yield c

"""Fixtures of the key editor tests: a real `tsuya serve` on loopback, headless Chromium."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.support.ports import free_port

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


class Service:
    """`tsuya serve --workers 0` (API only: jobs are queued, not rendered) on a free port."""

    def __init__(self, storage: Path):
        self.storage = storage
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {
            **os.environ,
            "TSUYA_STORAGE": str(storage),
            "TSUYA_PORT": str(self.port),
            "TSUYA_HOST": "127.0.0.1",
            "TSUYA_WORKERS": "0",
        }
        env.pop("TSUYA_TOKENS", None)
        storage.mkdir(parents=True, exist_ok=True)
        self.log = open(storage / "serve.log", "ab")  # noqa: SIM115 (lives as long as the process)
        self.p = subprocess.Popen(
            [sys.executable, "-m", "tsuya.cli", "serve"],
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            if self.p.poll() is not None:
                raise RuntimeError(
                    f"tsuya serve exited {self.p.returncode}: "
                    f"{(storage / 'serve.log').read_text()[-2000:]}"
                )
            try:
                if httpx.get(self.url + "/readyz", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        self.stop()
        raise RuntimeError("tsuya serve did not get ready in 60 s")

    def stop(self):
        if self.p.poll() is None:
            os.kill(self.p.pid, signal.SIGTERM)
            try:
                self.p.wait(15)
            except subprocess.TimeoutExpired:
                os.kill(self.p.pid, signal.SIGKILL)
                self.p.wait(5)
        self.log.close()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    s = Service(tmp_path_factory.mktemp("ui-storage"))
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
    ctx = browser.new_context(viewport={"width": 1480, "height": 980}, accept_downloads=True)
    pg = ctx.new_page()
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.errors = errors
    yield pg
    ctx.close()

"""Fixtures of the service tests: the demo assets, a redis-server on loopback."""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import pytest

from tests.support.paths import JOBS
from tests.support.service import Server, free_port


@pytest.fixture(scope="session")
def assets(tmp_path_factory) -> dict[str, Path]:
    """The demo assets plus the demo key files."""
    from tsuya.demo import make_demo_assets

    d = tmp_path_factory.mktemp("assets")
    make_demo_assets(d)
    keys = JOBS / "keys"
    for k in ("hair_band.json", "sparkle.json"):
        shutil.copy(keys / k, d / k)
    return {p.name: p for p in d.iterdir()}


@pytest.fixture(scope="session")
def redis_url(tmp_path_factory):
    exe = shutil.which("redis-server") or (
        "/usr/bin/redis-server" if Path("/usr/bin/redis-server").exists() else None
    )
    if exe is None:
        pytest.skip(
            "redis-server is not installed (Debian package redis-server): scale-out tests need it"
        )
    port = free_port()
    d = tmp_path_factory.mktemp("redis")
    p = subprocess.Popen(
        [
            exe,
            "--port",
            str(port),
            "--bind",
            "127.0.0.1",
            "--save",
            "",
            "--appendonly",
            "no",
            "--dir",
            str(d),
            "--protected-mode",
            "yes",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    import redis

    r = redis.Redis(port=port)
    for _ in range(100):
        try:
            r.ping()
            break
        except redis.ConnectionError:
            time.sleep(0.05)
    yield f"redis://127.0.0.1:{port}/0"
    p.terminate()
    p.wait(10)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """A `tsuya serve` with one worker and default settings, for a module's tests."""
    s = Server(tmp_path_factory.mktemp("server"), workers=1).start()
    yield s
    s.stop()

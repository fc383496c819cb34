"""Fixtures of the service tests: the demo assets, redis-server and PostgreSQL on loopback
(started here, stopped here), a one-worker `tsuya serve`."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.support.paths import JOBS
from tests.support.service import PostgresServer, RedisServer, Server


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


@pytest.fixture
def redis_server(tmp_path):
    """A redis-server of the test's own (it may kill and restart it)."""
    try:
        r = RedisServer(tmp_path / "redis").start()
    except FileNotFoundError as e:
        pytest.skip(f"{e} is not installed: the scale-out tests need it")
    yield r
    r.stop()


@pytest.fixture(scope="session")
def redis_url(tmp_path_factory):
    try:
        r = RedisServer(tmp_path_factory.mktemp("redis")).start()
    except FileNotFoundError as e:
        pytest.skip(f"{e} is not installed: the scale-out tests need it")
    yield r.url
    r.stop()


@pytest.fixture(scope="session")
def postgres():
    """A PostgreSQL server for the session; each user takes a database of its own."""
    try:
        pg = PostgresServer()
    except FileNotFoundError as e:
        pytest.skip(f"{e} is not installed: the PostgreSQL tests need it")
    pg.start()
    yield pg
    pg.stop()
    pg.remove()


@pytest.fixture
def pg_url(postgres, request):
    """A fresh database on the session's PostgreSQL server."""
    import re

    import psycopg

    name = "t_" + re.sub(r"[^a-z0-9]", "_", request.node.name.lower())[:40]
    with psycopg.connect(postgres.url, autocommit=True) as c:
        c.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")
        c.execute(f"CREATE DATABASE {name}")
    yield postgres.url.rsplit("/", 1)[0] + "/" + name


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """A `tsuya serve` with one worker and default settings, for a module's tests."""
    s = Server(tmp_path_factory.mktemp("server"), workers=1).start()
    yield s
    s.stop()

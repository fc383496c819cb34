"""Leases, reaping and leadership run on the database's clock, not the workers'. Two
`tsuya worker` processes whose clocks are 60 s ahead and 60 s behind render jobs against
PostgreSQL and Redis: neither steals the other's chunks (no retries, every frame once), and
when the one ahead is SIGKILLed its chunk is back in lease time, not 60 s later (before:
the one ahead stole running chunks, the one behind lost its own, and the job failed)."""

from __future__ import annotations

import shutil

import pytest

from tests.support import faults


def test_skewed_worker_clocks_steal_nothing(tmp_path, assets, redis_server, pg_url):
    r = faults.skewed_clocks(tmp_path, assets, pg_url, redis_server.url, lease=3.0)
    print("\nCLOCK", r)
    assert r["done"] == 2 and r["steals"] == 0 and r["hosts_rendered"] == 2, r
    assert r["requeued_after_s"] < 3 * r["lease_s"], r  # in lease time, not 60 s
    assert r["retries"] == 1, r  # the dead worker's chunk, once
    assert {k: r[k] for k in faults.CLEAN} == faults.CLEAN, r


@pytest.fixture(autouse=True)
def _need_redis():
    if shutil.which("redis-server") is None:
        pytest.skip("redis-server is not installed")

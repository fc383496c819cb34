"""Two worker hosts for real: `tsuya worker` processes in network namespaces of their own
(a veth link each, their own loopback), with work folders of their own, that reach the
API's side only through Redis (the queue), PostgreSQL (the job table) and the shared
storage. Both render; one host is killed mid-job (every process on it SIGKILLed, its link
down); both jobs complete with every frame once and whole, and no host leaves work in the
shared storage."""

from __future__ import annotations

import shutil

import pytest

from tests.support import faults
from tests.support.netns import Hosts


@pytest.fixture
def hosts():
    if shutil.which("redis-server") is None:
        pytest.skip("redis-server is not installed")
    why = Hosts.allowed()
    if why:
        pytest.skip(f"two worker hosts need network namespaces: {why}")
    h = Hosts(2).up()
    yield h
    h.down()


def test_a_worker_host_killed(tmp_path, assets, hosts):
    r = faults.host_killed(tmp_path, assets, hosts)
    print("\nHOSTS", r)
    assert not r["loopback_reached"], r  # the hosts are apart
    assert r["processes_killed"] >= 1 and r["done"] == 2 and r["retries"] >= 1, r
    assert {k: r[k] for k in faults.CLEAN} == faults.CLEAN, r
    assert r["hosts_rendered"] == 2, r
    assert not r["shared_work_left"] and r["host_work_left"] == 0, r

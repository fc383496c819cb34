"""Two worker "hosts": `tsuya worker` processes with work folders of their own that reach the
API only through Redis (the queue), PostgreSQL (the job table) and the shared storage. Both
render; only finished frames reach the shared output folder; every frame is there once."""

from __future__ import annotations

import shutil

import pytest

from tests.support.faults import tally
from tests.support.service import Server, make_spec, upload_all, wait_state


def test_two_worker_hosts_on_postgres_and_redis(tmp_path, assets, redis_server, pg_url):
    storage = tmp_path / "shared"
    api = Server(storage, workers=0, redis_url=redis_server.url, database_url=pg_url).start()
    hosts = [tmp_path / f"host{i}" for i in range(2)]
    workers = [
        api.worker(f"worker{i}.log", "--work-dir", str(h / "work")).start()
        for i, h in enumerate(hosts)
    ]
    try:
        with api.client() as c:
            assert c.get("/readyz").json()["database"] == "postgresql"
            h = upload_all(c, assets)
            ids = [
                c.post(
                    "/v1/jobs",
                    json={"spec": make_spec(h, frames=12, res=64, name=f"m{i}"), "chunk_size": 1},
                ).json()["id"]
                for i in range(2)
            ]
            jobs = [wait_state(c, j, timeout=180) for j in ids]
            assert [j["state"] for j in jobs] == ["done", "done"], jobs
            assert tally(storage, c, ids, 12) == {
                "lost": 0,
                "duplicated": 0,
                "corrupt": 0,
                "tmp_files": 0,
            }
            who = set()
            for jid in ids:
                man = c.get(f"/v1/jobs/{jid}/artifacts/manifest.json").json()
                who |= set(man["service"]["workers"])
            assert len(who) == 2, who  # both hosts rendered
    finally:
        for w in workers:
            w.stop()
        api.stop()
    # nothing rendered in the shared storage, and no work left behind on either host
    assert not (storage / "work").exists()
    for h in hosts:
        assert list((h / "work").iterdir()) == []
    assert not (storage / "tsuya.sqlite").exists()  # the job table lives on the server


@pytest.fixture(autouse=True)
def _need_servers():
    if shutil.which("redis-server") is None:
        pytest.skip("redis-server is not installed")

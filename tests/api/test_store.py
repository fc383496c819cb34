"""The job table's state machine on its own, on SQLite and on a real PostgreSQL server: each
transition, the stale and repeated messages it drops, and races (threads claiming the same
chunk, submissions racing the active-job bound) where exactly one may win."""

from __future__ import annotations

import threading
import time
import uuid

import pytest

from tsuya.errors import Conflict, NotFound, QueueFull, TooLarge
from tsuya.jobs.db import Database, PostgresDatabase, SqliteDatabase
from tsuya.jobs.retry import backoff
from tsuya.jobs.store import Store


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request, tmp_path):
    if request.param == "sqlite":
        s = Store(SqliteDatabase(tmp_path / "t.sqlite"))
    else:
        s = Store(PostgresDatabase(request.getfixturevalue("pg_url")))
    yield s
    s.db.close()


def job(store, chunks=((0, 1), (2, 3)), owner="o", max_active=100, key=None, per_owner=None):
    jid = uuid.uuid4().hex
    ok = store.insert_job(
        {
            "id": jid,
            "owner": owner,
            "name": "n",
            "spec": "{}",
            "request_hash": "h",
            "idem_key": key,
            "frames_total": sum(len(c) for c in chunks),
            "chunk_size": 2,
            "animation": None,
        },
        [list(c) for c in chunks],
        ["a" * 64],
        max_active,
        per_owner,
    )
    return jid if ok else None


def test_database_declares_its_hooks():
    """The base declares every hook a database provides (an ABC): a subclass that lacks
    one cannot be made, and both drivers provide them all."""
    hooks = {"_connect", "_run", "_many", "_lock", "_notify", "_errors", "tx"}
    assert Database.__abstractmethods__ == hooks
    assert not SqliteDatabase.__abstractmethods__
    assert not PostgresDatabase.__abstractmethods__

    class NoLock(SqliteDatabase):
        _lock = Database._lock  # the abstract declaration again: the hook is missing

    with pytest.raises(TypeError, match="_lock"):
        NoLock(":memory:")


def test_claim_takes_the_current_attempt_once(store):
    j = job(store)
    assert store.unsent() == [(j, 0, 1), (j, 1, 1)]
    c = store.claim(j, 0, 1, "w1", 30)
    assert c is not None and c["spec"] == "{}" and c["attempt"] == 1
    assert store.claim(j, 0, 1, "w2", 30) is None  # a repeated message
    assert store.job(j)["state"] == "running"
    assert store.running([j]) == {j: (1, 0)}
    # requeued (the lease ran out): the old attempt's message is stale
    assert store.requeue(j, 0, 1, delay=0, error="lost")
    assert store.claim(j, 0, 1, "w2", 30) is None
    assert store.unsent()[0] == (j, 0, 2)
    assert store.claim(j, 0, 2, "w2", 30)["attempt"] == 2
    assert store.job(j)["retries"] == 1


def test_renew_finish_and_progress(store):
    j = job(store)
    v0 = store.job(j)["version"]
    store.claim(j, 0, 1, "w", 30)
    assert store.renew(j, 0, 1, "w", 30, progress=1)
    assert not store.renew(j, 0, 1, "other", 30)  # not its chunk
    assert store.running([j]) == {j: (1, 1)}
    assert store.finish(j, 0, 1, "w", 1.5) == (True, False)
    assert store.finish(j, 0, 1, "w", 1.5) == (False, False)  # once
    store.claim(j, 1, 1, "w", 30)
    assert store.finish(j, 1, 1, "w", 0.5) == (True, True)
    row = store.job(j)
    assert (row["chunks_done"], row["frames_done"], row["render_s"]) == (2, 4, 2.0)
    assert row["version"] > v0
    assert store.finishing() == [j]
    assert store.complete_job(j) and store.job(j)["state"] == "done"
    assert not store.complete_job(j)


def test_expired_requeue_and_handback(store):
    j = job(store)
    store.claim(j, 0, 1, "w", 0.01)
    time.sleep(0.05)
    assert [(r["job_id"], r["idx"]) for r in store.expired()] == [(j, 0)]
    assert store.requeue(j, 0, 1, delay=60)  # backoff: not sent before then
    assert (j, 0, 2) not in store.unsent()
    store.claim(j, 1, 1, "w", 30)
    assert store.requeue(j, 1, 1, "w", failed=False)  # a hand-back at shutdown
    assert store.chunk(j, 1)["failures"] == 0 and store.chunk(j, 0)["failures"] == 1


def test_cancel_and_fail_end_the_job_once(store):
    j = job(store)
    store.claim(j, 0, 1, "w", 30)
    assert store.cancel_job(j) and not store.cancel_job(j) and not store.fail_job(j, "x")
    assert {c["state"] for c in store.chunks(j)} == {"cancelled"}
    assert not store.renew(j, 0, 1, "w", 30)  # the worker learns it between frames
    assert store.claim(j, 1, 1, "w", 30) is None
    j2 = job(store)
    assert store.fail_job(j2, "chunk 0 failed") and store.job(j2)["error"] == "chunk 0 failed"
    assert store.delete_job(j) and store.job(j) is None and store.chunks(j) == []
    j3 = job(store)
    assert not store.delete_job(j3)  # live


def test_sent_marks_each_chunk_once_and_counts_waiting(store):
    j = job(store, chunks=[(i,) for i in range(5)])
    batch = store.unsent()
    assert [b[0] for b in batch] == [j] * 5
    assert store.mark_sent(batch) == batch and store.mark_sent(batch) == []
    assert store.unsent() == []
    n, oldest = store.waiting(-1.0, 2)  # sent more than -1 s ago: all of them
    assert n == 5 and oldest == batch[:2]
    assert store.waiting(60.0, 2) == (0, [])
    store.unmark_sent(batch[3:])
    assert store.unsent() == batch[3:]
    # re-sending: only chunks marked at least the given seconds ago
    assert store.mark_sent(batch[:2], older=60.0) == []
    assert store.mark_sent(batch[:2], older=-1.0) == batch[:2]


def test_claim_race_has_one_winner(store):
    j = job(store, chunks=[(0,)])
    wins, barrier = [], threading.Barrier(8)

    def claim(i):
        barrier.wait()
        if store.claim(j, 0, 1, f"w{i}", 30) is not None:
            wins.append(i)

    ts = [threading.Thread(target=claim, args=(i,)) for i in range(8)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert len(wins) == 1


def test_active_bound_is_atomic(store):
    """50 concurrent submissions against max_active_jobs=5: exactly 5 accepted."""
    results, barrier = [], threading.Barrier(50)

    def submit():
        barrier.wait()
        try:
            results.append(job(store, max_active=5) is not None)
        except QueueFull:
            results.append(False)

    ts = [threading.Thread(target=submit) for _ in range(50)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert sum(results) == 5 and store.counts_by_state()["queued"] == 5


def test_per_owner_bound_and_idempotency(store):
    assert job(store, owner="a", per_owner=1)
    with pytest.raises(QueueFull) as e:
        job(store, owner="a", per_owner=1)
    assert e.value.field == "quota"
    assert job(store, owner="b", per_owner=1)
    assert job(store, owner="c", key="k") and job(store, owner="c", key="k") is None


def test_assets_belong_to_owners(store):
    sha = "b" * 64
    assert store.own_asset("a", sha, "image", "png", 100, "x.png")
    assert not store.own_asset("a", sha, "image", "png", 100, "x.png")
    assert store.asset("b", sha) is None and store.asset("a", sha)["filename"] == "x.png"
    assert store.own_asset("b", sha, "image", "png", 100, "y.png")  # the same bytes, B's own
    with pytest.raises(TooLarge):
        store.own_asset("b", "c" * 64, "image", "png", 950, None, quota=1000)
    j = job(store, owner="a")
    store.db.run("UPDATE job_assets SET sha256=? WHERE job_id=?", (sha, j))
    with pytest.raises(Conflict):
        store.disown_asset("a", sha)  # a live job uses it
    store.cancel_job(j)
    store.disown_asset("a", sha)
    with pytest.raises(NotFound):
        store.disown_asset("a", sha)
    assert not store.drop_blob(sha)  # B holds it still
    store.disown_asset("b", sha)
    assert store.drop_blob(sha) and store.blob(sha) is None


def test_leader_lease(store):
    assert store.lead("dispatch", "p1", 0.2)
    assert not store.lead("dispatch", "p2", 0.2)
    assert store.lead("dispatch", "p1", 0.2)
    time.sleep(0.3)
    assert store.lead("dispatch", "p2", 0.2)


def test_backoff_grows_with_jitter_and_a_cap():
    import random

    rng = random.Random(1)
    d = [backoff(n, 2.0, 30.0, rng) for n in (1, 2, 3, 4, 5, 6)]
    assert 1.0 <= d[0] <= 2.0 and 2.0 <= d[1] <= 4.0 and 4.0 <= d[2] <= 8.0
    assert all(15.0 <= x <= 30.0 for x in d[4:])
    assert len({round(backoff(3, 2.0, 30.0, rng), 6) for _ in range(10)}) > 1  # jitter
    assert backoff(0, 2.0, 30.0) == 0.0


def test_a_stale_finish_leaves_no_trace(store, monkeypatch):
    """Worker A is paused inside its finish, right after the transaction's first statement;
    meanwhile the reaper requeues the chunk, B claims it and B finishes it. Whatever the
    database, the chunk ends done exactly once, the other chunk stays queued and the job
    is not reported complete."""
    from tsuya.jobs import db as dbmod

    j = job(store)
    assert store.claim(j, 0, 1, "A", 30) is not None
    paused, release = threading.Event(), threading.Event()
    a_thread: list[threading.Thread] = []

    def pausing(orig):
        def run(self, sql, args=()):
            out = orig(self, sql, args)
            if a_thread and threading.current_thread() is a_thread[0] and not paused.is_set():
                paused.set()
                release.wait(10)
            return out

        return run

    monkeypatch.setattr(dbmod.Tx, "run", pausing(dbmod.Tx.run))
    monkeypatch.setattr(dbmod.Tx, "one", pausing(dbmod.Tx.one))
    results = {}

    def a():
        results["A"] = store.finish(j, 0, 1, "A", 1.0)

    def others():
        results["requeue"] = store.requeue(j, 0, 1, delay=0, error="lost")
        results["claim"] = store.claim(j, 0, 2, "B", 30) is not None
        results["B"] = store.finish(j, 0, 2, "B", 1.0) if results["claim"] else (False, False)

    t = threading.Thread(target=a)
    a_thread.append(t)
    t.start()
    assert paused.wait(10)
    o = threading.Thread(target=others)
    o.start()
    o.join(2.0)  # as far as they get while A holds its place (a lock may hold them)
    release.set()
    t.join(30)
    o.join(30)
    assert not t.is_alive() and not o.is_alive()
    wins = [k for k in ("A", "B") if results.get(k, (False, False))[0]]
    assert len(wins) == 1, results
    assert results[wins[0]] == (True, False), results  # chunk 1 is not done: not the last
    row = store.job(j)
    assert (row["chunks_done"], row["frames_done"]) == (1, 2), row
    assert store.chunk(j, 1)["state"] == "queued" and store.chunk(j, 0)["state"] == "done"
    assert store.finishing() == []


def test_leases_use_the_database_clock(store, monkeypatch):
    """The table's times come from the database: a process whose own clock runs 60 s ahead
    or behind neither sees other leases as expired, nor makes its own longer or shorter,
    nor takes the leader's role early."""
    j = job(store)
    real = time.time
    for i, skew in enumerate((60.0, -60.0)):
        monkeypatch.setattr(time, "time", lambda s=skew: real() + s)
        assert store.claim(j, i, 1, f"w{i}", 5.0) is not None
        lease = store.chunk(j, i)["lease_until"]
        assert abs(lease - (real() + 5.0)) < 2.0, (skew, lease - real())
        assert store.expired() == []
        monkeypatch.setattr(time, "time", real)
    assert store.lead("dispatch", "p1", 5.0)
    monkeypatch.setattr(time, "time", lambda: real() + 60.0)
    assert not store.lead("dispatch", "p2", 5.0)


def test_the_sweeper_finds_every_temporary_name(tmp_path):
    """Hour-old temporary files, as `io.atomic` and the asset links name them, go; fresh ones
    and real files stay."""
    import os

    from tsuya.io.atomic import temp_path
    from tsuya.jobs.assets import Assets
    from tsuya.jobs.reaper import sweep
    from tsuya.settings import Settings

    s = Settings(storage=tmp_path / "st")
    st = Store(SqliteDatabase(s.db_path))
    jd = s.storage / "jobs" / uuid.uuid4().hex
    old, fresh, keep = [], [], []
    for folder, name in (
        (jd / "out", "frame.0001.png"),
        (jd / "parts", "0.json"),
        (s.storage / "previews", "abc.png"),
        (jd / "input", "x.glb"),
        (s.storage / "ui" / "demo-assets", "hair_band.png"),
    ):
        folder.mkdir(parents=True, exist_ok=True)
        real = folder / name
        real.write_bytes(b"x")
        keep.append(real)
        for lst in (old, fresh):
            p = temp_path(real)
            p.write_bytes(b"x")
            lst.append(p)
    hour_ago = time.time() - 3600
    for p in old + keep:
        os.utime(p, (hour_ago, hour_ago))
    st.insert_job(
        {
            "id": jd.name,
            "owner": "o",
            "name": "n",
            "spec": "{}",
            "request_hash": "h",
            "idem_key": None,
            "frames_total": 1,
            "chunk_size": 1,
            "animation": None,
        },
        [[0]],
        [],
        10,
    )
    sweep(s, st, Assets(s, st))
    assert [p for p in old if p.exists()] == []
    assert all(p.exists() for p in fresh + keep)


def test_an_unreachable_database_names_no_host_or_port():
    from tests.support.ports import free_port
    from tsuya.errors import Unavailable

    port = free_port()
    with pytest.raises(Unavailable) as e:
        PostgresDatabase(f"postgresql://postgres@127.0.0.1:{port}/nothing", connect_timeout=1)
    assert "127.0.0.1" not in str(e.value) and str(port) not in str(e.value), str(e.value)
    assert e.value.field == "database"

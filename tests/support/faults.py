"""Fault scenarios against real servers, each returning its figures (jobs, frames, lost,
duplicated, corrupt, seconds to recover): the tests in tests/api/test_faults.py assert on
them and tests/support/service_report.py writes them into docs/service.md. Every server a
scenario starts, it stops."""

from __future__ import annotations

import hashlib
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
from PIL import Image

from tests.support.service import (
    PostgresServer,
    RedisServer,
    Server,
    make_spec,
    upload_all,
    wait_state,
)

CLEAN = {"lost": 0, "duplicated": 0, "corrupt": 0, "tmp_files": 0}


def tally(storage: Path, c: httpx.Client, job_ids: list[str], frames_each: int) -> dict:
    """Lost, duplicated and corrupt frames of done jobs, and leftover temporary files."""
    lost = dup = corrupt = tmp = 0
    for jid in job_ids:
        out = storage / "jobs" / jid / "out"
        names = [p.name for p in out.iterdir()] if out.is_dir() else []
        tmp += sum(n.endswith(".tmp") or n.startswith(".") for n in names)
        r = c.get(f"/v1/jobs/{jid}/artifacts/manifest.json")
        recs = r.json()["frames"] if r.status_code == 200 else []
        numbers = [x["frame"] for x in recs]
        dup += len(numbers) - len(set(numbers))
        lost += frames_each - len(set(numbers))
        for x in recs:
            try:
                px = np.asarray(Image.open(out / x["files"]["png"]))
                ok = hashlib.sha256(px.tobytes()).hexdigest() == x["pixel_sha256"]["png"]
            except (OSError, KeyError):
                ok = False
            corrupt += not ok
    return {"lost": lost, "duplicated": dup, "corrupt": corrupt, "tmp_files": tmp}


def _submit(c, h, n_jobs, frames, chunk, res=64, name="f"):
    return [
        c.post(
            "/v1/jobs",
            json={
                "spec": make_spec(h, frames=frames, res=res, name=f"{name}{i}"),
                "chunk_size": chunk,
            },
        ).json()["id"]
        for i in range(n_jobs)
    ]


def _wait_frames(c, jid, n, timeout=60):
    t0 = time.monotonic()
    while c.get(f"/v1/jobs/{jid}").json()["frames"]["done"] < n:
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"job {jid}: fewer than {n} frames in {timeout} s")
        time.sleep(0.05)


def _finish(c, ids, timeout=180) -> list[dict]:
    return [wait_state(c, j, timeout=timeout) for j in ids]


def redis_killed(tmp: Path, assets, jobs=3, frames=12) -> dict:
    """redis-server SIGKILLed mid-job (no persistence: every message gone) and restarted."""
    redis = RedisServer(tmp / "redis").start()
    storage = tmp / "store"
    api = Server(storage, workers=2, redis_url=redis.url).start()
    try:
        with api.client() as c:
            h = upload_all(c, assets)
            ids = _submit(c, h, jobs, frames, 2)
            _wait_frames(c, ids[0], 2)
            redis.kill()
            t_fault = time.monotonic()
            time.sleep(1.0)
            redis.start()  # the same port, empty
            done = _finish(c, ids)
            recover = time.monotonic() - t_fault
            out = {
                "fault": "Redis SIGKILL + restart (empty)",
                "jobs": jobs,
                "frames": jobs * frames,
            }
            out |= tally(storage, c, ids, frames)
            out["done"] = sum(j["state"] == "done" for j in done)
            out["recover_s"] = round(recover, 1)
            return out
    finally:
        api.stop()
        redis.stop()


def api_killed_mid_enqueue(tmp: Path, assets, chunks=60) -> dict:
    """The API SIGKILLed while its dispatcher sends a job's messages; started again."""
    storage = tmp / "store"
    api = Server(storage, workers=0, max_frames=5000).start()
    with api.client() as c:
        h = upload_all(c, assets)
        r = c.post(
            "/v1/jobs",
            json={"spec": make_spec(h, frames=chunks, res=16, name="enq"), "chunk_size": 1},
        )
        jid = r.json()["id"]
    api.signal(signal.SIGKILL)
    t_fault = time.monotonic()
    api.p.wait(10)
    api.fh.close()
    with sqlite3.connect(storage / "queue.sqlite") as db:  # SqliteHuey's messages
        sent = db.execute("SELECT COUNT(*) FROM task").fetchone()[0]
    api2 = Server(storage, port=api.port, workers=2, max_frames=5000).start()
    try:
        with api2.client() as c:
            (j,) = _finish(c, [jid], timeout=600)
            out = {"fault": "API SIGKILL mid-enqueue", "jobs": 1, "frames": chunks}
            out |= tally(storage, c, [jid], chunks)
            out["done"] = int(j["state"] == "done")
            out["sent_before_kill"] = sent
            out["recover_s"] = round(time.monotonic() - t_fault, 1)
            return out
    finally:
        api2.stop()


def postgres_killed(tmp: Path, assets, pg: PostgresServer, jobs=2, frames=12) -> dict:
    """PostgreSQL SIGKILLed mid-job, started again 2 s later (crash recovery)."""
    storage = tmp / "store"
    api = Server(storage, workers=2, database_url=pg.url).start()
    try:
        with api.client() as c:
            h = upload_all(c, assets)
            ids = _submit(c, h, jobs, frames, 2)
            _wait_frames(c, ids[0], 2)
            pg.kill()
            t_fault = time.monotonic()
            time.sleep(2.0)
            down = c.get(f"/v1/jobs/{ids[0]}").status_code
            ready = c.get("/readyz").status_code
            pg.start()
            done = _finish(c, ids)
            out = {"fault": "PostgreSQL SIGKILL + restart", "jobs": jobs, "frames": jobs * frames}
            out["status_while_down"] = [down, ready]
            out |= tally(storage, c, ids, frames)
            out["done"] = sum(j["state"] == "done" for j in done)
            out["recover_s"] = round(time.monotonic() - t_fault, 1)
            return out
    finally:
        api.stop()


def worker_killed(tmp: Path, assets, frames=16) -> dict:
    """One of two `tsuya worker` processes SIGKILLed while it renders a chunk."""
    redis = RedisServer(tmp / "redis").start()
    storage = tmp / "store"
    api = Server(storage, workers=0, redis_url=redis.url).start()
    ws = [api.worker(f"w{i}.log", "--work-dir", str(tmp / f"work{i}")).start() for i in range(2)]
    try:
        with api.client() as c:
            h = upload_all(c, assets)
            (jid,) = _submit(c, h, 1, frames, 2)
            t0, victim = time.monotonic(), None
            while victim is None:
                assert time.monotonic() - t0 < 60, "no chunk started"
                with sqlite3.connect(storage / "tsuya.sqlite", timeout=30) as db:
                    rows = db.execute(
                        "SELECT worker FROM chunks WHERE job_id=? AND state='running'", (jid,)
                    ).fetchall()
                pids = {int(w.rsplit(":", 1)[1]) for (w,) in rows if w}
                victim = next((w for w in ws if w.p.pid in pids), None)
                time.sleep(0.02)
            victim.signal(signal.SIGKILL)
            t_fault = time.monotonic()
            victim.p.wait(10)
            (j,) = _finish(c, [jid])
            out = {"fault": "worker SIGKILL mid-chunk", "jobs": 1, "frames": frames}
            out |= tally(storage, c, [jid], frames)
            out["done"] = int(j["state"] == "done")
            out["retries"] = j["chunks"]["retries"]
            out["recover_s"] = round(time.monotonic() - t_fault, 1)
            work = tmp / f"work{ws.index(victim)}"
            out["dead_work_folders"] = len(list(work.iterdir())) if work.is_dir() else 0
            return out
    finally:
        for w in ws:
            w.stop()
        api.stop()
        redis.stop()


def api_killed_mid_job(tmp: Path, assets, frames=20) -> dict:
    """`tsuya serve` SIGKILLed mid-job (its worker goes with it) and started again."""
    storage = tmp / "store"
    api = Server(storage, workers=1).start()
    with api.client() as c:
        h = upload_all(c, assets)
        (jid,) = _submit(c, h, 1, frames, 2)
        _wait_frames(c, jid, 4)
    api.signal(signal.SIGKILL)
    t_fault = time.monotonic()
    api.p.wait(10)
    api.fh.close()
    api2 = Server(storage, port=api.port, workers=1).start()
    try:
        with api2.client() as c:
            (j,) = _finish(c, [jid])
            out = {"fault": "API SIGKILL mid-job", "jobs": 1, "frames": frames}
            out |= tally(storage, c, [jid], frames)
            out["done"] = int(j["state"] == "done")
            out["recover_s"] = round(time.monotonic() - t_fault, 1)
            return out
    finally:
        api2.stop()
        api.stop()


def disk_full(tmp: Path, assets, size="300k", frames=24) -> dict:
    """The job's output folder on a small tmpfs that fills mid-job: the job fails cleanly."""
    storage = tmp / "store"
    api = Server(storage, workers=0, max_attempts=2).start()
    mnt = None
    try:
        with api.client() as c:
            h = upload_all(c, assets)
            (jid,) = _submit(c, h, 1, frames, 4, res=256, name="full")
            mnt = storage / "jobs" / jid / "out"
            subprocess.run(
                ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)], check=True
            )
            w = api.worker("w.log", "--work-dir", str(tmp / "work")).start()
            try:
                t0 = time.monotonic()
                (j,) = _finish(c, [jid])
                names = [p.name for p in mnt.iterdir()]
                whole = 0
                for n in names:
                    if n.endswith(".png"):
                        Image.open(mnt / n).load()  # raises on a half-written file
                        whole += 1
                return {
                    "fault": f"output folder on a {size} tmpfs fills",
                    "jobs": 1,
                    "frames": frames,
                    "state": j["state"],
                    "error": j["error"],
                    "tmp_files": sum(n.endswith(".tmp") or n.startswith(".") for n in names),
                    "whole_pngs": whole,
                    "fail_s": round(time.monotonic() - t0, 1),
                }
            finally:
                w.stop()
    finally:
        if mnt is not None:
            subprocess.run(["umount", str(mnt)], check=False)
        api.stop()


# ================================================================ clocks and hosts

SKEW_SITE = """import os, time
_skew = float(os.environ.get("TSUYA_TEST_CLOCK_SKEW") or 0)
if _skew:
    _real = time.time
    time.time = lambda: _real() + _skew
"""


def _pg_chunks(pg_url: str, ids: list[str]) -> list[tuple]:
    import psycopg

    with psycopg.connect(pg_url) as c:
        return c.execute(
            "SELECT job_id, idx, state, attempt, worker FROM chunks WHERE job_id = ANY(%s) "
            "ORDER BY job_id, idx",
            (ids,),
        ).fetchall()


def _holders(rows, procs, state: str) -> set[int]:
    """Which of `procs` (by pid, as worker names end) hold chunks of `rows` in `state`."""
    pids = {int(r[4].rsplit(":", 1)[1]) for r in rows if r[2] == state and r[4]}
    return {i for i, p in enumerate(procs) if p.p.pid in pids}


def skewed_clocks(tmp: Path, assets, pg_url: str, redis_url: str, lease=3.0) -> dict:
    """Two workers, their clocks 60 s ahead and 60 s behind (their Python time source
    shifted, as on a host whose clock is wrong), on PostgreSQL and Redis: a 12-chunk job
    (steals show as retries), then the one ahead SIGKILLed holding a chunk of a 40-chunk job
    (seconds until its chunk is requeued, against the lease)."""
    site = tmp / "skew"
    site.mkdir()
    (site / "sitecustomize.py").write_text(SKEW_SITE)
    path = os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])
    storage = tmp / "shared"
    api = Server(
        storage, workers=0, redis_url=redis_url, database_url=pg_url, lease_seconds=lease
    ).start()
    ws = []
    for skew in (60, -60):
        w = api.worker(f"w{skew}.log", "--work-dir", str(tmp / f"work{skew}"))
        w.env = {**w.env, "PYTHONPATH": path, "TSUYA_TEST_CLOCK_SKEW": str(skew)}
        ws.append(w.start())
    try:
        with api.client() as c:
            h = upload_all(c, assets)
            (first,) = _submit(c, h, 1, 12, 1, res=48, name="a")
            (j1,) = _finish(c, [first])
            out = {"fault": "worker clocks +60 s and -60 s", "jobs": 2, "frames": 52}
            out["steals"] = j1["chunks"]["retries"]
            out["hosts_rendered"] = len(
                c.get(f"/v1/jobs/{first}/artifacts/manifest.json").json()["service"]["workers"]
            )
            (second,) = _submit(c, h, 1, 40, 1, res=96, name="b")
            t0, held = time.monotonic(), None
            while held is None:
                assert time.monotonic() - t0 < 60, "the worker ahead took no chunk"
                rows = _pg_chunks(pg_url, [second])
                held = next(
                    (r for r in rows if r[2] == "running" and 0 in _holders([r], ws, "running")),
                    None,
                )
                time.sleep(0.02)
            ws[0].signal(signal.SIGKILL)
            t_kill = time.monotonic()
            ws[0].p.wait(10)
            while _pg_chunks(pg_url, [second])[held[1]][3] == held[3]:
                assert time.monotonic() - t_kill < 90, "the dead worker's chunk was not requeued"
                time.sleep(0.05)
            out["lease_s"] = lease
            out["requeued_after_s"] = round(time.monotonic() - t_kill, 1)
            (j2,) = _finish(c, [second])
            out["recover_s"] = round(time.monotonic() - t_kill, 1)
            out["retries"] = j2["chunks"]["retries"]
            out |= _sum(tally(storage, c, [first], 12), tally(storage, c, [second], 40))
            out["done"] = int(j1["state"] == "done") + int(j2["state"] == "done")
            return out
    finally:
        for w in ws:
            w.stop()
        api.stop()


def _sum(a: dict, b: dict) -> dict:
    return {k: a[k] + b[k] for k in a}


def host_killed(tmp: Path, assets, hosts, frames=16) -> dict:
    """Two worker hosts (`tests.support.netns.Hosts`: network namespaces, a veth link each,
    work folders of their own) against one PostgreSQL and one Redis; host 0 killed (every
    process on it, its link down) once both have finished chunks and it holds one."""
    listen = ["127.0.0.1", hosts.here(0), hosts.here(1)]
    pg = PostgresServer(listen=listen, trust=f"10.{hosts.a}.0.0/16")
    pg.start()
    redis = RedisServer(tmp / "redis", listen=listen).start()
    storage = tmp / "shared"
    api = Server(storage, workers=0, redis_url=redis.url, database_url=pg.url).start()
    ws = []
    try:
        for i in range(2):
            w = api.worker(
                f"host{i}.log",
                "--work-dir",
                str(tmp / f"host{i}" / "work"),
                database_url=pg.url_at(hosts.here(i)),
                redis_url=redis.url_at(hosts.here(i)),
            )
            w.prefix = hosts.prefix(i)
            ws.append(w.start())
        # a host reaches the servers over its link only: its own loopback has nothing
        probe = subprocess.run(
            [*hosts.prefix(0), sys.executable, "-c",
             f"import socket; socket.create_connection(('127.0.0.1', {pg.port}), timeout=2)"],
            capture_output=True,
        )  # fmt: skip
        with api.client() as c:
            h = upload_all(c, assets)
            ids = _submit(c, h, 2, frames, 1, name="m")
            t0 = time.monotonic()
            while True:
                rows = _pg_chunks(pg.url, ids)
                if _holders(rows, ws, "done") == {0, 1} and 0 in _holders(rows, ws, "running"):
                    break
                assert time.monotonic() - t0 < 90, "the two hosts did not both render"
                time.sleep(0.02)
            killed = hosts.kill(0)
            t_fault = time.monotonic()
            done = _finish(c, ids)
            out = {
                "fault": "a worker host killed (network namespaces, PostgreSQL, Redis)",
                "jobs": 2,
                "frames": 2 * frames,
                "loopback_reached": probe.returncode == 0,
                "processes_killed": len(killed),
            }
            out |= tally(storage, c, ids, frames)
            out["done"] = sum(j["state"] == "done" for j in done)
            out["retries"] = sum(j["chunks"]["retries"] for j in done)
            out["recover_s"] = round(time.monotonic() - t_fault, 1)
            who = set()
            for jid in ids:
                who |= set(
                    c.get(f"/v1/jobs/{jid}/artifacts/manifest.json").json()["service"]["workers"]
                )
            out["hosts_rendered"] = len(who)
    finally:
        for w in ws:
            w.stop()
        api.stop()
        redis.stop()
        pg.stop()
        pg.remove()
    out["shared_work_left"] = (storage / "work").exists()
    out["host_work_left"] = len(list((tmp / "host1" / "work").iterdir()))
    return out

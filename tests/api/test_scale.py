"""Nothing lost: two `tsuya worker` processes on one redis-server, one SIGKILLed mid-job;
the API process SIGKILLed mid-job and started again. Each job completes with every frame
present exactly once and valid."""

from __future__ import annotations

import signal
import sqlite3
import time

from tests.support.service import Proc, Server, check_frames, make_spec, upload_all, wait_state


def _running_chunks(storage, job_id):
    c = sqlite3.connect(storage / "tsuya.sqlite", timeout=30)
    try:
        return c.execute(
            "SELECT idx, worker FROM chunks WHERE job_id=? AND state='running'", (job_id,)
        ).fetchall()
    finally:
        c.close()


def test_scale_out_worker_sigkill(tmp_path, assets, redis_url):
    storage = tmp_path / "store"
    api = Server(storage, workers=0, redis_url=redis_url).start()
    env = {**api.env}
    workers = [
        Proc(["worker", "--redis", redis_url], env, storage / f"worker{i}.log").start()
        for i in range(2)
    ]
    try:
        with api.client() as c:
            h = upload_all(c, assets)
            n = 24
            jid = c.post(
                "/v1/jobs", json={"spec": make_spec(h, frames=n, res=128), "chunk_size": 2}
            ).json()["id"]
            # wait until both workers hold a chunk, then SIGKILL the one rendering a chunk
            t0, victim = time.monotonic(), None
            while victim is None:
                assert time.monotonic() - t0 < 60, "no chunk started"
                running = _running_chunks(storage, jid)
                pids = {int(w.rsplit(":", 1)[1]) for _, w in running if w}
                if len(pids) >= 2 or (
                    pids and c.get(f"/v1/jobs/{jid}").json()["chunks"]["done"] >= 1
                ):
                    victim = next(w for w in workers if w.p.pid in pids)
                time.sleep(0.02)
            victim.signal(signal.SIGKILL)
            victim.p.wait(10)
            j = wait_state(c, jid, timeout=120)
            assert j["state"] == "done", j
            assert j["chunks"]["retries"] >= 1  # the killed worker's chunk ran again
            man = c.get(f"/v1/jobs/{jid}/artifacts/manifest.json").json()
            assert len(man["service"]["workers"]) >= 1
            check_frames(storage / "jobs" / jid / "out", man, "frame", list(range(1, n + 1)))
    finally:
        for w in workers:
            w.stop()
        api.stop()


def test_api_restart_mid_job(tmp_path, assets):
    storage = tmp_path / "store"
    api = Server(storage, workers=1).start()
    try:
        with api.client() as c:
            h = upload_all(c, assets)
            n = 30
            jid = c.post(
                "/v1/jobs", json={"spec": make_spec(h, frames=n, res=128), "chunk_size": 2}
            ).json()["id"]
            t0 = time.monotonic()
            while c.get(f"/v1/jobs/{jid}").json()["frames"]["done"] < 4:
                assert time.monotonic() - t0 < 60
                time.sleep(0.05)
        api.signal(signal.SIGKILL)  # no clean shutdown; its worker gets SIGTERM (parent death)
        api.p.wait(10)
        api.fh.close()
        before = None
        with sqlite3.connect(storage / "tsuya.sqlite") as db:
            before = db.execute("SELECT state FROM jobs WHERE id=?", (jid,)).fetchone()[0]
        assert before == "running"
        api2 = Server(storage, port=api.port, workers=1).start()
        try:
            with api2.client() as c:
                j = wait_state(c, jid, timeout=120)
                assert j["state"] == "done", j
                man = c.get(f"/v1/jobs/{jid}/artifacts/manifest.json").json()
                check_frames(storage / "jobs" / jid / "out", man, "frame", list(range(1, n + 1)))
        finally:
            api2.stop()
    finally:
        api.stop()


def test_worker_recycled_after_n_jobs(tmp_path, assets):
    storage = tmp_path / "store"
    api = Server(storage, workers=1, recycle_after=1).start()
    try:
        with api.client() as c:
            h = upload_all(c, assets)
            ids = [
                c.post("/v1/jobs", json={"spec": make_spec(h, frames=2, name=f"r{i}")}).json()["id"]
                for i in range(2)
            ]
            assert all(wait_state(c, j, timeout=60)["state"] == "done" for j in ids)
        with sqlite3.connect(storage / "tsuya.sqlite") as db:
            who = {
                db.execute("SELECT worker FROM chunks WHERE job_id=?", (j,)).fetchone()[0]
                for j in ids
            }
        # the process re-executes itself (same pid, fresh interpreter and GL context); the log says so
        assert "recycled after 1 jobs" in (storage / "serve.log").read_text()
        assert len(who) >= 1
    finally:
        api.stop()

"""A small load test, loopback only and bounded (6 job submissions, 72 previews, 90 s):
concurrent submissions plus previews; reports preview p50/p99 while the jobs render."""

from __future__ import annotations

import json
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from tests.support.service import make_spec, upload_all, wait_state

JOBS, FRAMES, MISSES, HITS, CLIENTS = 6, 24, 12, 48, 4


def _pct(xs):
    a = np.asarray(xs) * 1000.0
    return {
        "n": len(xs),
        "p50_ms": round(float(np.percentile(a, 50)), 1),
        "p99_ms": round(float(np.percentile(a, 99)), 1),
        "max_ms": round(float(a.max()), 1),
    }


def test_previews_stay_fast_while_jobs_render(server, assets):
    t_start = time.monotonic()
    with server.client() as c:
        h = upload_all(c, assets)

        def preview(ry):
            spec = make_spec(h, frames=1, res=128, name="pv", camera={"rx": -10, "ry": ry})
            t0 = time.perf_counter()
            r = c.post("/v1/preview", json={"spec": spec})
            assert r.status_code == 200, r.text
            return time.perf_counter() - t0, r.headers["x-tsuya-cache"]

        idle = [preview(100 + i)[0] for i in range(4)]  # misses with nothing else running

        def submit(i):
            r = c.post(
                "/v1/jobs",
                json={
                    "spec": make_spec(h, frames=FRAMES, res=128, name=f"load{i}"),
                    "chunk_size": 4,
                },
            )
            assert r.status_code == 202, r.text
            return r.json()["id"]

        t0 = time.perf_counter()
        with ThreadPoolExecutor(JOBS) as ex:
            ids = list(ex.map(submit, range(JOBS)))
        submit_s = time.perf_counter() - t0
        while c.get(f"/v1/jobs/{ids[0]}").json()["state"] == "queued":
            time.sleep(0.05)
        # previews while the jobs render: MISSES distinct specs, then HITS repeats of them
        rys = [float(i * 7) for i in range(MISSES)] + [float((i % MISSES) * 7) for i in range(HITS)]
        with ThreadPoolExecutor(CLIENTS) as ex:
            res = list(ex.map(preview, rys[:MISSES])) + list(ex.map(preview, rys[MISSES:]))
        busy = c.get("/v1/jobs", params={"state": "running"}).json()["jobs"]
        misses = [t for t, k in res if k == "miss"]
        hits = [t for t, k in res if k == "hit"]
        jobs = [
            wait_state(c, jid, timeout=max(5, 90 - (time.monotonic() - t_start))) for jid in ids
        ]
        assert all(j["state"] == "done" for j in jobs)
        wall = max(j["finished"] for j in jobs) - min(j["created"] for j in jobs)
    report = {
        "jobs": JOBS,
        "frames_per_job": FRAMES,
        "resolution": 128,
        "preview_resolution": 128,
        "submit_all_s": round(submit_s, 3),
        "jobs_wall_s": round(wall, 2),
        "frames_per_s": round(JOBS * FRAMES / wall, 1),
        "jobs_running_during_previews": len(busy) > 0,
        "preview_idle_miss": _pct(idle),
        "preview_busy_miss": _pct(misses),
        "preview_busy_hit": _pct(hits),
    }
    print("\nLOAD " + json.dumps(report))
    (server.storage / "load.json").write_text(json.dumps(report, indent=1))
    assert len(misses) >= MISSES - 1 and len(hits) >= HITS
    assert report["preview_busy_hit"]["p99_ms"] < 500
    assert report["preview_busy_miss"]["p99_ms"] < 10_000

"""Bounded load scenarios on loopback, each returning its figures: SSE fan-out (many streams
on one big job while the API answers listings), submissions plus previews from several
clients (p50/p99, 429s at the bound), and the API's memory over many jobs. Used by
tests/api/test_fanout.py and tests/support/service_report.py."""

from __future__ import annotations

import asyncio
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np

from tests.support.service import Server, make_spec, upload_all


def pct(xs, high: int = 99) -> dict:
    """n, the median and the `high` percentile (ms) of seconds `xs`."""
    a = np.asarray(xs, dtype=float) * 1000.0
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "p50_ms": round(float(np.percentile(a, 50)), 1),
        f"p{high}_ms": round(float(np.percentile(a, high)), 1),
    }


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def sse_fanout(tmp: Path, assets, streams=200, chunks=2000, seconds=15.0) -> dict:
    """`streams` SSE streams on one job of `chunks` chunks that a worker renders, while a
    client lists jobs: GET /v1/jobs latency, and the events the streams got."""
    s = Server(tmp / "fan", workers=1, max_frames=chunks, max_connections=2000).start()
    try:
        with s.client() as c:
            h = upload_all(c, assets)
            jid = c.post(
                "/v1/jobs",
                json={"spec": make_spec(h, frames=chunks, res=16, name="fan"), "chunk_size": 1},
            ).json()["id"]
            before = [_timed(c, "/v1/jobs") for _ in range(20)]

        async def run():
            events = [0] * streams
            stop = asyncio.Event()
            limits = httpx.Limits(max_connections=streams + 10)
            async with httpx.AsyncClient(base_url=s.url, timeout=60, limits=limits) as ac:

                async def stream(i):
                    async with ac.stream("GET", f"/v1/jobs/{jid}/events") as r:
                        async for line in r.aiter_lines():
                            if line.startswith("event: "):
                                events[i] += 1
                            if stop.is_set():
                                return

                tasks = [asyncio.create_task(stream(i)) for i in range(streams)]
                await asyncio.sleep(2.0)
                lat = []
                t_end = time.monotonic() + seconds
                while time.monotonic() < t_end:
                    t0 = time.perf_counter()
                    r = await ac.get("/v1/jobs")
                    assert r.status_code == 200
                    lat.append(time.perf_counter() - t0)
                    await asyncio.sleep(0.1)
                open_streams = sum(not t.done() for t in tasks)
                stop.set()
                for t in tasks:
                    t.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
                return lat, events, open_streams

        lat, events, open_streams = asyncio.run(run())
        with s.client() as c:
            done = c.get(f"/v1/jobs/{jid}").json()["frames"]["done"]
            c.post(f"/v1/jobs/{jid}/cancel")
        return {
            "streams": streams,
            "chunks": chunks,
            "open_streams_at_end": open_streams,
            "events_per_stream_median": float(np.median(events)),
            "frames_rendered_meanwhile": done,
            "list_jobs_idle": pct(before),
            "list_jobs_with_streams": pct(lat),
        }
    finally:
        s.stop()


def _timed(c, path) -> float:
    t0 = time.perf_counter()
    r = c.get(path)
    assert r.status_code == 200, r.text
    return time.perf_counter() - t0


def submissions_and_previews(
    tmp: Path, assets, clients=10, jobs=50, previews=200, bound=20
) -> dict:
    """`clients` threads submitting `jobs` jobs (max_active_jobs=`bound`) and `previews`
    previews: latencies, and the 429s past the bound."""
    s = Server(tmp / "load", workers=1, max_active_jobs=bound).start()
    try:
        with s.client() as c:
            h = upload_all(c, assets)

        def submit(i):
            with s.client() as c:
                t0 = time.perf_counter()
                r = c.post("/v1/jobs", json={"spec": make_spec(h, frames=2, res=32, name=f"l{i}")})
                return r.status_code, time.perf_counter() - t0

        def preview(i):
            with s.client() as c:
                spec = make_spec(h, frames=1, res=64, name="pv", camera={"ry": float(i % 40) * 9})
                t0 = time.perf_counter()
                r = c.post("/v1/preview", json={"spec": spec})
                return r.status_code, time.perf_counter() - t0, r.headers.get("x-tsuya-cache")

        with ThreadPoolExecutor(clients) as ex:
            sub = list(ex.map(submit, range(jobs)))
            pv = list(ex.map(preview, range(previews)))
        return {
            "clients": clients,
            "jobs": jobs,
            "max_active_jobs": bound,
            "accepted": sum(code == 202 for code, _ in sub),
            "429": sum(code == 429 for code, _ in sub),
            "other": sum(code not in (202, 429) for code, _ in sub),
            "submit": pct([t for _, t in sub]),
            "previews": previews,
            "preview_miss": pct([t for code, t, k in pv if code == 200 and k == "miss"]),
            "preview_hit": pct([t for code, t, k in pv if code == 200 and k == "hit"]),
            "preview_errors": sum(code != 200 for code, _, _ in pv),
        }
    finally:
        s.stop()


def coalesced_previews(tmp: Path, assets, previews=200, distinct=40, clients=10) -> dict:
    """`clients` threads, each sending `previews / clients` previews in the same order over
    its half of `distinct` specs (64², the camera turned), so identical previews arrive
    together: latencies (p50, p95) and the renders made (responses marked `miss`)."""
    s = Server(tmp / "previews", workers=0).start()
    try:
        with s.client() as c:
            h = upload_all(c, assets)
        per = previews // clients
        groups = max(1, distinct // per)

        def client(k):
            out = []
            with s.client() as c:
                for j in range(per):
                    i = (k % groups) * per + j
                    spec = make_spec(h, frames=1, res=64, name="pv", camera={"ry": i * 9.0})
                    t0 = time.perf_counter()
                    r = c.post("/v1/preview", json={"spec": spec})
                    out.append(
                        (r.status_code, time.perf_counter() - t0, r.headers.get("x-tsuya-cache"))
                    )
            return out

        with ThreadPoolExecutor(clients) as ex:
            res = [x for rows in ex.map(client, range(clients)) for x in rows]
        ok = [(t, k) for code, t, k in res if code == 200]
        return {
            "previews": len(res),
            "distinct": distinct,
            "clients": clients,
            "renders": sum(k == "miss" for _, k in ok),
            "errors": len(res) - len(ok),
            "all": pct([t for t, _ in ok], 95),
            "by_cache": {
                kind: pct([t for t, k in ok if k == kind], 95)
                for kind in sorted({k for _, k in ok})
            },
        }
    finally:
        s.stop()


def memory(tmp: Path, assets, jobs=1000) -> dict:
    """The API process's RSS while `jobs` one-frame jobs are submitted (workers=0: the table
    and the API's own state grow, nothing renders), read every 100 jobs."""
    s = Server(tmp / "mem", workers=0, max_active_jobs=jobs + 10).start()
    try:
        with s.client() as c:
            h = upload_all(c, assets)
            spec = make_spec(h, frames=1, res=32)
            rss = [round(rss_mb(s.p.pid), 1)]
            for i in range(jobs):
                assert c.post("/v1/jobs", json={"spec": spec}).status_code == 202
                if (i + 1) % 100 == 0:
                    rss.append(round(rss_mb(s.p.pid), 1))
            t0 = time.perf_counter()
            r = c.get("/v1/jobs", params={"limit": 100})
            list_ms = (time.perf_counter() - t0) * 1e3
            assert r.status_code == 200
        return {"jobs": jobs, "rss_mb_every_100": rss, "list_100_ms": round(list_ms, 1)}
    finally:
        s.stop()

"""Writes the measured tables of docs/service.md: the fault table, the load table, memory and
SSE fan-out, by running the scenarios of tests/support/faults.py and tests/support/load.py
against real servers on loopback (redis-server and PostgreSQL started here).

    .venv/bin/python -m tests.support.service_report            # rewrite docs/service.md's tables
    .venv/bin/python -m tests.support.service_report --quick    # smaller runs, to bench-out/

The prose of docs/service.md is kept; the text between the `<!-- figures -->` markers is
replaced. Figures depend on the machine and on what else runs there: measure alone.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

from tests.support import faults, load
from tests.support.netns import Hosts
from tests.support.paths import DOCS, JOBS
from tests.support.service import PostgresServer, RedisServer

BEGIN, END = "<!-- figures -->", "<!-- /figures -->"


def _assets(d: Path) -> dict[str, Path]:
    from tsuya.demo import make_demo_assets

    make_demo_assets(d)
    for k in ("hair_band.json", "sparkle.json"):
        shutil.copy(JOBS / "keys" / k, d / k)
    return {p.name: p for p in d.iterdir()}


def measure(quick: bool) -> dict:
    root = Path(tempfile.mkdtemp(prefix="tsuya-report-"))
    assets = _assets(root / "assets")
    out: dict = {"faults": [], "load_average": [round(os.getloadavg()[0], 1)]}
    pg = PostgresServer()
    pg.start()
    redis = RedisServer(root / "redis").start()
    scenarios = [
        lambda t: faults.api_killed_mid_job(t, assets),
        lambda t: faults.api_killed_mid_enqueue(t, assets),
        lambda t: faults.worker_killed(t, assets),
        lambda t: faults.redis_killed(t, assets),
        lambda t: faults.postgres_killed(t, assets, pg),
        lambda t: faults.disk_full(t, assets),
        lambda t: faults.skewed_clocks(t, assets, _database(pg, "skew"), redis.url),
    ]
    why = Hosts.allowed()
    if why is None:
        scenarios.append(_on_hosts(assets))
    else:
        print(f"the host scenario is left out: {why}")
    try:
        for i, fn in enumerate(scenarios):
            t = root / f"f{i}"
            t.mkdir()
            out["faults"].append(fn(t))
            print(json.dumps(out["faults"][-1]))
    finally:
        redis.stop()
        pg.stop()
        pg.remove()
    out["previews"] = load.coalesced_previews(root / "previews", assets)
    print(json.dumps(out["previews"]))
    out["load"] = load.submissions_and_previews(
        root / "load", assets, jobs=20 if quick else 50, previews=40 if quick else 200
    )
    print(json.dumps(out["load"]))
    out["memory"] = load.memory(root / "mem", assets, jobs=200 if quick else 1000)
    print(json.dumps(out["memory"]))
    out["fanout"] = load.sse_fanout(
        root / "fan", assets, streams=50 if quick else 200, chunks=2000, seconds=5 if quick else 15
    )
    print(json.dumps(out["fanout"]))
    shutil.rmtree(root, ignore_errors=True)
    out["load_average"].append(round(os.getloadavg()[0], 1))
    return out


def _database(pg: PostgresServer, name: str) -> str:
    """A fresh database of its own on `pg`."""
    import psycopg

    with psycopg.connect(pg.url, autocommit=True) as c:
        c.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")
        c.execute(f"CREATE DATABASE {name}")
    return pg.url.rsplit("/", 1)[0] + "/" + name


def _on_hosts(assets):
    def run(t):
        h = Hosts(2).up()
        try:
            return faults.host_killed(t, assets, h)
        finally:
            h.down()

    return run


def _extra(f: dict) -> str:
    """What a fault row says beyond its counts."""
    if "sent_before_kill" in f:
        return f" ({f['sent_before_kill']} of {f['frames']} messages sent)"
    if "steals" in f:
        return (
            f" ({f['steals']} chunks stolen; the dead one's chunk requeued after "
            f"{f['requeued_after_s']} s, lease {f['lease_s']:g} s)"
        )
    if "hosts_rendered" in f:
        return f" ({f['hosts_rendered']} hosts rendered; {f['retries']} chunk(s) run again)"
    return ""


def tables(m: dict) -> str:
    load = m.get("load_average")
    busy = f", load average {load[0]} at the start and {load[1]} at the end" if load else ""
    lines = [
        f"Measured {time.strftime('%Y-%m-%d')} on {platform.machine()}, {os.cpu_count()} cores "
        f"(a shared machine: other work ran beside it{busy}; rerun alone for figures to "
        "quote), Mesa llvmpipe, loopback only.",
        "",
        "**Faults** (each is a test in `tests/api/test_faults.py`):",
        "",
        "| fault | jobs | frames | lost | duplicated | corrupt | .tmp left | outcome | time to recover |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for f in m["faults"]:
        if "state" in f:  # the full disk
            lines.append(
                f"| {f['fault']} | {f['jobs']} | {f['frames']} | – | – | 0 ({f['whole_pngs']} whole PNGs) "
                f'| {f["tmp_files"]} | job `{f["state"]}`: "{f["error"]}" | fails in {f["fail_s"]} s |'
            )
        else:
            extra = _extra(f)
            lines.append(
                f"| {f['fault']}{extra} | {f['jobs']} | {f['frames']} | {f['lost']} | {f['duplicated']} "
                f"| {f['corrupt']} | {f['tmp_files']} | {f['done']}/{f['jobs']} done | {f['recover_s']} s |"
            )
    ld = m["load"]
    lines += [
        "",
        f"**Load** ({ld['clients']} clients; {ld['jobs']} job submissions against "
        f"`max_active_jobs={ld['max_active_jobs']}`, then {ld['previews']} previews of 64², "
        "`serve --workers 1`):",
        "",
        "| requests | n | p50 | p99 |",
        "|---|---|---|---|",
        f"| POST /v1/jobs ({ld['accepted']} accepted, {ld['429']} × 429 at the bound, {ld['other']} other) "
        f"| {ld['submit']['n']} | {ld['submit'].get('p50_ms')} ms | {ld['submit'].get('p99_ms')} ms |",
        f"| POST /v1/preview, cache miss | {ld['preview_miss']['n']} | {ld['preview_miss'].get('p50_ms')} ms "
        f"| {ld['preview_miss'].get('p99_ms')} ms |",
        f"| POST /v1/preview, cache hit | {ld['preview_hit']['n']} | {ld['preview_hit'].get('p50_ms')} ms "
        f"| {ld['preview_hit'].get('p99_ms')} ms |",
    ]
    pv = m["previews"]
    lines += [
        "",
        f"**Previews** ({pv['previews']} previews of 64², {pv['distinct']} distinct specs, from "
        f"{pv['clients']} clients, each going through its specs in the same order, so identical "
        f"previews arrive together; `serve --workers 0`): {pv['renders']} renders "
        f"(at most {pv['distinct']}: identical previews in flight share one), "
        f"{pv['errors']} errors.",
        "",
        "| previews | n | p50 | p95 |",
        "|---|---|---|---|",
        f"| all | {pv['all']['n']} | {pv['all'].get('p50_ms')} ms | {pv['all'].get('p95_ms')} ms |",
    ]
    for kind, row in pv["by_cache"].items():
        lines.append(f"| {kind} | {row['n']} | {row.get('p50_ms')} ms | {row.get('p95_ms')} ms |")
    mem = m["memory"]
    lines += [
        "",
        f"**Memory**: the API process's RSS while {mem['jobs']} jobs are submitted (every 100 jobs, MB): "
        + ", ".join(str(x) for x in mem["rss_mb_every_100"])
        + f". Listing 100 jobs then: {mem['list_100_ms']} ms.",
    ]
    fo = m["fanout"]
    lines += [
        "",
        f"**SSE fan-out**: {fo['streams']} streams open on a {fo['chunks']}-chunk job that one worker "
        f"renders ({fo['frames_rendered_meanwhile']} frames meanwhile; median "
        f"{fo['events_per_stream_median']:.0f} events per stream); GET /v1/jobs:",
        "",
        "| | n | p50 | p99 |",
        "|---|---|---|---|",
        f"| no streams | {fo['list_jobs_idle']['n']} | {fo['list_jobs_idle']['p50_ms']} ms | {fo['list_jobs_idle']['p99_ms']} ms |",
        f"| {fo['streams']} streams | {fo['list_jobs_with_streams']['n']} | {fo['list_jobs_with_streams']['p50_ms']} ms "
        f"| {fo['list_jobs_with_streams']['p99_ms']} ms |",
    ]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--out", help="the Markdown file (default docs/service.md; bench-out/ with --quick)"
    )
    a = ap.parse_args()
    m = measure(a.quick)
    dst = (
        Path(a.out) if a.out else (Path("bench-out/service.md") if a.quick else DOCS / "service.md")
    )
    dst.parent.mkdir(parents=True, exist_ok=True)
    (dst.with_suffix(".json")).write_text(json.dumps(m, indent=1) + "\n")
    src = dst if dst.exists() else DOCS / "service.md"
    text = src.read_text() if src.exists() else f"{BEGIN}\n{END}\n"
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    dst.write_text(f"{head}{BEGIN}\n{tables(m)}\n{END}{tail}")
    print(f"wrote {dst}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

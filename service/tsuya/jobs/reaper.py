"""The reaper and the retention sweeper.

`reap`: chunks whose lease ran out (their worker was killed, its machine lost) go back to
`queued` as their next attempt, after a backoff, or fail their job once they have failed
`max_attempts` times; running jobs whose every chunk is done but that nobody finalised (the
finaliser died) are finalised.

`clean_work`: this host's work folders of attempts that are no longer running (killed
workers leave them behind).

`sweep`: retention (`job_ttl_days`, `asset_ttl_days`), the bytes of assets no token holds,
stale temporary files (`.tmp`, left by writes a kill interrupted) and job folders the table
no longer knows.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path

from ..errors import Conflict
from .assets import Assets
from .retry import backoff
from .store import Store
from .submit import delete, finalize

log = logging.getLogger("tsuya.reaper")


def frames_label(frames_json: str) -> str:
    fr = json.loads(frames_json)
    return f"frame indices {fr[0]}-{fr[-1]}" if fr else "no frames"


def reap(settings, store: Store) -> int:
    """Requeue or fail chunks whose lease ran out; finalise finished jobs. Returns chunks
    requeued."""
    n = 0
    for r in store.expired():
        failures = r["failures"] + 1
        if failures >= settings.max_attempts:
            if store.fail_job(
                r["job_id"],
                f"chunk {r['idx']} ({frames_label(r['frames'])}): its worker was lost "
                f"{failures} times",
            ):
                log.warning(
                    "job %s failed: chunk %d lost %d times", r["job_id"], r["idx"], failures
                )
            continue
        delay = backoff(failures, settings.retry_base_seconds, settings.retry_max_seconds)
        if store.requeue(
            r["job_id"],
            r["idx"],
            r["attempt"],
            delay=delay,
            error="its worker was lost (the lease ran out)",
        ):
            log.warning(
                "job %s chunk %d: the lease of %s ran out; requeued (attempt %d, in %.1f s)",
                r["job_id"],
                r["idx"],
                r["worker"],
                r["attempt"] + 1,
                delay,
            )
            n += 1
    for job_id in store.finishing():
        finalize(settings, store, job_id)
    return n


def work_folder(settings, job_id: str, idx: int, attempt: int, worker: str) -> Path:
    """Where `worker` renders an attempt, on its own host."""
    return settings.work_path / f"{job_id}.{idx}.{attempt}.{worker.replace(':', '.')}"


def clean_work(settings, store: Store) -> int:
    """Remove this host's work folders of attempts that are not running now."""
    root = settings.work_path
    if not root.is_dir():
        return 0
    n = 0
    for d in root.iterdir():
        parts = d.name.split(".", 3)
        if len(parts) != 4 or not parts[1].isdigit() or not parts[2].isdigit():
            continue
        c = store.chunk(parts[0], int(parts[1]))
        live = (
            c is not None
            and c["state"] == "running"
            and c["attempt"] == int(parts[2])
            and (c["worker"] or "").replace(":", ".") == parts[3]
        )
        if not live:
            shutil.rmtree(d, ignore_errors=True)
            n += 1
    return n


def _stale(p: Path, older: float) -> bool:
    try:
        return p.stat().st_mtime < older
    except OSError:
        return False


def clean_tmp(settings, older_than: float) -> int:
    """Remove temporary files older than `older_than` seconds from the shared storage."""
    older = time.time() - older_than
    n = 0
    uploads = settings.storage / "assets" / "tmp"  # everything there is in progress
    roots = [uploads, settings.storage / "previews"]
    jobs = settings.storage / "jobs"
    if jobs.is_dir():
        for j in jobs.iterdir():
            roots += [j / "out", j / "parts", j]
    for root in roots:
        if not root.is_dir():
            continue
        for p in root.iterdir():
            if (p.name.endswith(".tmp") or root == uploads) and _stale(p, older):
                if p.is_dir():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    p.unlink(missing_ok=True)
                n += 1
    return n


def sweep(settings, store: Store, assets: Assets) -> dict:
    """One retention pass; returns what it removed."""
    now = time.time()
    out = {"jobs": 0, "assets": 0, "blobs": 0, "tmp": 0, "orphans": 0}
    if settings.job_ttl_days is not None:
        for job_id in store.ended_before(now - settings.job_ttl_days * 86400):
            out["jobs"] += delete(settings, store, job_id)
    if settings.asset_ttl_days is not None:
        for r in store.unused_assets(now - settings.asset_ttl_days * 86400):
            try:
                store.disown_asset(r["owner"], r["sha256"])
                out["assets"] += 1
            except Conflict:  # a live job took it up since
                pass
    out["blobs"] = assets.drop_unowned()
    grace = max(600.0, 4 * settings.lease_seconds)
    out["tmp"] = clean_tmp(settings, grace)
    jobs = settings.storage / "jobs"
    if jobs.is_dir():
        names = [p.name for p in jobs.iterdir() if p.is_dir() and _stale(p, now - grace)]
        known = store.job_ids(names) if names else set()
        for name in names:
            if name not in known:
                shutil.rmtree(jobs / name, ignore_errors=True)
                out["orphans"] += 1
    if any(out.values()):
        log.info("swept %s", out)
    return out

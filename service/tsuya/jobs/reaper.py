"""The reaper and the retention sweeper.

`reap`: chunks whose lease ran out (their worker was killed, its machine lost) go back to
`queued` as their next attempt, after a backoff, or fail their job once they have failed
`max_attempts` times; running jobs whose every chunk is done but that nobody finalised (the
finaliser died) are finalised.

`clean_work`: this host's work folders of attempts that are no longer running (killed
workers leave them behind).

`sweep`: retention (`job_ttl_days`; `asset_ttl_days` for assets and editor scenes), the
bytes of assets no token holds, stale temporary files and folders anywhere in the shared
storage (every name `io.atomic.temp_path` makes, left by writes a kill interrupted, and
uploads being checked), chunks' staged outputs that lost their attempt, and job and scene
folders the table no longer knows. Retention ages are the database's clock; a temporary
file's age is its modification time against this host's clock (hence the generous grace).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from pathlib import Path

from ..errors import Conflict
from ..io.atomic import is_temporary
from .assets import Assets
from .retry import backoff
from .store import Store
from .submit import STAGED, delete, finalize

log = logging.getLogger("tsuya.reaper")


def frames_label(frames_json: str) -> str:
    fr = json.loads(frames_json)
    return f"frame indices {fr[0]}-{fr[-1]}" if fr else "no frames"


def reap(settings, store: Store) -> int:
    """Requeue or fail chunks whose lease ran out (by the database's clock, and only if it
    still has when the update runs: a lease renewed meanwhile is left alone); finalise
    finished jobs. Returns chunks requeued."""
    n = 0
    for r in store.expired():
        failures = r["failures"] + 1
        last = failures >= settings.max_attempts
        delay = (
            3600.0  # not sent again: the job fails below
            if last
            else backoff(failures, settings.retry_base_seconds, settings.retry_max_seconds)
        )
        if not store.requeue(
            r["job_id"],
            r["idx"],
            r["attempt"],
            delay=delay,
            error="its worker was lost (the lease ran out)",
            expired=True,
        ):
            continue  # renewed since, or ended
        if last:
            if store.fail_job(
                r["job_id"],
                f"chunk {r['idx']} ({frames_label(r['frames'])}): its worker was lost "
                f"{failures} times",
            ):
                log.warning(
                    "job %s failed: chunk %d lost %d times", r["job_id"], r["idx"], failures
                )
            continue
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


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


def clean_tmp(settings, older_than: float) -> int:
    """Remove temporary files and folders older than `older_than` seconds from the shared
    storage: every temporary name (`is_temporary`) anywhere in it, and everything in
    assets/tmp (uploads being checked). Host work folders are `clean_work`'s."""
    older = time.time() - older_than
    n = 0
    uploads = settings.storage / "assets" / "tmp"
    skip = {settings.work_path, uploads}
    if uploads.is_dir():
        for p in uploads.iterdir():
            if _stale(p, older):
                _remove(p)
                n += 1
    for dirpath, dirnames, filenames in os.walk(settings.storage):
        d = Path(dirpath)
        dirnames[:] = [x for x in dirnames if d / x not in skip]
        for name in [*dirnames, *filenames]:
            if is_temporary(name) and _stale(d / name, older):
                _remove(d / name)
                n += 1
        dirnames[:] = [x for x in dirnames if not is_temporary(x)]
    return n


def clean_staged(settings, store: Store, older_than: float) -> int:
    """Remove chunks' staged outputs (jobs/ID/out/.chunk.IDX.ATTEMPT) whose attempt is no
    longer the chunk's (a worker that lost its lease staged them), older than `older_than` s."""
    older = time.time() - older_than
    n = 0
    for d in (settings.storage / "jobs").glob(f"*/out/{STAGED}*"):
        idx, _, attempt = d.name.removeprefix(STAGED).partition(".")
        if not (idx.isdigit() and attempt.isdigit()) or not _stale(d, older):
            continue
        c = store.chunk(d.parent.parent.name, int(idx))  # jobs/ID/out/.chunk.IDX.ATTEMPT
        if c is None or c["attempt"] != int(attempt):
            shutil.rmtree(d, ignore_errors=True)
            n += 1
    return n


def sweep(settings, store: Store, assets: Assets) -> dict:
    """One retention pass; returns what it removed."""
    out = {"jobs": 0, "assets": 0, "scenes": 0, "blobs": 0, "tmp": 0, "staged": 0, "orphans": 0}
    if settings.job_ttl_days is not None:
        for job_id in store.ended_before(settings.job_ttl_days * 86400):
            out["jobs"] += delete(settings, store, job_id)
    scenes = settings.storage / "ui" / "scenes"
    if settings.asset_ttl_days is not None:
        age = settings.asset_ttl_days * 86400
        for r in store.unused_assets(age):
            try:
                store.disown_asset(r["owner"], r["sha256"])
                out["assets"] += 1
            except Conflict:  # a live job took it up since
                pass
        for sid in store.unused_scenes(age):
            shutil.rmtree(scenes / sid, ignore_errors=True)
            store.drop_scene(sid)
            out["scenes"] += 1
    out["blobs"] = assets.drop_unowned()
    grace = max(600.0, 4 * settings.lease_seconds)
    out["tmp"] = clean_tmp(settings, grace)
    out["staged"] = clean_staged(settings, store, grace)
    older = time.time() - grace
    for root, known in ((settings.storage / "jobs", store.job_ids), (scenes, store.scene_ids)):
        if not root.is_dir():
            continue
        names = [p.name for p in root.iterdir() if p.is_dir() and _stale(p, older)]
        have = known(names) if names else set()
        for name in names:
            if name not in have:
                shutil.rmtree(root / name, ignore_errors=True)
                out["orphans"] += 1
    if any(out.values()):
        log.info("swept %s", out)
    return out

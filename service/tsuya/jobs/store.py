"""The job table and its state machine: every change of a chunk's or a job's state is one
named method here, a conditional UPDATE (compare-and-set) inside a transaction, so any
number of workers on any number of hosts, a restarted API and the reaper can race on a row
and exactly one wins.

Every transition is conditional on the attempt that owns the chunk (its `attempt`, its
`worker`, its state), and what a transition counts (a job's chunks done, its retries) is
changed only when that update changed the row: a worker whose lease ran out while it was
paused finds, when it finishes, that its update matches nothing, and leaves no trace.

Time is the database's (`NOW` in the SQL, see `db`): leases, backoffs, the dispatcher's
re-sends, leadership and retention are all measured by one clock, so a host whose own
clock is wrong neither steals live chunks nor keeps a dead worker's for longer.

A chunk (a task of `chunk_size` frames) moves

    queued --claim--> running --finish--> done
       ^                 |
       +---requeue-------+   (lease expired, render error with retries left, hand-back)
    queued|running --cancel_job / fail_job--> cancelled

Its `attempt` counts its trips through `queued`: each queue message carries the attempt
it was sent for, and `claim` takes only the current one, so a duplicate or stale message
is dropped. `sent_at` is when the current attempt's message was sent (NULL: not yet);
the dispatcher sends what is unsent and re-sends what the queue lost. `failures` counts
the tries that failed (a lost worker, an error), for `max_attempts` and the backoff.

A job is queued -> running (first claim) -> done (every chunk done and merged), or
failed, or cancelled. Its row keeps counters (chunks done, frames done, retries, render
seconds) and a `version` bumped with every change, which the change feed watches: reading
a job costs the same for 4 chunks or 4000.
"""

from __future__ import annotations

import json

from ..errors import Conflict, NotFound, QueueFull, TooLarge
from .db import Database, Tx, is_integrity_error, open_database

JOB_STATES = ("queued", "running", "done", "failed", "cancelled")
ACTIVE = ("queued", "running")
TERMINAL = ("done", "failed", "cancelled")
CHUNK_STATES = ("queued", "running", "done", "cancelled")


class Store:
    """The job table on a `Database` (SQLite or PostgreSQL)."""

    def __init__(self, db: Database):
        self.db = db

    @classmethod
    def open(cls, settings) -> Store:
        return cls(open_database(settings))

    def ping(self) -> None:
        self.db.ping()

    def now(self) -> float:
        """The database's clock, seconds since the epoch."""
        return self.db.now()

    def _bump(self, t: Tx, job_id: str, sets: str = "", args=()) -> None:
        t.run(f"UPDATE jobs SET version=version+1{sets} WHERE id=?", (*args, job_id))
        t.notify(job_id)

    # ================================================================ assets
    def asset(self, owner: str, sha: str) -> dict | None:
        """The asset `sha` as `owner` holds it (None: not theirs, or no such asset)."""
        return self.db.one(
            "SELECT a.sha256, a.kind, a.ext, a.entry, o.size, o.filename, o.created "
            "FROM asset_owners o JOIN assets a ON a.sha256=o.sha256 WHERE o.owner=? AND o.sha256=?",
            (owner, sha),
        )

    def blob(self, sha: str) -> dict | None:
        return self.db.one("SELECT * FROM assets WHERE sha256=?", (sha,))

    def own_asset(
        self,
        owner: str,
        sha: str,
        kind: str,
        ext: str,
        size: int,
        filename: str | None,
        entry: str | None = None,
        quota: int | None = None,
    ) -> bool:
        """Record that `owner` holds the stored bytes `sha` (adding the blob's row if it is
        new). Returns whether the owner is new to it. TooLarge past the owner's quota."""
        with self.db.tx() as t:
            t.lock("assets:" + owner)
            if t.one("SELECT 1 AS x FROM asset_owners WHERE owner=? AND sha256=?", (owner, sha)):
                t.run(
                    "UPDATE asset_owners SET last_used=NOW WHERE owner=? AND sha256=?",
                    (owner, sha),
                )
                return False
            self._check_quota(t, owner, size, quota)
            t.run(
                "INSERT INTO assets (sha256, kind, ext, size, entry, created) "
                "VALUES (?,?,?,?,?,NOW) ON CONFLICT (sha256) DO NOTHING",
                (sha, kind, ext, size, entry),
            )
            t.run(
                "INSERT INTO asset_owners (owner, sha256, filename, size, created, last_used) "
                "VALUES (?,?,?,?,NOW,NOW)",
                (owner, sha, filename, size),
            )
            return True

    def _check_quota(self, t: Tx, owner: str, more: int, quota: int | None) -> None:
        """TooLarge if `owner` storing `more` bytes would pass `quota` (inside the owner's lock)."""
        if quota is None:
            return
        held = self.stored_bytes(owner, t)
        if held + more > quota:
            raise TooLarge(
                "quota",
                f"storing {more} more bytes would exceed this token's quota of "
                f"{quota} bytes ({held} held); delete assets or editor scenes first",
            )

    def stored_bytes(self, owner: str, t: Tx | None = None) -> int:
        """The bytes `owner` holds: its assets and its editor scenes."""
        r = (t or self.db).row(
            "SELECT (SELECT COALESCE(SUM(size), 0) FROM asset_owners WHERE owner=?) "
            "+ (SELECT COALESCE(SUM(size), 0) FROM scenes WHERE owner=?) AS n",
            (owner, owner),
        )
        return int(r["n"])

    def touch_assets(self, owner: str, shas) -> None:
        with self.db.tx() as t:
            for sha in shas:
                t.run(
                    "UPDATE asset_owners SET last_used=NOW WHERE owner=? AND sha256=?",
                    (owner, sha),
                )

    def disown_asset(self, owner: str, sha: str) -> None:
        """`owner` lets go of `sha`. NotFound if not theirs; Conflict while one of their
        live jobs uses it. The bytes go when nobody holds them (`drop_blob`)."""
        with self.db.tx() as t:
            t.lock("assets:" + owner)
            if not t.one(
                "SELECT 1 AS x FROM asset_owners WHERE owner=? AND sha256=?", (owner, sha)
            ):
                raise NotFound("asset", f"no asset 'sha256:{sha}'")
            live = t.one(
                "SELECT j.id FROM job_assets ja JOIN jobs j ON j.id=ja.job_id "
                "WHERE ja.sha256=? AND j.owner=? AND j.state IN ('queued','running') LIMIT 1",
                (sha, owner),
            )
            if live:
                raise Conflict(
                    "asset", f"asset 'sha256:{sha}' is used by job {live['id']}, which is live"
                )
            t.run("DELETE FROM asset_owners WHERE owner=? AND sha256=?", (owner, sha))

    def unused_assets(self, age: float, limit: int = 1000) -> list[dict]:
        """(owner, sha256) held but not used for `age` seconds, and not by a live job."""
        return self.db.all(
            "SELECT o.owner, o.sha256 FROM asset_owners o WHERE o.last_used < NOW - ? AND NOT "
            "EXISTS (SELECT 1 FROM job_assets ja JOIN jobs j ON j.id=ja.job_id WHERE "
            "ja.sha256=o.sha256 AND j.owner=o.owner AND j.state IN ('queued','running')) LIMIT ?",
            (age, limit),
        )

    def unowned_blobs(self, limit: int = 1000) -> list[dict]:
        return self.db.all(
            "SELECT a.* FROM assets a WHERE NOT EXISTS "
            "(SELECT 1 FROM asset_owners o WHERE o.sha256=a.sha256) LIMIT ?",
            (limit,),
        )

    # ================================================================ editor scenes
    def own_scene(self, owner: str, sid: str, size: int, quota: int | None = None) -> None:
        """Record (or re-size) `owner`'s editor scene `sid` of `size` bytes; TooLarge past the
        owner's quota (assets and scenes together)."""
        with self.db.tx() as t:
            t.lock("assets:" + owner)
            old = t.one("SELECT size FROM scenes WHERE id=? AND owner=?", (sid, owner))
            self._check_quota(t, owner, size - (int(old["size"]) if old else 0), quota)
            if old:
                t.run("UPDATE scenes SET size=?, last_used=NOW WHERE id=?", (size, sid))
            else:
                t.run(
                    "INSERT INTO scenes (id, owner, size, created, last_used) "
                    "VALUES (?,?,?,NOW,NOW)",
                    (sid, owner, size),
                )

    def touch_scene(self, sid: str) -> None:
        self.db.run("UPDATE scenes SET last_used=NOW WHERE id=?", (sid,))

    def scene_ids(self, ids: list[str]) -> set[str]:
        """Those of `ids` that are scenes in the table."""
        if not ids:
            return set()
        marks = ",".join("?" * len(ids))
        return {r["id"] for r in self.db.all(f"SELECT id FROM scenes WHERE id IN ({marks})", ids)}

    def unused_scenes(self, age: float, limit: int = 1000) -> list[str]:
        """Editor scenes not used for `age` seconds."""
        rows = self.db.all("SELECT id FROM scenes WHERE last_used < NOW - ? LIMIT ?", (age, limit))
        return [r["id"] for r in rows]

    def drop_scene(self, sid: str) -> None:
        self.db.run("DELETE FROM scenes WHERE id=?", (sid,))

    def drop_blob(self, sha: str) -> bool:
        """Forget the stored bytes `sha` if nobody holds them (the caller removes the file)."""
        with self.db.tx() as t:
            t.lock("blob:" + sha)
            if t.one("SELECT 1 AS x FROM asset_owners WHERE sha256=?", (sha,)):
                return False
            return t.run("DELETE FROM assets WHERE sha256=?", (sha,)) == 1

    # ================================================================ jobs
    def insert_job(
        self,
        row: dict,
        chunks: list[list[int]],
        assets: list[str],
        max_active: int,
        max_active_owner: int | None = None,
    ) -> bool:
        """Add a queued job and its chunks, if the active-job bounds allow it (checked and
        inserted in one serialised transaction). QueueFull past a bound; False when the
        owner's Idempotency-Key is taken (the caller replays that job)."""
        try:
            with self.db.tx() as t:
                t.lock("active-jobs")
                n = t.row("SELECT COUNT(*) AS n FROM jobs WHERE state IN ('queued','running')")
                if n["n"] >= max_active:
                    raise QueueFull(
                        "queue", f"{max_active} jobs are queued or running; retry later"
                    )
                if max_active_owner is not None:
                    n = t.row(
                        "SELECT COUNT(*) AS n FROM jobs WHERE owner=? AND state IN ('queued','running')",
                        (row["owner"],),
                    )
                    if n["n"] >= max_active_owner:
                        raise QueueFull(
                            "quota",
                            f"this token has {max_active_owner} jobs queued or running; retry later",
                        )
                t.run(
                    "INSERT INTO jobs (id, owner, state, name, spec, request_hash, idem_key, "
                    "frames_total, chunk_size, animation, created, chunks_total) "
                    "VALUES (?,?,?,?,?,?,?,?,?,?,NOW,?)",
                    (
                        row["id"],
                        row["owner"],
                        "queued",
                        row["name"],
                        row["spec"],
                        row["request_hash"],
                        row["idem_key"],
                        row["frames_total"],
                        row["chunk_size"],
                        row["animation"],
                        len(chunks),
                    ),
                )
                t.many(
                    "INSERT INTO chunks (job_id, idx, frames, nframes, state) VALUES (?,?,?,?,'queued')",
                    [(row["id"], i, json.dumps(f), len(f)) for i, f in enumerate(chunks)],
                )
                t.many(
                    "INSERT INTO job_assets (job_id, sha256) VALUES (?,?)",
                    [(row["id"], s) for s in sorted(set(assets))],
                )
                t.notify(row["id"])
        except Exception as e:
            if is_integrity_error(e) and row.get("idem_key"):
                return False
            raise
        return True

    def job(self, job_id: str) -> dict | None:
        """The job's row, with `db_now`: the database's clock as it was read."""
        return self.db.one("SELECT *, NOW AS db_now FROM jobs WHERE id=?", (job_id,))

    def job_by_idem(self, owner: str, key: str) -> dict | None:
        return self.db.one(
            "SELECT *, NOW AS db_now FROM jobs WHERE owner=? AND idem_key=?", (owner, key)
        )

    def list_jobs(self, owner: str | None, state: str | None, limit: int, before: int | None):
        """(rows newest first, the cursor of the next page or None)."""
        sql, args = "SELECT *, NOW AS db_now FROM jobs WHERE 1=1", list[object]()
        if owner is not None:
            sql += " AND owner=?"
            args.append(owner)
        if state is not None:
            sql += " AND state=?"
            args.append(state)
        if before is not None:
            sql += " AND seq<?"
            args.append(before)
        sql += " ORDER BY seq DESC LIMIT ?"
        args.append(limit + 1)
        rows = self.db.all(sql, args)
        return rows[:limit], (rows[limit - 1]["seq"] if len(rows) > limit else None)

    def running(self, job_ids: list[str]) -> dict[str, tuple[int, int]]:
        """{job id: (running chunks, frames rendered so far in them)}."""
        if not job_ids:
            return {}
        marks = ",".join("?" * len(job_ids))
        rows = self.db.all(
            "SELECT job_id, COUNT(*) AS n, COALESCE(SUM(progress), 0) AS p FROM chunks "
            f"WHERE state='running' AND job_id IN ({marks}) GROUP BY job_id",
            job_ids,
        )
        return {r["job_id"]: (int(r["n"]), int(r["p"])) for r in rows}

    def versions(self, job_ids: list[str]) -> dict[str, tuple[int, str]]:
        """{job id: (version, state)} of the jobs that exist."""
        if not job_ids:
            return {}
        marks = ",".join("?" * len(job_ids))
        rows = self.db.all(f"SELECT id, version, state FROM jobs WHERE id IN ({marks})", job_ids)
        return {r["id"]: (int(r["version"]), r["state"]) for r in rows}

    def chunks(self, job_id: str) -> list[dict]:
        return self.db.all("SELECT * FROM chunks WHERE job_id=? ORDER BY idx", (job_id,))

    def chunk(self, job_id: str, idx: int) -> dict | None:
        return self.db.one("SELECT * FROM chunks WHERE job_id=? AND idx=?", (job_id, idx))

    # ================================================================ chunk transitions
    def claim(self, job_id: str, idx: int, attempt: int, worker: str, lease: float) -> dict | None:
        """queued -> running for `worker`, if `attempt` is the chunk's current one. Returns the
        chunk with its job's `spec`, or None (a duplicate or stale message: drop it)."""
        with self.db.tx() as t:
            c = t.one(
                "SELECT * FROM chunks WHERE job_id=? AND idx=? AND state='queued' AND attempt=?"
                + self.db.skip_locked,
                (job_id, idx, attempt),
            )
            if c is None:
                return None
            job = t.one("SELECT state, spec FROM jobs WHERE id=?", (job_id,))
            if job is None or job["state"] not in ACTIVE:
                t.run(
                    "UPDATE chunks SET state='cancelled' WHERE job_id=? AND idx=? AND state='queued'",
                    (job_id, idx),
                )
                return None
            if not t.run(
                "UPDATE chunks SET state='running', lease_until=NOW+?, worker=?, progress=0, "
                "started=NOW WHERE job_id=? AND idx=? AND state='queued' AND attempt=?",
                (lease, worker, job_id, idx, attempt),
            ):
                return None
            self._bump(t, job_id, ", state='running', started=COALESCE(started, NOW)")
        return {**c, "state": "running", "worker": worker, "spec": job["spec"]}

    def renew(
        self,
        job_id: str,
        idx: int,
        attempt: int,
        worker: str,
        lease: float,
        progress: int | None = None,
    ) -> bool:
        """Extend `worker`'s lease (and record frames done). False: the chunk is no longer
        this worker's (cancelled, or its lease ran out and it was requeued)."""
        args = (lease, job_id, idx, attempt, worker)
        where = "WHERE job_id=? AND idx=? AND attempt=? AND worker=? AND state='running'"
        if progress is None:
            return self.db.run(f"UPDATE chunks SET lease_until=NOW+? {where}", args) == 1
        with self.db.tx() as t:
            n = t.run(
                f"UPDATE chunks SET lease_until=NOW+?, progress=? {where}",
                (lease, progress, *args[1:]),
            )
            if n:
                self._bump(t, job_id)
        return n == 1

    def finish(
        self, job_id: str, idx: int, attempt: int, worker: str, seconds: float
    ) -> tuple[bool, bool]:
        """running -> done, if this is still `worker`'s `attempt` (one conditional update: a
        worker that lost the chunk while paused changes nothing). Returns (this call finished
        it, every chunk of the job is done)."""
        with self.db.tx() as t:
            if not t.run(
                "UPDATE chunks SET state='done', finished=NOW, seconds=?, progress=nframes, "
                "lease_until=NULL WHERE job_id=? AND idx=? AND attempt=? AND worker=? "
                "AND state='running'",
                (seconds, job_id, idx, attempt, worker),
            ):
                return False, False
            c = t.row("SELECT nframes FROM chunks WHERE job_id=? AND idx=?", (job_id, idx))
            self._bump(
                t,
                job_id,
                ", chunks_done=chunks_done+1, frames_done=frames_done+?, render_s=render_s+?",
                (c["nframes"], seconds),
            )
            j = t.row("SELECT chunks_done, chunks_total FROM jobs WHERE id=?", (job_id,))
        return True, j["chunks_done"] >= j["chunks_total"]

    def requeue(
        self,
        job_id: str,
        idx: int,
        attempt: int,
        worker: str | None = None,
        *,
        delay: float = 0.0,
        failed: bool = True,
        error: str | None = None,
        expired: bool = False,
    ) -> bool:
        """running -> queued as the next attempt, dispatched after `delay` seconds. `failed`
        counts it against max_attempts (a hand-back at shutdown does not). `worker`: only
        that worker's; `expired`: only if its lease has run out (the reaper: a lease renewed
        since it looked is left alone)."""
        args = [delay, int(failed), error, job_id, idx, attempt]
        extra = ""
        if worker is not None:
            extra, args = " AND worker=?", [*args, worker]
        if expired:
            extra += " AND lease_until < NOW"
        with self.db.tx() as t:
            n = t.run(
                "UPDATE chunks SET state='queued', attempt=attempt+1, lease_until=NULL, worker=NULL, "
                "progress=0, sent_at=NULL, not_before=NOW+?, failures=failures+?, error=? "
                f"WHERE job_id=? AND idx=? AND attempt=? AND state='running'{extra}",
                args,
            )
            if n:
                self._bump(t, job_id, ", retries=retries+?", (int(failed),))
        return n == 1

    def expired(self) -> list[dict]:
        """Running chunks whose lease ran out, by the database's clock (their worker is gone
        or stuck)."""
        return self.db.all(
            "SELECT job_id, idx, attempt, failures, frames, worker FROM chunks "
            "WHERE state='running' AND lease_until < NOW"
        )

    # ================================================================ job transitions
    def _end(self, job_id: str, state: str, error: str | None) -> bool:
        with self.db.tx() as t:
            n = t.run(
                "UPDATE jobs SET state=?, error=?, finished=NOW, version=version+1 "
                "WHERE id=? AND state IN ('queued','running')",
                (state, error, job_id),
            )
            if n:
                t.run(
                    "UPDATE chunks SET state='cancelled', lease_until=NULL WHERE job_id=? "
                    "AND state IN ('queued','running')",
                    (job_id,),
                )
                t.notify(job_id)
        return n == 1

    def cancel_job(self, job_id: str) -> bool:
        """queued|running -> cancelled (its chunks too). False if it had ended."""
        return self._end(job_id, "cancelled", None)

    def fail_job(self, job_id: str, message: str) -> bool:
        """queued|running -> failed with `message`. False if it had ended."""
        return self._end(job_id, "failed", message)

    def complete_job(self, job_id: str) -> bool:
        """running -> done, once every chunk is done (after the manifests were merged)."""
        with self.db.tx() as t:
            n = t.run(
                "UPDATE jobs SET state='done', finished=NOW, version=version+1 "
                "WHERE id=? AND state='running' AND chunks_done >= chunks_total",
                (job_id,),
            )
            if n:
                t.notify(job_id)
        return n == 1

    def finishing(self) -> list[str]:
        """Running jobs whose chunks are all done (a finaliser died before marking them)."""
        return [
            r["id"]
            for r in self.db.all(
                "SELECT id FROM jobs WHERE state='running' AND chunks_done >= chunks_total"
            )
        ]

    def delete_job(self, job_id: str) -> bool:
        """Forget an ended job (the caller removes its folder). False if it is live or gone."""
        with self.db.tx() as t:
            n = t.run(
                "DELETE FROM jobs WHERE id=? AND state IN ('done','failed','cancelled')", (job_id,)
            )
            if n:
                t.run("DELETE FROM chunks WHERE job_id=?", (job_id,))
                t.run("DELETE FROM job_assets WHERE job_id=?", (job_id,))
                t.notify(job_id)
        return n == 1

    def ended_before(self, age: float, limit: int = 1000) -> list[str]:
        """Jobs that ended more than `age` seconds ago."""
        return [
            r["id"]
            for r in self.db.all(
                "SELECT id FROM jobs WHERE state IN ('done','failed','cancelled') "
                "AND finished < NOW - ? LIMIT ?",
                (age, limit),
            )
        ]

    def job_ids(self, ids: list[str]) -> set[str]:
        """Those of `ids` that are jobs in the table."""
        return set(self.versions(ids))

    # ================================================================ dispatch
    def unsent(self, limit: int = 500) -> list[tuple[str, int, int]]:
        """Queued chunks of live jobs whose current attempt has no message yet and may go now,
        oldest job first: (job id, idx, attempt)."""
        rows = self.db.all(
            "SELECT c.job_id, c.idx, c.attempt FROM chunks c JOIN jobs j ON j.id=c.job_id "
            "WHERE c.state='queued' AND c.sent_at IS NULL AND c.not_before <= NOW "
            "AND j.state IN ('queued','running') ORDER BY j.seq, c.idx LIMIT ?",
            (limit,),
        )
        return [(r["job_id"], r["idx"], r["attempt"]) for r in rows]

    def mark_sent(self, chunks: list[tuple[str, int, int]], older: float | None = None) -> list:
        """Record that the chunks' messages are being sent; returns those this caller may
        send (each chunk goes to one sender: another dispatcher may have marked it first).
        `older`: re-sending chunks marked at least that many seconds ago."""
        out = []
        cond = "sent_at IS NULL" if older is None else "sent_at <= NOW - ?"
        with self.db.tx() as t:
            for job_id, idx, attempt in chunks:
                args = (job_id, idx, attempt) + (() if older is None else (older,))
                if t.run(
                    "UPDATE chunks SET sent_at=NOW WHERE job_id=? AND idx=? AND attempt=? "
                    f"AND state='queued' AND {cond}",
                    args,
                ):
                    out.append((job_id, idx, attempt))
        return out

    def unmark_sent(self, chunks: list[tuple[str, int, int]]) -> None:
        """The send failed (the queue is down): the chunks are unsent again."""
        with self.db.tx() as t:
            for job_id, idx, attempt in chunks:
                t.run(
                    "UPDATE chunks SET sent_at=NULL WHERE job_id=? AND idx=? AND attempt=? "
                    "AND state='queued'",
                    (job_id, idx, attempt),
                )

    def waiting(self, older: float, limit: int) -> tuple[int, list[tuple[str, int, int]]]:
        """(queued chunks whose message was sent more than `older` seconds ago, the `limit`
        oldest of them)."""
        n = self.db.row(
            "SELECT COUNT(*) AS n FROM chunks WHERE state='queued' AND sent_at IS NOT NULL "
            "AND sent_at < NOW - ?",
            (older,),
        )["n"]
        rows = (
            self.db.all(
                "SELECT job_id, idx, attempt FROM chunks WHERE state='queued' AND sent_at IS NOT NULL "
                "AND sent_at < NOW - ? ORDER BY sent_at LIMIT ?",
                (older, limit),
            )
            if limit > 0
            else []
        )
        return int(n), [(r["job_id"], r["idx"], r["attempt"]) for r in rows]

    def lead(self, name: str, holder: str, seconds: float) -> bool:
        """Take or keep the lease on a singleton role (the dispatcher, the sweeper), for
        `seconds` by the database's clock."""
        with self.db.tx() as t:
            t.lock("leader:" + name)
            if t.run(
                "UPDATE leaders SET holder=?, until=NOW+? WHERE name=? AND (holder=? OR until < NOW)",
                (holder, seconds, name, holder),
            ):
                return True
            if t.one("SELECT 1 AS x FROM leaders WHERE name=?", (name,)):
                return False
            t.run(
                "INSERT INTO leaders (name, holder, until) VALUES (?,?,NOW+?)",
                (name, holder, seconds),
            )
            return True

    # ================================================================ metrics
    def counts_by_state(self) -> dict[str, int]:
        out = dict.fromkeys(JOB_STATES, 0)
        for r in self.db.all("SELECT state, COUNT(*) AS n FROM jobs GROUP BY state"):
            out[r["state"]] = int(r["n"])
        return out

    def chunk_counts(self) -> dict[str, int]:
        return {
            r["state"]: int(r["n"])
            for r in self.db.all("SELECT state, COUNT(*) AS n FROM chunks GROUP BY state")
        }

    def frame_stats(self) -> tuple[int, float]:
        r = self.db.row(
            "SELECT COALESCE(SUM(nframes), 0) AS n, COALESCE(SUM(seconds), 0) AS s "
            "FROM chunks WHERE state='done'"
        )
        return int(r["n"]), float(r["s"])

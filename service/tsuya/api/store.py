"""The job table (SQLite): the source of truth for jobs, their chunks and the assets.

Every state change is one conditional UPDATE (compare-and-set), so any number of worker
processes, a restarted API and the lease reaper can race on a row and exactly one wins.
Tables:
  assets(sha256, kind, ext, size, filename, created)
  jobs(id, owner, state, name, spec, request_hash, idem_key, frames_total, chunk_size,
       animation, created, started, finished, error)
  chunks(job_id, idx, frames, state, attempts, lease_until, worker, progress, started,
         finished, seconds)
Job states: queued, running, done, failed, cancelled. Chunk states: queued, running,
done, cancelled.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from pathlib import Path

JOB_STATES = ("queued", "running", "done", "failed", "cancelled")
ACTIVE = ("queued", "running")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS assets (
  sha256 TEXT PRIMARY KEY, kind TEXT NOT NULL, ext TEXT NOT NULL, size INTEGER NOT NULL,
  filename TEXT, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS jobs (
  seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT UNIQUE NOT NULL, owner TEXT NOT NULL,
  state TEXT NOT NULL, name TEXT NOT NULL, spec TEXT NOT NULL, request_hash TEXT NOT NULL,
  idem_key TEXT, frames_total INTEGER NOT NULL, chunk_size INTEGER NOT NULL,
  animation TEXT, created REAL NOT NULL, started REAL, finished REAL, error TEXT);
CREATE UNIQUE INDEX IF NOT EXISTS jobs_idem ON jobs(owner, idem_key) WHERE idem_key IS NOT NULL;
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state);
CREATE TABLE IF NOT EXISTS chunks (
  job_id TEXT NOT NULL, idx INTEGER NOT NULL, frames TEXT NOT NULL, state TEXT NOT NULL,
  attempts INTEGER NOT NULL DEFAULT 0, lease_until REAL, worker TEXT,
  progress INTEGER NOT NULL DEFAULT 0, started REAL, finished REAL, seconds REAL,
  PRIMARY KEY (job_id, idx));
CREATE INDEX IF NOT EXISTS chunks_state ON chunks(state);
"""


class Store:
    """Thread-safe access to the job table: one connection per thread."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        c = self.conn()
        c.executescript(_SCHEMA)

    def conn(self) -> sqlite3.Connection:
        c = getattr(self._local, "c", None)
        if c is None:
            c = sqlite3.connect(
                self.path, timeout=60, isolation_level=None, check_same_thread=False
            )
            c.row_factory = sqlite3.Row
            c.execute("PRAGMA journal_mode=WAL")
            c.execute("PRAGMA synchronous=NORMAL")
            c.execute("PRAGMA busy_timeout=60000")
            self._local.c = c
        return c

    def x(self, sql: str, args=()) -> sqlite3.Cursor:
        return self.conn().execute(sql, args)

    def tx(self):
        """`with store.tx() as c:` an IMMEDIATE transaction."""
        return _Tx(self.conn())

    # ---------------------------------------------------------------- assets
    def asset(self, sha: str) -> sqlite3.Row | None:
        return self.x("SELECT * FROM assets WHERE sha256=?", (sha,)).fetchone()

    def add_asset(self, sha: str, kind: str, ext: str, size: int, filename: str | None) -> bool:
        cur = self.x(
            "INSERT OR IGNORE INTO assets VALUES (?,?,?,?,?,?)",
            (sha, kind, ext, size, filename, time.time()),
        )
        return cur.rowcount == 1

    # ---------------------------------------------------------------- jobs
    def job(self, job_id: str) -> sqlite3.Row | None:
        return self.x("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()

    def job_by_idem(self, owner: str, key: str) -> sqlite3.Row | None:
        return self.x("SELECT * FROM jobs WHERE owner=? AND idem_key=?", (owner, key)).fetchone()

    def active_jobs(self) -> int:
        return self.x("SELECT COUNT(*) FROM jobs WHERE state IN ('queued','running')").fetchone()[0]

    def insert_job(self, row: dict, chunks: list[list[int]]) -> None:
        with self.tx() as c:
            c.execute(
                "INSERT INTO jobs (id, owner, state, name, spec, request_hash, idem_key, frames_total,"
                " chunk_size, animation, created) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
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
                    time.time(),
                ),
            )
            c.executemany(
                "INSERT INTO chunks (job_id, idx, frames, state) VALUES (?,?,?,'queued')",
                [(row["id"], i, json.dumps(f)) for i, f in enumerate(chunks)],
            )

    def list_jobs(self, owner: str | None, state: str | None, limit: int, before: int | None):
        sql, args = "SELECT * FROM jobs WHERE 1=1", []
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
        rows = self.x(sql, args).fetchall()
        return rows[:limit], (rows[limit - 1]["seq"] if len(rows) > limit else None)

    def chunks(self, job_id: str) -> list[sqlite3.Row]:
        return self.x("SELECT * FROM chunks WHERE job_id=? ORDER BY idx", (job_id,)).fetchall()

    def frames_done(self, job_id: str) -> int:
        rows = self.x(
            "SELECT state, frames, progress FROM chunks WHERE job_id=?", (job_id,)
        ).fetchall()
        return sum(
            len(json.loads(r["frames"]))
            if r["state"] == "done"
            else r["progress"]
            if r["state"] == "running"
            else 0
            for r in rows
        )

    def counts_by_state(self) -> dict[str, int]:
        out = dict.fromkeys(JOB_STATES, 0)
        for r in self.x("SELECT state, COUNT(*) n FROM jobs GROUP BY state"):
            out[r["state"]] = r["n"]
        return out

    def chunk_counts(self) -> dict[str, int]:
        return {
            r["state"]: r["n"]
            for r in self.x("SELECT state, COUNT(*) n FROM chunks GROUP BY state")
        }

    def frame_stats(self) -> tuple[int, float]:
        r = self.x(
            "SELECT COALESCE(SUM(json_array_length(frames)),0) n, COALESCE(SUM(seconds),0) s "
            "FROM chunks WHERE state='done'"
        ).fetchone()
        return int(r["n"]), float(r["s"])


class _Tx:
    def __init__(self, c: sqlite3.Connection):
        self.c = c

    def __enter__(self):
        self.c.execute("BEGIN IMMEDIATE")
        return self.c

    def __exit__(self, typ, val, tb):
        self.c.execute("COMMIT" if typ is None else "ROLLBACK")
        return False

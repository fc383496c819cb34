"""The change feed: one per API process, however many event streams are open. Streams wait
on a job's `Watch`; the feed learns of changes (PostgreSQL: LISTEN/NOTIFY on the channel
the store notifies in every transaction that changes a job; SQLite: one query of the
watched jobs' versions per tick) and takes one snapshot of each changed job, which every
stream of that job then sends. Its cost grows with the jobs watched, not with their chunks
or the streams."""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Callable

from ..errors import Unavailable
from .db import PostgresDatabase
from .store import Store

log = logging.getLogger("tsuya.feed")


class Watch:
    """A job's latest snapshot and an event set when a newer one comes."""

    def __init__(self):
        self.version = -1
        self.snapshot: dict | None = None
        self.event = asyncio.Event()
        self.streams = 0

    def publish(self, version: int, snapshot: dict | None) -> None:
        self.version, self.snapshot = version, snapshot
        old, self.event = self.event, asyncio.Event()
        old.set()


class Feed:
    def __init__(self, store: Store, snapshot: Callable[[str], dict | None], tick: float = 0.25):
        self.store, self.snapshot, self.tick = store, snapshot, tick
        self.watches: dict[str, Watch] = {}
        self._dirty: set[str] = set()
        self._task: asyncio.Task | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._listener: threading.Thread | None = None
        self._stop = threading.Event()

    # ------------------------------------------------------------ lifecycle
    def start(self) -> None:
        loop = self._loop = asyncio.get_running_loop()
        self._task = loop.create_task(self._run())
        db = self.store.db
        if isinstance(db, PostgresDatabase):
            self._listener = threading.Thread(
                target=self._listen, args=(db, loop), name="tsuya-feed", daemon=True
            )
            self._listener.start()

    async def close(self) -> None:
        self._stop.set()
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except (asyncio.CancelledError, Exception):
                pass

    # ------------------------------------------------------------ streams
    def watch(self, job_id: str) -> Watch:
        w = self.watches.get(job_id)
        if w is None:
            w = self.watches[job_id] = Watch()
            self._dirty.add(job_id)
        w.streams += 1
        return w

    def unwatch(self, job_id: str) -> None:
        w = self.watches.get(job_id)
        if w is not None:
            w.streams -= 1
            if w.streams <= 0:
                del self.watches[job_id]

    # ------------------------------------------------------------ the loop
    def _notified(self, job_id: str) -> None:
        if job_id in self.watches:
            self._dirty.add(job_id)

    def _listen(self, db: PostgresDatabase, loop: asyncio.AbstractEventLoop) -> None:
        """PostgreSQL: LISTEN on the store's channel; reconnects when the server goes away."""
        while not self._stop.is_set():
            try:
                conn = db.connect()
                try:
                    conn.execute(f"LISTEN {db.CHANNEL}")
                    while not self._stop.is_set():
                        for n in conn.notifies(timeout=1.0):
                            loop.call_soon_threadsafe(self._notified, n.payload)
                finally:
                    conn.close()
            except Exception as e:
                log.debug("feed listener: %s", e)
                self._stop.wait(1.0)

    async def _run(self) -> None:
        polls = self._listener is None
        n = 0
        while True:
            await asyncio.sleep(self.tick)
            n += 1
            if not self.watches:
                continue
            # SQLite: every tick; PostgreSQL: the notified jobs, and every 4 s a check of all
            # (a notification lost while the listener reconnected)
            if polls or n % 16 == 0:
                ids = list(self.watches)
            else:
                ids = [i for i in self._dirty if i in self.watches]
            self._dirty.clear()
            if not ids:
                continue
            try:
                await asyncio.to_thread(self._refresh, ids, asyncio.get_running_loop())
            except Unavailable:
                pass
            except Exception:
                log.exception("change feed")

    def _refresh(self, ids: list[str], loop: asyncio.AbstractEventLoop) -> None:
        versions = self.store.versions(ids)
        for job_id in ids:
            w = self.watches.get(job_id)
            if w is None:
                continue
            v = versions.get(job_id, (None, None))[0]
            if v is None:  # deleted
                loop.call_soon_threadsafe(w.publish, 1 << 62, None)
            elif v != w.version:
                snap = self.snapshot(job_id)
                loop.call_soon_threadsafe(w.publish, v, snap)

"""The background loop every service process runs (the API and each worker): it sends
unsent chunks at once, and, in whichever process holds the lease on the role, re-sends what
the queue lost, reaps expired leases and sweeps. It also cleans this host's work folders.
A database or queue that is down is logged once per outage and retried."""

from __future__ import annotations

import logging
import threading
import time

from ..errors import Unavailable
from .assets import Assets
from .dispatch import Dispatcher
from .reaper import clean_work, reap, sweep
from .store import Store

log = logging.getLogger("tsuya.loop")


class Loop:
    def __init__(self, settings, store: Store, queue, name: str, *, sweeper: bool = True):
        self.settings, self.store, self.queue, self.name = settings, store, queue, name
        self.dispatcher = Dispatcher(store, queue)
        self.assets = Assets(settings, store)
        self.sweeper = sweeper
        self.wake = threading.Event()
        self.stop = threading.Event()
        self.period = min(1.0, settings.lease_seconds / 4)
        self.down: str | None = None  # what is unreachable, while it is
        self._last = {"lead": 0.0, "work": 0.0, "sweep": 0.0}
        self._leader = False
        self.thread = threading.Thread(target=self._run, name="tsuya-loop", daemon=True)

    def start(self) -> Loop:
        self.thread.start()
        return self

    def close(self, timeout: float = 2.0) -> None:
        self.stop.set()
        self.wake.set()
        self.thread.join(timeout)

    def _due(self, what: str, every: float, now: float) -> bool:
        if now - self._last[what] >= every:
            self._last[what] = now
            return True
        return False

    def once(self) -> None:
        """One pass (the tests drive it directly)."""
        s, now = self.settings, time.time()
        self.dispatcher.send_unsent()
        if self._due("lead", self.period, now):
            self._leader = self.store.lead("dispatch", self.name, 3 * max(self.period, 1.0))
        if self._leader:
            self.dispatcher.resend_lost()
            reap(s, self.store)
        if self._due("work", s.lease_seconds, now):
            clean_work(s, self.store)
        if (
            self.sweeper
            and self._due("sweep", s.sweep_seconds, now)
            and self.store.lead("sweep", self.name, s.sweep_seconds)
        ):
            sweep(s, self.store, self.assets)

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                self.once()
                if self.down:
                    log.warning("%s is reachable again", self.down)
                    self.down = None
            except Unavailable as e:
                if self.down != e.field:
                    log.warning("%s; retrying", e)
                    self.down = e.field
            except Exception:
                log.exception("background loop")
            self.wake.wait(self.period)
            self.wake.clear()

"""The dispatcher: the job table is the truth, the queue only delivers. It keeps the two
in step:

- `send_unsent`: every queued chunk whose current attempt has no message yet (a new job, a
  requeued chunk once its backoff has passed, a send that failed while the queue was down)
  is marked sent and sent. Any process may run it; the marking makes each send happen once.
- `resend_lost`: when the queue holds fewer messages than there are queued chunks whose
  message was sent (Redis lost its data, a process died between marking and sending, a
  worker died holding a message it had not claimed), the oldest of those chunks are sent
  again, as many as are missing. Duplicates are harmless: `Store.claim` takes only the
  current attempt, once. One process (the leader) runs it.
"""

from __future__ import annotations

import logging

from ..errors import Unavailable
from . import queue as q
from .store import Store

log = logging.getLogger("tsuya.dispatch")

BATCH = 500
GRACE = 2.0  # seconds a fresh message may be between the queue and a worker's claim


class Dispatcher:
    def __init__(self, store: Store, queue):
        self.store, self.queue = store, queue

    def _send(self, marked: list[tuple[str, int, int]]) -> int:
        for i, (job_id, idx, attempt) in enumerate(marked):
            try:
                q.send(self.queue, job_id, idx, attempt)
            except Unavailable:
                self.store.unmark_sent(marked[i:])
                raise
        return len(marked)

    def send_unsent(self) -> int:
        """Send the messages of unsent chunks; returns how many. Unavailable if the queue
        is down (what was not sent stays unsent)."""
        n = 0
        while True:
            batch = self.store.unsent(BATCH)
            if not batch:
                return n
            marked = self.store.mark_sent(batch)
            n += self._send(marked)
            if len(batch) < BATCH:
                return n

    def resend_lost(self, grace: float = GRACE) -> int:
        """Re-send as many queued chunks as the queue is short of messages; returns how many."""
        waiting, _ = self.store.waiting(grace, 0)
        if waiting == 0:
            return 0
        short = waiting - q.pending(self.queue)
        if short <= 0:
            return 0
        _, oldest = self.store.waiting(grace, short)
        marked = self.store.mark_sent(oldest, older=grace)
        if marked:
            log.warning(
                "the queue is short of %d messages (%d chunks waiting); re-sending %d",
                short,
                waiting,
                len(marked),
            )
        return self._send(marked)

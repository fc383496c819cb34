"""A render worker: one process, one warm GL context, a queue dequeue loop, a lease
heartbeat and the background loop (`loop.Loop`).

A message `(job, idx, attempt)` is claimed in the table (`Store.claim`; a stale or repeated
one is dropped). The chunk renders into this host's own work folder (`work_dir`); its
finished frames and manifest part are then moved into the attempt's staged folder in the
shared storage, each one atomically (a rename, or a copy to a temporary file there and a
rename); `Store.finish` marks the chunk done if this attempt still owns it, and only then
are the staged files renamed into the job's output folder (`submit.promote`); the last
chunk's worker merges the job's manifest. A worker presumed lost and then back finds its
finish refused and removes what it staged: each frame is written once, whole, by the
attempt that finished.

Failures: a spec or render error (`TsuyaError`) fails the job at once (it would fail again);
anything else (a full disk, a GL crash) requeues the chunk after a backoff with jitter, and
fails the job with the last reason once it has failed `max_attempts` times. SIGTERM: the
frame in flight finishes, the chunk is handed back uncounted, the process exits.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import shutil
import signal
import socket
import threading
import time
from typing import TYPE_CHECKING

from ..errors import TsuyaError, Unavailable
from ..io import atomic
from ..io.atomic import write_bytes
from . import queue as q
from .loop import Loop
from .reaper import frames_label, work_folder
from .retry import backoff
from .store import ACTIVE, Store
from .submit import PART, finalize, job_dir, promote, scrub, staged_dir

if TYPE_CHECKING:  # for annotations: the engine (GL) is imported when the worker runs
    from ..rendering.engine import Engine

log = logging.getLogger("tsuya.worker")


class _Stop(Exception):
    """The chunk is no longer this worker's (cancelled, or its lease went elsewhere)."""


def describe(e: BaseException, settings) -> str:
    """A failure as the user may read it: no server paths."""
    if isinstance(e, OSError) and e.strerror:
        return (
            f"{e.strerror} writing the outputs"
            if e.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS)
            else e.strerror
        )
    msg = f"{type(e).__name__}: {e}"
    for p in sorted({str(settings.storage), str(settings.work_path)}, key=len, reverse=True):
        msg = msg.replace(p, "")
    return msg[:500]


class Worker:
    def __init__(self, settings, queue, store: Store | None = None):
        self.settings = settings
        self.queue = queue
        self.store = store or Store.open(settings)
        self.name = f"{socket.gethostname()}:{os.getpid()}"
        # the process's GL engine (rendering.engine), opened by `run`
        self.engine: Engine | None = None
        self.jobs_seen: set[str] = set()
        self.stopping = threading.Event()  # for the helper threads; set outside signal handlers
        self._signalled = False  # set by the signal handler (no locks there)
        self.current: tuple[str, int, int] | None = None
        self._lock = threading.Lock()

    def stop_requested(self) -> bool:
        return self._signalled or self.stopping.is_set()

    # -------------------------------------------------------------- leases
    def _heartbeat(self):
        while not self.stopping.wait(self.settings.lease_seconds / 4):
            with self._lock:
                cur = self.current
            if cur:
                try:
                    self.store.renew(*cur, self.name, self.settings.lease_seconds)
                except Unavailable:
                    pass  # the database is down; the lease may run out, the chunk is redone
                except Exception:
                    log.exception("heartbeat")

    # -------------------------------------------------------------- one message
    def handle(self, job_id: str, idx: int, attempt: int = 1) -> None:
        """Run the message if it claims the chunk; drop it if it is stale or repeated."""
        chunk = self.store.claim(job_id, idx, attempt, self.name, self.settings.lease_seconds)
        if chunk is None:
            return
        self.run_chunk(chunk)

    def run_chunk(self, chunk: dict) -> None:
        s, st = self.settings, self.store
        job_id, idx, attempt = chunk["job_id"], chunk["idx"], chunk["attempt"]
        frames = json.loads(chunk["frames"])
        folder = job_dir(s, job_id)
        work = work_folder(s, job_id, idx, attempt, self.name)
        stage, finished = staged_dir(s, job_id, idx, attempt), False
        with self._lock:
            self.current = (job_id, idx, attempt)
        self.jobs_seen.add(job_id)
        t0 = time.perf_counter()
        try:
            from ..rendering.batch import Cancelled, render_job
            from ..spec import parse_spec

            try:
                job = parse_spec(json.loads(chunk["spec"]), folder / "input")
            except TsuyaError as e:
                raise scrub(e, folder / "input") from None
            shutil.rmtree(work, ignore_errors=True)
            work.mkdir(parents=True)

            def progress(k, total):
                if not st.renew(job_id, idx, attempt, self.name, s.lease_seconds, progress=k):
                    raise _Stop()

            def cancelled():
                if self.stop_requested():
                    return True
                r = st.job(job_id)
                return r is None or r["state"] not in ACTIVE

            first = job.spec.outputs.first_frame  # the chunk holds 0-based indices
            manifest = render_job(
                job,
                frames=[first + i for i in frames],
                out_dir=work,
                engine=self.engine,
                progress=progress,
                cancelled=cancelled,
            )
            if not (folder / "out").is_dir():
                raise _Stop()  # the job was deleted
            stage.mkdir(parents=True, exist_ok=True)
            for rec in manifest["frames"]:
                for fname in rec["files"].values():
                    atomic.move(work / fname, stage / fname)
            write_bytes(stage / PART, json.dumps(manifest).encode())
            done, last = st.finish(job_id, idx, attempt, self.name, time.perf_counter() - t0)
            if not done:  # the chunk went to another attempt meanwhile: leave no trace
                return
            finished = True  # what is staged is the chunk's now (the finaliser promotes it)
            promote(s, job_id, idx, attempt)
            if last:
                finalize(s, st, job_id)
        except (_Stop, Cancelled):
            if self.stop_requested():  # shutting down: hand the chunk back, this try not counted
                st.requeue(job_id, idx, attempt, self.name, failed=False)
        except TsuyaError as e:  # bad input or the renderer's own error: it would fail again
            if isinstance(e, Unavailable):
                raise
            if st.fail_job(job_id, str(scrub(e, folder / "input"))):
                log.warning("job %s failed: %s", job_id, e)
        except Exception as e:
            reason = describe(e, s)
            failures = chunk["failures"] + 1
            if not isinstance(e, OSError):
                log.exception("job %s chunk %d", job_id, idx)
            if failures >= s.max_attempts:
                msg = (
                    f"chunk {idx} ({frames_label(chunk['frames'])}) failed {failures} times; "
                    f"last: {reason}"
                )
                if st.fail_job(job_id, msg):
                    log.warning("job %s failed: %s", job_id, msg)
            else:
                delay = backoff(failures, s.retry_base_seconds, s.retry_max_seconds)
                if st.requeue(job_id, idx, attempt, self.name, delay=delay, error=reason):
                    log.warning(
                        "job %s chunk %d: %s; retrying in %.1f s", job_id, idx, reason, delay
                    )
        finally:
            with self._lock:
                self.current = None
            shutil.rmtree(work, ignore_errors=True)
            if not finished:
                shutil.rmtree(stage, ignore_errors=True)

    # -------------------------------------------------------------- the process
    def run(self) -> int:
        """Dequeue and execute until stopped or recycled. Returns 0, or 75 to be restarted."""
        from ..rendering.engine import shared

        q.set_handler(self.handle)

        def on_signal(*_):  # a flag only: Event.set here could deadlock with a wait it interrupted
            self._signalled = True

        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, on_signal)
        engine = self.engine = shared().open()
        info = engine.info
        log.warning(
            "tsuya worker %s: GL_RENDERER %s (%s); job table %s, queue %s, work folder %s",
            self.name,
            info.get("GL_RENDERER") if isinstance(info, dict) else info,
            engine.fingerprint,
            self.store.db.kind,
            "redis" if self.settings.redis_url else "sqlite",
            self.settings.work_path,
        )
        self.settings.work_path.mkdir(parents=True, exist_ok=True)
        threading.Thread(target=self._heartbeat, name="tsuya-heartbeat", daemon=True).start()
        loop = Loop(self.settings, self.store, self.queue, self.name, sweeper=False).start()
        blocking = bool(getattr(self.queue.storage, "blocking", False))
        code, down = 0, False
        try:
            while not self.stop_requested():
                try:
                    task = self.queue.dequeue()
                    if down:
                        log.warning("the queue is reachable again")
                        down = False
                except Exception as e:
                    if not down:
                        log.warning("reading the queue: %s; retrying", type(e).__name__)
                        down = True
                    time.sleep(1.0)
                    continue
                if task is None:
                    if not blocking:
                        time.sleep(self.settings.poll_seconds)
                    continue
                try:
                    self.queue.execute(task)
                except Exception:
                    log.exception("task %s", task.id)
                if len(self.jobs_seen) >= self.settings.recycle_after:
                    log.warning(
                        "tsuya worker %s: recycled after %d jobs", self.name, len(self.jobs_seen)
                    )
                    code = 75
                    break
        finally:
            self.stopping.set()
            loop.close()
            engine.close()
        return code


def run_worker(settings) -> int:
    queue = q.make_queue(settings)
    return Worker(settings, queue).run()

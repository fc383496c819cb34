"""`tsuya serve` (the API plus embedded worker processes) and `tsuya worker`."""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading

from ..settings import Settings

log = logging.getLogger("tsuya.service")


def _die_with_parent():  # preexec_fn: SIGTERM when the parent (serve) dies, however it dies
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class Supervisor:
    """Keeps `n` `tsuya worker` processes running; one that exits (recycled, crashed) is replaced."""

    def __init__(self, settings: Settings, n: int):
        self.settings, self.n = settings, n
        self.procs: list[subprocess.Popen] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, name="tsuya-supervisor", daemon=True)

    def _spawn(self) -> subprocess.Popen:
        env = {**os.environ, **self.settings.env()}
        return subprocess.Popen(
            [sys.executable, "-m", "tsuya.cli", "worker"], env=env, preexec_fn=_die_with_parent
        )

    def start(self):
        self.procs = [self._spawn() for _ in range(self.n)]
        self.thread.start()

    def _loop(self):
        while not self.stop.wait(0.5):
            for i, p in enumerate(self.procs):
                if p.poll() is not None and not self.stop.is_set():
                    log.warning("worker %d exited (%s); starting another", p.pid, p.returncode)
                    self.procs[i] = self._spawn()

    def shutdown(self, timeout: float = 20.0):
        self.stop.set()
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()


def serve(settings: Settings) -> int:
    import uvicorn

    from .app import create_app

    logging.basicConfig(
        level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    settings.storage.mkdir(parents=True, exist_ok=True)
    app = create_app(settings)
    sup = Supervisor(settings, settings.workers)
    sup.start()
    try:
        uvicorn.run(
            app,
            host=settings.host,
            port=settings.port,
            log_level="warning",
            timeout_graceful_shutdown=5,
        )
    finally:
        sup.shutdown()
    return 0


def worker(settings: Settings) -> int:
    from .engine import run_worker

    code = run_worker(settings)
    if code == 75:  # recycled: a fresh process, a fresh GL context
        os.execv(sys.executable, [sys.executable, "-m", "tsuya.cli", "worker"])
    return code

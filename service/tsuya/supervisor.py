"""The service's processes: `serve` runs the app (`server.create_app`) under uvicorn, with
the connection limits of `api.http`, and keeps its embedded `tsuya worker` processes going
(`Supervisor`); `worker` runs one worker, re-executing itself when it is recycled."""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading

from .errors import SpecError
from .version import __version__

log = logging.getLogger("tsuya.server")


def _die_with_parent():  # preexec_fn: SIGTERM when the parent (serve) dies, however it dies
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class Supervisor:
    """Keeps `n` `tsuya worker` processes running; one that exits (recycled, crashed) is replaced."""

    def __init__(self, settings, n: int, args: list[str]):
        self.settings, self.n, self.args = settings, n, args
        self.procs: list[subprocess.Popen] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, name="tsuya-supervisor", daemon=True)

    def _spawn(self) -> subprocess.Popen:
        env = {**os.environ, **self.settings.env()}
        return subprocess.Popen(
            [sys.executable, "-m", "tsuya.cli", "worker", *self.args],
            env=env,
            preexec_fn=_die_with_parent,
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


def check_auth(settings) -> None:
    """Tokens are required on a non-loopback address unless `auth = "off"` (said loudly)."""
    if settings.tokens or settings.loopback:
        return
    if settings.auth == "off":
        log.warning(
            "AUTH IS OFF: tsuya serve on %s answers anyone who can reach it (TSUYA_AUTH=off); "
            "set TSUYA_TOKENS to require bearer tokens",
            settings.host,
        )
        return
    raise SpecError(
        "tokens",
        f"serving on {settings.host}, a non-loopback address, needs bearer tokens "
        "(TSUYA_TOKENS=tok1,tok2); set TSUYA_AUTH=off to serve without them",
    )


def serve(settings, log_args: list[str] | None = None) -> int:
    """`tsuya serve`: the API (uvicorn, with the connection limits of `api.http`) and the
    embedded workers."""
    import uvicorn

    from .api.http import protocol
    from .server import create_app

    check_auth(settings)
    settings.storage.mkdir(parents=True, exist_ok=True)
    app = create_app(settings)
    sup = Supervisor(settings, settings.workers, log_args or [])
    sup.start()
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        http=protocol(
            settings.header_timeout, settings.max_connections, settings.retry_after_seconds
        ),
        log_config=None,
        log_level="warning",
        access_log=False,
        timeout_keep_alive=max(1, round(settings.idle_timeout)),
        timeout_graceful_shutdown=5,
    )

    class Server(uvicorn.Server):
        async def startup(self, sockets=None):
            await super().startup(sockets)
            if self.started:
                log.warning(
                    "tsuya %s listening on http://%s:%d (job table %s, queue %s, "
                    "%d embedded workers, auth %s)",
                    __version__,
                    settings.host,
                    settings.port,
                    "postgresql" if settings.database_url else "sqlite",
                    "redis" if settings.redis_url else "sqlite",
                    settings.workers,
                    "on" if settings.tokens else "off",
                )

    server = Server(config)
    try:
        server.run()
    finally:
        sup.shutdown()
    return 0


def worker(settings) -> int:
    """`tsuya worker`: one render worker (re-executes itself when recycled)."""
    from .jobs.worker import run_worker

    code = run_worker(settings)
    if code == 75:  # recycled: a fresh process, a fresh GL context
        os.execv(sys.executable, [sys.executable, "-m", "tsuya.cli", "worker", *sys.argv[2:]])
    return code

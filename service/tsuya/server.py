"""The composition root of the service: `create_app` builds the FastAPI app from the API's
routers and the key editor's, around one shared state (settings, job table, queue, assets,
the GL engine and its warm previewer, the change feed, the preview cache); `serve` runs it with uvicorn and keeps
the embedded worker processes going; `worker` runs one worker. `api` and `web` do not import
each other: both are mounted here.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from starlette.concurrency import run_in_threadpool

from .errors import SpecError, TsuyaError
from .rendering.engine import Engine
from .rendering.engine import shared as shared_engine
from .rendering.live import LiveRenderer
from .version import __version__

log = logging.getLogger("tsuya.server")


class State:
    """What every route reaches through `request.app.state.tsuya`."""

    def __init__(self, settings, *, previews: bool = True):
        from .api.deps import authenticate
        from .api.metrics import Metrics
        from .api.preview import PreviewCache
        from .jobs import queue as q
        from .jobs.assets import Assets
        from .jobs.store import Store

        self.settings = settings
        self.store = Store.open(settings)
        self.queue = q.make_queue(settings)
        self.assets = Assets(settings, self.store)
        self.previews = PreviewCache(
            settings.storage / "previews",
            settings.preview_cache_entries,
            settings.preview_cache_bytes,
        )
        self.want_gl = previews
        self.gl = None  # the process's GL engine (tsuya.rendering.engine), opened in the lifespan
        self.live = None  # its warm previewer (rendering.live), for previews and the editor
        self.feed = None  # tsuya.jobs.feed.Feed, made in the lifespan
        self.loop = None  # tsuya.jobs.loop.Loop
        self.metrics = Metrics(self)
        self.auth = authenticate  # for the editor's routes (web does not import api)
        self.jobs_enabled = True  # POST /v1/jobs is mounted (the editor offers to submit)

    def wake(self) -> None:
        """Dispatch now (a job was just written)."""
        if self.loop is not None:
            self.loop.wake.set()


def _open_engine() -> Engine:
    """The process's engine, its context made now (or the reason it cannot be, `error`)."""
    engine = shared_engine()
    try:
        engine.open()
    except TsuyaError:
        pass  # kept in engine.error: /readyz answers 503 with it
    return engine


def create_app(settings, *, previews: bool = True) -> FastAPI:
    from .api import artifacts, assets, health, jobs, preview
    from .api.handlers import install
    from .api.middleware import BodyGuard, RequestContext
    from .jobs.feed import Feed
    from .jobs.loop import Loop
    from .web import router as editor

    st = State(settings, previews=previews)

    @asynccontextmanager
    async def lifespan(app):
        if st.want_gl:
            st.gl = await run_in_threadpool(_open_engine)
            if not st.gl.ready:
                log.error("no GL context: %s; previews and the editor are off", st.gl.error)
            st.live = LiveRenderer(st.gl, max_scenes=8, max_triangles=settings.max_triangles)
        st.feed = Feed(st.store, lambda job_id: jobs.snapshot(st, job_id))
        st.feed.start()
        name = f"api:{os.uname().nodename}:{os.getpid()}"
        st.loop = Loop(settings, st.store, st.queue, name).start()
        yield
        st.loop.close()
        await st.feed.close()
        if st.live is not None:
            await run_in_threadpool(st.live.release)
        if st.gl is not None:
            await run_in_threadpool(st.gl.close)

    app = FastAPI(
        title="Tsuya",
        version=__version__,
        lifespan=lifespan,
        description="Anime-style painted highlights, rendered headless: assets, jobs, previews.",
    )
    app.state.tsuya = st
    install(app, settings.retry_after_seconds)
    for r in (health.router, assets.router, jobs.router, artifacts.router, preview.router):
        app.include_router(r)
    app.include_router(editor)  # the key editor: GET /ui, /ui/api/
    app.add_middleware(BodyGuard, settings=settings)
    app.add_middleware(RequestContext, metrics=st.metrics)

    def openapi():
        if app.openapi_schema is None:
            from .api.schemas import JobRequest

            schema = get_openapi(title=app.title, version=app.version, routes=app.routes)
            comps = schema.setdefault("components", {}).setdefault("schemas", {})
            comps.setdefault(
                "JobRequest",
                JobRequest.model_json_schema(ref_template="#/components/schemas/{model}"),
            )
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi
    return app


# ================================================================ processes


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

    check_auth(settings)
    settings.storage.mkdir(parents=True, exist_ok=True)
    app = create_app(settings)
    sup = Supervisor(settings, settings.workers, log_args or [])
    sup.start()
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        http=protocol(settings.header_timeout),
        log_config=None,
        log_level="warning",
        access_log=False,
        timeout_keep_alive=max(1, round(settings.idle_timeout)),
        timeout_graceful_shutdown=5,
        limit_concurrency=settings.max_connections,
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

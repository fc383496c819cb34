"""The composition root of the service's app: `create_app` builds the FastAPI app from the
API's routers and the key editor's around the process's services (`jobs.services.Services`:
settings, job table, queue, assets; in the lifespan the GL engine, previews, the editor,
the change feed, the background loop). `api` and `web` do not import each other: both are
mounted here, and both reach the services through typed dependencies (`api.deps`,
`web.deps`). The processes (serve, worker) are `supervisor`'s."""

from __future__ import annotations

import logging
import os
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from starlette.concurrency import run_in_threadpool

from .errors import TsuyaError
from .rendering.engine import Engine
from .rendering.engine import shared as shared_engine
from .rendering.live import LiveRenderer
from .version import __version__

log = logging.getLogger("tsuya.server")


def _open_engine() -> Engine:
    """The process's engine, its context made now (or the reason it cannot be, `error`)."""
    engine = shared_engine()
    try:
        engine.open()
    except TsuyaError:
        pass  # kept in engine.error: /readyz answers 503 with it
    return engine


def create_app(settings, *, previews: bool = True) -> FastAPI:
    """The app. `previews=False`: no GL engine (previews, the editor's frames and /readyz
    answer 503)."""
    from .api import jobs
    from .api.fairness import Admission, TokenLimits
    from .api.handlers import install
    from .api.metrics import Metrics
    from .api.middleware import BodyGuard, RequestContext
    from .jobs import queue as q
    from .jobs.assets import Assets
    from .jobs.feed import Feed
    from .jobs.loop import Loop
    from .jobs.previews import Previews
    from .jobs.services import Services
    from .jobs.store import Store
    from .web.editor import Editor

    store = Store.open(settings)
    sv = Services(settings, store, q.make_queue(settings), Assets(settings, store))

    @asynccontextmanager
    async def lifespan(app):
        if previews:
            sv.engine = await run_in_threadpool(_open_engine)
            if not sv.engine.ready:
                log.error("no GL context: %s; previews and the editor are off", sv.engine.error)
            sv.live = LiveRenderer(sv.engine, max_scenes=8, max_triangles=settings.max_triangles)
        sv.previews = Previews(settings, sv.assets, sv.live)
        sv.editor = Editor(settings, sv.live, store=store, assets=sv.assets)
        sv.feed = Feed(store, lambda job_id: jobs.snapshot(store, job_id))
        sv.feed.start()
        name = f"api:{os.uname().nodename}:{os.getpid()}"
        sv.loop = Loop(settings, store, sv.queue, name).start()
        yield
        sv.loop.close()
        await sv.feed.close()
        await run_in_threadpool(sv.editor.close)
        if sv.live is not None:
            await run_in_threadpool(sv.live.release)
        if sv.engine is not None:
            await run_in_threadpool(sv.engine.close)

    app = _app(lifespan)
    app.state.services = sv
    app.state.metrics = Metrics(sv)
    app.state.limits = TokenLimits(
        {"requests": settings.connections_per_token, "streams": settings.streams_per_token}
    )
    install(app, settings.retry_after_seconds)
    app.add_middleware(BodyGuard, settings=settings)
    app.add_middleware(Admission, settings=settings, limits=app.state.limits)
    app.add_middleware(RequestContext, metrics=app.state.metrics)

    return app


class _Service(FastAPI):
    """The app, serving `openapi_schema` (built once) at /openapi.json."""

    def openapi(self) -> dict[str, Any]:
        if self.openapi_schema is None:
            self.openapi_schema = openapi_schema(self)
        return self.openapi_schema


def _app(lifespan=None) -> FastAPI:
    """The FastAPI app with the API's routers and the editor's mounted."""
    from .api import artifacts, assets, health, jobs, preview
    from .web import router as editor

    app = _Service(
        title="Tsuya",
        version=__version__,
        lifespan=lifespan,
        description="Anime-style painted highlights, rendered headless: assets, jobs, previews. "
        "Frames are numbered as the job's files are, from `outputs.first_frame` (1 by default).",
    )
    for r in (health.router, assets.router, jobs.router, artifacts.router, preview.router):
        app.include_router(r)
    app.include_router(editor)  # the key editor: GET /ui, /ui/api/
    return app


def service_schema() -> dict:
    """The service's OpenAPI document, without starting anything (`tsuya schema`)."""
    return openapi_schema(_app())


def openapi_schema(app: FastAPI) -> dict:
    """The app's OpenAPI document (served at /openapi.json; `tsuya schema` writes it to
    docs/openapi.json)."""
    from .api.schemas import JobRequest

    schema = get_openapi(
        title=app.title, version=app.version, description=app.description, routes=app.routes
    )
    comps = schema.setdefault("components", {}).setdefault("schemas", {})
    comps.setdefault(
        "JobRequest", JobRequest.model_json_schema(ref_template="#/components/schemas/{model}")
    )
    return schema

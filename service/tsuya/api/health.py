"""GET /healthz (the process answers), /readyz (it can do its work: GL context, job table,
queue), /metrics (Prometheus; the metrics token when one is set)."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse, Response
from starlette.concurrency import run_in_threadpool

from ..errors import TsuyaError
from ..jobs import queue as q
from ..version import __version__
from .deps import EngineDep, MetricsDep, QueueDep, SettingsDep, StoreDep, metrics_auth
from .handlers import error_response
from .schemas import Error

router = APIRouter(tags=["health"])


# response_model=None: the return annotations are not response models (FastAPI would take
# them as such), so the OpenAPI document stays as it was
@router.get("/healthz", response_model=None)
def healthz() -> dict[str, object]:
    return {"ok": True, "version": __version__}


@router.get("/readyz", response_model=None, responses={503: {"model": Error}})
async def readyz(
    engine: EngineDep, store: StoreDep, queue: QueueDep, settings: SettingsDep
) -> dict[str, object] | JSONResponse:
    if engine is None or not engine.ready:
        return error_response(503, "renderer", "no GL context on this server")
    try:
        await run_in_threadpool(store.ping)
        await run_in_threadpool(q.ping, queue)
    except TsuyaError as e:
        return error_response(503, e.field, e.reason, {"Retry-After": "5"})
    return {
        "ready": True,
        "renderer": engine.info.get("GL_RENDERER"),
        "fingerprint": engine.fingerprint,
        "database": store.db.kind,
        "queue": "redis" if settings.redis_url else "sqlite",
    }


@router.get("/metrics", response_class=Response, dependencies=[Depends(metrics_auth)])
def metrics(m: MetricsDep) -> Response:
    body, ctype = m.render()
    return Response(body, media_type=ctype)

"""GET /healthz (the process answers), /readyz (it can do its work: GL context, job table,
queue), /metrics (Prometheus; the metrics token when one is set)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from ..errors import TsuyaError
from ..jobs import queue as q
from ..version import __version__
from .deps import metrics_auth, state
from .handlers import error_response
from .schemas import Error

router = APIRouter(tags=["health"])


@router.get("/healthz")
def healthz():
    return {"ok": True, "version": __version__}


@router.get("/readyz", responses={503: {"model": Error}})
async def readyz(request: Request):
    st = state(request)
    gl = st.gl
    if gl is None or not gl.ready:
        return error_response(503, "renderer", (gl.error if gl else None) or "no GL context")
    try:
        await run_in_threadpool(st.store.ping)
        await run_in_threadpool(q.ping, st.queue)
    except TsuyaError as e:
        return error_response(503, e.field, e.reason, {"Retry-After": "5"})
    return {
        "ready": True,
        "renderer": gl.info.get("GL_RENDERER"),
        "fingerprint": gl.fingerprint,
        "database": st.store.db.kind,
        "queue": "redis" if st.settings.redis_url else "sqlite",
    }


@router.get("/metrics", response_class=Response, dependencies=[Depends(metrics_auth)])
def metrics(request: Request):
    body, ctype = state(request).metrics.render()
    return Response(body, media_type=ctype)

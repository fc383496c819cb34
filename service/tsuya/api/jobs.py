"""/v1/jobs: submit (JSON or multipart), list, get, cancel, delete, and progress as
server-sent events (from the process's one change feed; each stream one of the token's
`streams`)."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator, Callable
from typing import Any, Literal

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.types import Receive, Scope, Send

from ..errors import Conflict, NotFound, SpecError, Unsupported
from ..jobs import submit as jobs
from ..jobs.assets import Assets
from ..jobs.store import Store
from ..settings import Settings
from .bodies import parse_json
from .deps import (
    FeedDep,
    JobId,
    LimitsDep,
    Owner,
    ServicesDep,
    SettingsDep,
    StoreDep,
    auth,
)
from .schemas import (
    ERRORS,
    MULTIPART_DOC,
    Job,
    JobChunks,
    JobFrames,
    JobLinks,
    JobList,
    JobRequest,
    JobTimings,
    SubmittedJob,
)

router = APIRouter(prefix="/v1/jobs", tags=["jobs"], dependencies=[Depends(auth)])

KEEPALIVE = 10.0


def view(row: dict[str, Any], running: tuple[int, int] = (0, 0)) -> Job:
    """A job as the API shows it, from its row and its running chunks' (count, frames)."""
    jid = row["id"]
    now = row.get("db_now") or time.time()
    spec = json.loads(row["spec"])
    first = (spec.get("outputs") or {}).get("first_frame", 1)
    live = row["state"] == "running"
    return Job(
        id=jid,
        name=row["name"],
        state=row["state"],
        frames=JobFrames(
            done=row["frames_done"] + (running[1] if live else 0),
            total=row["frames_total"],
            first=first,
        ),
        chunks=JobChunks(
            total=row["chunks_total"],
            done=row["chunks_done"],
            running=running[0] if live else 0,
            size=row["chunk_size"],
            retries=row["retries"],
        ),
        created=row["created"],
        started=row["started"],
        finished=row["finished"],
        timings=JobTimings(
            queued_s=round((row["started"] or row["finished"] or now) - row["created"], 3),
            wall_s=round((row["finished"] or now) - row["created"], 3),
            render_s=round(row["render_s"], 3),
        ),
        error=row["error"],
        links=JobLinks.model_validate(
            {
                "self": f"/v1/jobs/{jid}",
                "events": f"/v1/jobs/{jid}/events",
                "cancel": f"/v1/jobs/{jid}/cancel",
                "frame": f"/v1/jobs/{jid}/frames/{{n}}",
                "artifacts": f"/v1/jobs/{jid}/artifacts",
            }
        ),
    )


def snapshot(store: Store, job_id: str) -> dict[str, Any] | None:
    """The job as its event streams send it (None: it is gone)."""
    row = store.job(job_id)
    if row is None:
        return None
    return view(row, store.running([job_id]).get(job_id, (0, 0))).model_dump(
        mode="json", by_alias=True
    )


def own_job(store: Store, job_id: str, owner: str) -> dict[str, Any]:
    row = store.job(job_id)
    if row is None or row["owner"] != owner:
        raise NotFound("job", f"no job {job_id!r}")
    return row


def _validate(obj: object) -> JobRequest:
    if not isinstance(obj, dict):
        raise SpecError("body", f"must be a JSON object with 'spec', got {type(obj).__name__}")
    try:
        return JobRequest.model_validate(obj)
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(p) for p in err["loc"]) or "body"
        raise SpecError(loc, err["msg"]) from None


async def _multipart(
    request: Request, settings: Settings, assets: Assets, owner: str
) -> tuple[JobRequest, dict[str, Any], dict[str, str]]:
    try:
        form = await request.form(max_files=16, max_fields=16)
    except Exception:  # malformed multipart (the body limit is the middleware's)
        raise SpecError("body", "cannot read the multipart form (malformed)") from None
    raw = form.get("spec")
    if not isinstance(raw, str):
        raise SpecError("spec", "a multipart job needs a 'spec' field holding the job spec as JSON")
    data = parse_json(raw, settings.max_json_depth, "spec")
    if not isinstance(data, dict):
        raise SpecError("spec", f"must be a JSON object, got {type(data).__name__}")
    opts = {}
    for k in ("chunk_size", "animation"):
        v = form.get(k)
        if isinstance(v, str) and v:
            opts[k] = v
    req = _validate({"spec": data, **opts})
    names: dict[str, str] = {}
    for key, v in form.multi_items():
        if isinstance(v, str):
            continue
        row, _ = await run_in_threadpool(assets.ingest, owner, v.file, v.filename, key)
        names[v.filename or key] = row["sha256"]
        names[key] = row["sha256"]
    if "mesh" in names and "mesh" not in data:
        data["mesh"] = {"path": f"sha256:{names['mesh']}"}
    return req, data, names


@router.post(
    "",
    status_code=202,
    response_model=SubmittedJob,
    openapi_extra=MULTIPART_DOC,
    responses=ERRORS,
)
async def submit(
    request: Request,
    owner: Owner,
    services: ServicesDep,
    idempotency_key: str | None = Header(None, max_length=200),
) -> JSONResponse:
    """A job: 202 with its Location. Chunks are dispatched from the job table, so a job
    accepted while the queue is down runs when it is back."""
    s = services
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    names: dict[str, str] = {}
    if ctype == "multipart/form-data":
        req, data, names = await _multipart(request, s.settings, s.assets, owner)
    elif ctype == "application/json":
        req = _validate(parse_json(await request.body(), s.settings.max_json_depth))
        data = req.spec
    else:
        raise Unsupported(
            "Content-Type",
            f"send application/json or multipart/form-data, not {ctype or 'no type'}",
        )
    row, created = await run_in_threadpool(
        jobs.submit,
        s.settings,
        s.store,
        s.assets,
        owner,
        data,
        names=names,
        idem_key=idempotency_key,
        chunk_size=req.chunk_size,
        animation=req.animation,
    )
    if created:
        s.wake()
    body = SubmittedJob(**view(row).model_dump(by_alias=True), replayed=not created)
    return JSONResponse(
        body.model_dump(mode="json", by_alias=True),
        status_code=202,
        headers={"Location": f"/v1/jobs/{row['id']}"},
    )


@router.get("", response_model=JobList, responses=ERRORS)
def list_jobs(
    owner: Owner,
    store: StoreDep,
    state_: Literal["queued", "running", "done", "failed", "cancelled"] | None = Query(
        None, alias="state"
    ),
    limit: int = Query(20, ge=1, le=100),
    cursor: str | None = Query(None, pattern=r"^[0-9]{1,18}$"),
) -> JobList:
    rows, nxt = store.list_jobs(owner, state_, limit, int(cursor) if cursor else None)
    run = store.running([r["id"] for r in rows if r["state"] == "running"])
    return JobList(
        jobs=[view(r, run.get(r["id"], (0, 0))) for r in rows],
        next_cursor=str(nxt) if nxt else None,
    )


@router.get("/{job_id}", response_model=Job, responses=ERRORS)
def get_job(job_id: JobId, owner: Owner, store: StoreDep) -> Job:
    row = own_job(store, job_id, owner)
    return view(row, store.running([job_id]).get(job_id, (0, 0)))


@router.post("/{job_id}/cancel", status_code=202, response_model=Job, responses=ERRORS)
def cancel(job_id: JobId, owner: Owner, store: StoreDep) -> Job:
    """Cooperative: running chunks stop after the frame in flight."""
    own_job(store, job_id, owner)
    if not store.cancel_job(job_id):
        state = own_job(store, job_id, owner)["state"]
        raise Conflict("state", f"job {job_id} is already {state}")
    return view(own_job(store, job_id, owner), store.running([job_id]).get(job_id, (0, 0)))


@router.delete("/{job_id}", status_code=204, responses=ERRORS)
def delete(job_id: JobId, owner: Owner, store: StoreDep, settings: SettingsDep) -> Response:
    """Remove an ended job and its files (409 while it is queued or running: cancel it)."""
    row = own_job(store, job_id, owner)
    if not jobs.delete(settings, store, job_id):
        raise Conflict("state", f"job {job_id} is {row['state']}; cancel it before deleting it")
    return Response(status_code=204)


class _Stream(StreamingResponse):
    """A stream that gives back what it holds however it ends (a client gone before the
    first byte included)."""

    def __init__(self, content: AsyncIterator[str], release: Callable[[], None], **kw: Any) -> None:
        super().__init__(content, **kw)
        self._release = release

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self._release()


@router.get(
    "/{job_id}/events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}}, **ERRORS},
)
async def events(
    job_id: JobId, owner: Owner, store: StoreDep, feed: FeedDep, limits: LimitsDep
) -> StreamingResponse:
    """`progress` events, then one of `done`, `failed`, `cancelled` (or `deleted`). Each
    stream is one of the token's `max_streams_per_token` (429 past it)."""
    await run_in_threadpool(own_job, store, job_id, owner)
    limits.enter(owner, "streams")
    try:
        watch = feed.watch(job_id)
    except BaseException:
        limits.leave(owner, "streams")
        raise

    def release() -> None:
        feed.unwatch(job_id)
        limits.leave(owner, "streams")

    async def stream() -> AsyncIterator[str]:
        last, n = None, 0
        while True:
            ev = watch.event
            if watch.version >= 0:
                body = watch.snapshot
                if body is None:
                    yield "event: deleted\ndata: {}\n\n"
                    return
                key = (body["state"], body["frames"]["done"], body["chunks"]["done"])
                if key != last:
                    last, n = key, n + 1
                    end = body["state"] in ("done", "failed", "cancelled")
                    kind = body["state"] if end else "progress"
                    yield f"id: {n}\nevent: {kind}\ndata: {json.dumps(body)}\n\n"
                    if end:
                        return
            try:
                await asyncio.wait_for(ev.wait(), KEEPALIVE)
            except asyncio.TimeoutError:
                yield ": keep-alive\n\n"

    return _Stream(
        stream(),
        release,
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )

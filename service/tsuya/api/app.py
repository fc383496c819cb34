"""The HTTP service (FastAPI), versioned under /v1. Routes are thin: they parse the
request, call `engine`, and map domain errors to status codes with the message intact:

  SpecError, MeshError, ImageError, IdempotencyMismatch -> 422   TooLarge -> 413
  Unsupported -> 415   NotFound -> 404   Conflict -> 409   QueueFull -> 429 + Retry-After
  RenderError -> 500

Error bodies: {"detail": "FIELD: REASON", "field": FIELD, "reason": REASON}.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
import zipfile
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any, Literal

from fastapi import Depends, FastAPI, Header, Query, Request, UploadFile
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from .. import __version__
from ..errors import ImageError, MeshError, RenderError, SpecError, TsuyaError
from ..settings import Settings
from . import engine
from .deps import auth, bearer
from .engine import Conflict, IdempotencyMismatch, NotFound, QueueFull, TooLarge, Unsupported
from .store import Store

STATUS = [
    (TooLarge, 413),
    (Unsupported, 415),
    (NotFound, 404),
    (Conflict, 409),
    (QueueFull, 429),
    (IdempotencyMismatch, 422),
    (SpecError, 422),
    (MeshError, 422),
    (ImageError, 422),
    (RenderError, 500),
]


class State:
    def __init__(self, settings: Settings):
        self.settings = settings
        self.store = Store(settings.db_path)
        self.queue = engine.make_queue(settings)
        self.previewer: engine.Previewer | None = None
        self.stop = threading.Event()
        self.zip_lock = threading.Lock()
        from .metrics import Metrics

        self.metrics = Metrics(self)


# ---------------------------------------------------------------- models (for OpenAPI)


class JobRequest(BaseModel):
    spec: dict[str, Any] = Field(
        description="the job spec (docs/job.schema.json); paths are asset "
        "references `sha256:HEX` from POST /v1/assets"
    )
    chunk_size: int | None = Field(None, ge=1, le=10_000, description="frames per task")
    animation: Literal["webp", "apng"] | None = Field(
        None, description="also make an animated preview"
    )


class PreviewRequest(BaseModel):
    spec: dict[str, Any] = Field(
        description="a job spec, resolution at most 512x512; outputs are ignored"
    )
    frame: int = Field(0, ge=0, description="index of the sequence's frame to render")
    format: Literal["png", "webp"] = "png"


class Asset(BaseModel):
    sha256: str
    kind: Literal["mesh", "image", "keys"]
    ext: str
    size: int
    filename: str | None
    created: bool = False


class Error(BaseModel):
    detail: str
    field: str | None = None
    reason: str | None = None


ERRORS = {s: {"model": Error} for s in (401, 404, 409, 413, 415, 422, 429)}

MULTIPART_DOC = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/JobRequest"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["spec"],
                    "properties": {
                        "spec": {
                            "type": "string",
                            "description": "the job spec as JSON; paths may name the files below",
                        },
                        "chunk_size": {"type": "integer", "minimum": 1},
                        "animation": {"type": "string", "enum": ["webp", "apng"]},
                        "mesh": {"type": "string", "format": "binary"},
                        "texture": {"type": "string", "format": "binary"},
                        "keys": {"type": "string", "format": "binary"},
                    },
                }
            },
        },
    }
}


# ---------------------------------------------------------------- helpers


def _job_json(st: State, row) -> dict:
    jid = row["id"]
    chunks = st.store.chunks(jid)
    done = st.store.frames_done(jid)
    now = time.time()
    spec = json.loads(row["spec"])
    first = (spec.get("outputs") or {}).get("first_frame", 1)
    t = {
        "queued_s": round((row["started"] or row["finished"] or now) - row["created"], 3),
        "wall_s": round((row["finished"] or now) - row["created"], 3),
        "render_s": round(sum(c["seconds"] or 0 for c in chunks), 3),
    }
    return {
        "id": jid,
        "name": row["name"],
        "state": row["state"],
        "frames": {"done": done, "total": row["frames_total"], "first": first},
        "chunks": {
            "total": len(chunks),
            "done": sum(c["state"] == "done" for c in chunks),
            "running": sum(c["state"] == "running" for c in chunks),
            "size": row["chunk_size"],
            "retries": sum(max(0, c["attempts"] - 1) for c in chunks),
        },
        "created": row["created"],
        "started": row["started"],
        "finished": row["finished"],
        "timings": t,
        "error": row["error"],
        "links": {
            "self": f"/v1/jobs/{jid}",
            "events": f"/v1/jobs/{jid}/events",
            "cancel": f"/v1/jobs/{jid}/cancel",
            "frame": f"/v1/jobs/{jid}/frames/{{n}}",
            "artifacts": f"/v1/jobs/{jid}/artifacts",
        },
    }


def _own_job(st: State, job_id: str, owner: str):
    row = st.store.job(job_id)
    if row is None or row["owner"] != owner:
        raise NotFound("job", f"no job {job_id!r}")
    return row


def _error(status: int, field: str, reason: str, headers=None) -> JSONResponse:
    return JSONResponse(
        {"detail": f"{field}: {reason}" if field else reason, "field": field, "reason": reason},
        status_code=status,
        headers=headers,
    )


def _accepted(st: State, row, created: bool) -> JSONResponse:
    body = _job_json(st, row)
    body["replayed"] = not created
    return JSONResponse(body, status_code=202, headers={"Location": f"/v1/jobs/{row['id']}"})


# ---------------------------------------------------------------- the app


def create_app(settings: Settings, *, previews: bool = True) -> FastAPI:
    st = State(settings)

    @asynccontextmanager
    async def lifespan(app):
        if previews:
            st.previewer = await run_in_threadpool(engine.Previewer, settings, st.store)
        engine.start_reaper(settings, st.queue, st.stop)
        yield
        st.stop.set()
        if st.previewer is not None:
            st.previewer.close()

    app = FastAPI(
        title="Tsuya",
        version=__version__,
        lifespan=lifespan,
        description="Anime-style painted highlights, rendered headless: assets, jobs, previews.",
    )
    app.state.tsuya = st

    @app.exception_handler(TsuyaError)
    async def _domain(request, e: TsuyaError):
        for cls, code in STATUS:
            if isinstance(e, cls):
                headers = (
                    {"Retry-After": str(settings.retry_after_seconds)} if code == 429 else None
                )
                return _error(code, e.field, e.reason, headers)
        return _error(500, e.field, e.reason)

    @app.middleware("http")
    async def _limit_body(request: Request, call_next):
        cl = request.headers.get("content-length")
        limit = settings.max_upload_bytes + 1024 * 1024  # the upload plus multipart framing
        if cl is not None:
            try:
                n = int(cl)
            except ValueError:
                return _error(400, "Content-Length", f"not a number: {cl!r}")
            if n > limit:
                return _error(413, "payload", f"{n} bytes is over the limit of {limit} bytes")
        t0 = time.perf_counter()
        resp = await call_next(request)
        route = request.scope.get("route")
        st.metrics.request(
            request.method,
            getattr(route, "path", "other"),
            resp.status_code,
            time.perf_counter() - t0,
        )
        return resp

    # ------------------------------------------------------------ health
    @app.get("/healthz", tags=["health"])
    def healthz():
        return {"ok": True, "version": __version__}

    @app.get("/readyz", tags=["health"], responses={503: {"model": Error}})
    def readyz():
        pv = st.previewer
        if pv is None or pv.renderer is None:
            return _error(503, "renderer", (pv.error if pv else None) or "no GL context")
        info = pv.renderer.info
        return {
            "ready": True,
            "renderer": info.get("GL_RENDERER"),
            "fingerprint": pv.renderer.fingerprint,
            "queue": "redis" if settings.redis_url else "sqlite",
        }

    @app.get("/metrics", tags=["health"], response_class=Response)
    def metrics():
        body, ctype = st.metrics.render()
        return Response(body, media_type=ctype)

    # ------------------------------------------------------------ assets
    @app.post(
        "/v1/assets",
        tags=["assets"],
        status_code=201,
        response_model=Asset,
        responses={200: {"model": Asset}, **ERRORS},
    )
    def upload_asset(file: UploadFile, owner: str = Depends(auth), _t=Depends(bearer)):
        row, created = engine.ingest_asset(settings, st.store, file.file, file.filename, "file")
        return JSONResponse(
            {**row, "created": created},
            status_code=201 if created else 200,
            headers={"Location": f"/v1/assets/{row['sha256']}"},
        )

    @app.get("/v1/assets/{sha256}", tags=["assets"], response_model=Asset, responses=ERRORS)
    def get_asset(sha256: str, owner: str = Depends(auth), _t=Depends(bearer)):
        m = engine.SHA_RE.match(sha256)
        row = st.store.asset(m.group(1)) if m else None
        if row is None:
            raise NotFound("asset", f"no asset {sha256!r}")
        return {**dict(row), "created": False}

    # ------------------------------------------------------------ jobs
    @app.post(
        "/v1/jobs", tags=["jobs"], status_code=202, openapi_extra=MULTIPART_DOC, responses=ERRORS
    )
    async def submit_job(
        request: Request,
        owner: str = Depends(auth),
        _t=Depends(bearer),
        idempotency_key: str | None = Header(None),
    ):
        ctype = request.headers.get("content-type", "")
        names: dict[str, str] = {}
        if ctype.startswith("multipart/form-data"):
            form = await request.form(max_files=16, max_fields=16)
            raw = form.get("spec")
            if not isinstance(raw, str):
                raise SpecError(
                    "spec", "a multipart job needs a 'spec' field holding the job spec as JSON"
                )
            try:
                data = json.loads(raw)
            except ValueError as e:
                raise SpecError("spec", f"not valid JSON ({e})") from None
            opts = {}
            for k in ("chunk_size", "animation"):
                v = form.get(k)
                if isinstance(v, str) and v:
                    opts[k] = v
            try:
                req = JobRequest(spec=data if isinstance(data, dict) else {"_": data}, **opts)
            except Exception as e:  # pydantic ValidationError
                raise SpecError(next(iter(opts), "spec"), str(e).splitlines()[-1].strip()) from None
            if not isinstance(data, dict):
                raise SpecError("spec", f"must be a JSON object, got {type(data).__name__}")
            for key, v in form.multi_items():
                if isinstance(v, str):
                    continue
                row, _ = await run_in_threadpool(
                    engine.ingest_asset, settings, st.store, v.file, v.filename, key
                )
                names[v.filename or key] = row["sha256"]
                names[key] = row["sha256"]
            if "mesh" in names and "mesh" not in data:
                data["mesh"] = {"path": f"sha256:{names['mesh']}"}
        else:
            body = await request.body()
            if len(body) > settings.max_spec_bytes:
                raise TooLarge(
                    "spec",
                    f"{len(body)} bytes is over the limit of {settings.max_spec_bytes} bytes",
                )
            try:
                obj = json.loads(body)
            except ValueError as e:
                raise SpecError("body", f"not valid JSON ({e})") from None
            if not isinstance(obj, dict):
                raise SpecError(
                    "body", f"must be a JSON object with 'spec', got {type(obj).__name__}"
                )
            try:
                req = JobRequest.model_validate(obj)
            except Exception as e:
                errs = e.errors() if hasattr(e, "errors") else []
                loc = ".".join(str(p) for p in errs[0]["loc"]) if errs else "body"
                raise SpecError(loc, errs[0]["msg"] if errs else str(e)) from None
            data = req.spec
        row, created = await run_in_threadpool(
            engine.submit,
            settings,
            st.store,
            st.queue,
            owner,
            data,
            names=names,
            idem_key=idempotency_key,
            chunk_size=req.chunk_size,
            animation=req.animation,
        )
        return _accepted(st, row, created)

    @app.get("/v1/jobs", tags=["jobs"], responses=ERRORS)
    def list_jobs(
        state: Literal["queued", "running", "done", "failed", "cancelled"] | None = None,
        limit: int = Query(20, ge=1, le=100),
        cursor: str | None = Query(None, pattern=r"^[0-9]{1,18}$"),
        owner: str = Depends(auth),
        _t=Depends(bearer),
    ):
        rows, nxt = st.store.list_jobs(owner, state, limit, int(cursor) if cursor else None)
        return {"jobs": [_job_json(st, r) for r in rows], "next_cursor": str(nxt) if nxt else None}

    @app.get("/v1/jobs/{job_id}", tags=["jobs"], responses=ERRORS)
    def get_job(job_id: str, owner: str = Depends(auth), _t=Depends(bearer)):
        return _job_json(st, _own_job(st, job_id, owner))

    @app.post("/v1/jobs/{job_id}/cancel", tags=["jobs"], status_code=202, responses=ERRORS)
    def cancel_job(job_id: str, owner: str = Depends(auth), _t=Depends(bearer)):
        _own_job(st, job_id, owner)
        if not engine.cancel(st.store, job_id):
            raise Conflict("state", f"job {job_id} is already {st.store.job(job_id)['state']}")
        return JSONResponse(_job_json(st, st.store.job(job_id)), status_code=202)

    @app.get(
        "/v1/jobs/{job_id}/events",
        tags=["jobs"],
        response_class=StreamingResponse,
        responses={200: {"content": {"text/event-stream": {}}}, **ERRORS},
    )
    async def job_events(
        job_id: str, request: Request, owner: str = Depends(auth), _t=Depends(bearer)
    ):
        _own_job(st, job_id, owner)

        async def stream():
            last, n, beat = None, 0, time.monotonic()
            while True:
                body = await run_in_threadpool(lambda: _job_json(st, st.store.job(job_id)))
                key = (body["state"], body["frames"]["done"], body["chunks"]["done"])
                if key != last:
                    last, n = key, n + 1
                    ev = (
                        body["state"]
                        if body["state"] in ("done", "failed", "cancelled")
                        else "progress"
                    )
                    yield f"id: {n}\nevent: {ev}\ndata: {json.dumps(body)}\n\n"
                    if ev != "progress":
                        return
                    beat = time.monotonic()
                elif time.monotonic() - beat > 10:
                    yield ": keep-alive\n\n"
                    beat = time.monotonic()
                if await request.is_disconnected():
                    return
                await asyncio.sleep(0.2)

        return StreamingResponse(
            stream(),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        )

    @app.get(
        "/v1/jobs/{job_id}/frames/{n}",
        tags=["jobs"],
        response_class=FileResponse,
        responses={200: {"content": {"image/png": {}, "image/x-exr": {}}}, **ERRORS},
    )
    def get_frame(
        job_id: str,
        n: int,
        format: Literal["png", "exr"] | None = None,
        owner: str = Depends(auth),
        _t=Depends(bearer),
    ):
        row = _own_job(st, job_id, owner)
        spec = json.loads(row["spec"])
        outs = spec.get("outputs") or {}
        first = outs.get("first_frame", 1)
        name = outs.get("name", "frame")
        if not first <= n < first + row["frames_total"]:
            raise NotFound(
                "frame",
                f"{n} is not a frame of this job ({first}-{first + row['frames_total'] - 1})",
            )
        has_png = outs.get("png", {}) is not None
        fmt = format or ("png" if has_png else "exr")
        p = engine.job_dir(settings, job_id) / "out" / f"{name}.{n:04d}.{fmt}"
        if not p.is_file():
            if (fmt == "png" and not has_png) or (fmt == "exr" and outs.get("exr", {}) is None):
                raise NotFound("format", f"this job writes no {fmt} frames")
            raise Conflict("frame", f"{n} is not rendered yet (job is {row['state']})")
        return FileResponse(
            p, media_type="image/png" if fmt == "png" else "image/x-exr", filename=p.name
        )

    @app.get("/v1/jobs/{job_id}/artifacts", tags=["jobs"], responses=ERRORS)
    def artifacts(job_id: str, owner: str = Depends(auth), _t=Depends(bearer)):
        row = _own_job(st, job_id, owner)
        out = engine.job_dir(settings, job_id) / "out"
        files = (
            sorted(p.name for p in out.glob("*") if p.is_file() and not p.name.startswith("."))
            if out.is_dir()
            else []
        )
        base = f"/v1/jobs/{job_id}/artifacts"
        links = {}
        if row["state"] == "done":
            links = {"manifest": f"{base}/manifest.json", "zip": f"{base}/frames.zip"}
            for f in files:
                if f.startswith("animation."):
                    links["animation"] = f"{base}/{f}"
        return {
            "state": row["state"],
            "files": [f for f in files if f != "manifest.json"],
            "links": links,
        }

    @app.get(
        "/v1/jobs/{job_id}/artifacts/{name}",
        tags=["jobs"],
        response_class=FileResponse,
        responses=ERRORS,
    )
    def artifact(
        job_id: str,
        name: Literal["manifest.json", "frames.zip", "animation.webp", "animation.apng"],
        owner: str = Depends(auth),
        _t=Depends(bearer),
    ):
        row = _own_job(st, job_id, owner)
        if row["state"] != "done":
            raise Conflict(
                "state", f"job {job_id} is {row['state']}; artifacts come when it is done"
            )
        folder = engine.job_dir(settings, job_id)
        if name == "frames.zip":
            p = folder / "frames.zip"
            with st.zip_lock:
                if not p.is_file():
                    _make_zip(folder / "out", p)
            return FileResponse(p, media_type="application/zip", filename=f"{row['name']}.zip")
        p = folder / "out" / name
        if not p.is_file():
            raise NotFound("artifact", f"this job has no {name}")
        media = {
            "manifest.json": "application/json",
            "animation.webp": "image/webp",
            "animation.apng": "image/apng",
        }[name]
        return FileResponse(p, media_type=media)

    # ------------------------------------------------------------ previews
    @app.post(
        "/v1/preview",
        tags=["preview"],
        response_class=Response,
        responses={
            200: {"content": {"image/png": {}, "image/webp": {}}},
            304: {"description": "not modified"},
            **ERRORS,
        },
    )
    def preview(
        req: PreviewRequest, request: Request, owner: str = Depends(auth), _t=Depends(bearer)
    ):
        pv = st.previewer
        if pv is None:
            raise Conflict("renderer", "previews are off in this process")
        t0 = time.perf_counter()
        spec = engine.canonical_spec(req.spec)
        spec["outputs"] = {"name": "preview", "exr": None, "png": {"bits": 8}}
        etag_key = pv.key(spec, req.frame, req.format)
        inm = request.headers.get("if-none-match")
        if inm and etag_key in inm and pv.cached(etag_key, req.format):
            st.metrics.preview(time.perf_counter() - t0, "304")
            return Response(status_code=304, headers={"ETag": f'"{etag_key}"'})
        data, key, hit = pv.render(req.spec, req.frame, req.format)
        st.metrics.preview(time.perf_counter() - t0, "hit" if hit else "miss")
        return Response(
            data,
            media_type=f"image/{req.format}",
            headers={
                "ETag": f'"{key}"',
                "Cache-Control": "private, max-age=0, must-revalidate",
                "X-Tsuya-Cache": "hit" if hit else "miss",
            },
        )

    from ..web import router as web_router  # the key editor: GET /ui, /ui/api/ (issue 6)

    app.include_router(web_router)
    return app


def _make_zip(out: Path, dst: Path) -> None:
    import os
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=".frames.", suffix=".zip.tmp", dir=dst.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as z:
            for p in sorted(out.iterdir()):
                if p.is_file() and not p.name.startswith("."):
                    z.write(p, p.name)
        os.replace(tmp, dst)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)

"""Every error the service answers, in the one shape {"detail": "FIELD: REASON", "field",
"reason"}: domain errors (`tsuya.errors`, each with its status), request validation (422,
the first error's location as the field), Starlette's own (404 for an unknown path, 405).
Anything unexpected is `middleware.RequestContext`'s (500); the connection's own errors
(a malformed request, too many connections) are `http`'s, in the same shape."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException

from ..errors import TsuyaError

log = logging.getLogger("tsuya.api")


def error_response(
    status: int, field: str | None, reason: str, headers: Mapping[str, str] | None = None
) -> JSONResponse:
    return JSONResponse(
        {"detail": f"{field}: {reason}" if field else reason, "field": field, "reason": reason},
        status_code=status,
        headers=headers,
    )


def _loc(loc: Sequence[int | str]) -> str:
    parts = [p for p in loc if p not in ("body", "query", "path", "header", "cookie")] or list(loc)
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "body"


def install(app: FastAPI, retry_after: int) -> None:
    @app.exception_handler(TsuyaError)
    async def _domain(request: Request, e: TsuyaError) -> JSONResponse:
        headers = dict(getattr(e, "headers", None) or {})
        if e.status in (429, 503):
            headers["Retry-After"] = str(retry_after)
        if e.status >= 500 and e.status != 503:
            log.error("%s %s: %s", request.method, request.url.path, e)
        return error_response(e.status, e.field, e.reason, headers or None)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, e: RequestValidationError) -> JSONResponse:
        errs = e.errors()
        if not errs:
            return error_response(422, "body", "invalid request")
        first = errs[0]
        msg = str(first.get("msg", "invalid"))
        if first.get("type") == "json_invalid":
            msg = f"not valid JSON ({first.get('ctx', {}).get('error', 'decode error')})"
        return error_response(422, _loc(first.get("loc", ())), msg)

    @app.exception_handler(HTTPException)
    async def _http(request: Request, e: HTTPException) -> JSONResponse:
        field = {404: "path", 405: "method", 413: "body"}.get(e.status_code, "request")
        reason = {
            404: f"no such resource: {request.url.path[:200]!r}",
            405: f"{request.method} is not allowed here",
            413: "the body is over the limit",
        }.get(e.status_code, str(e.detail))
        return error_response(e.status_code, field, reason, getattr(e, "headers", None))

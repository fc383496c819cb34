"""ASGI middleware of the whole app (API and editor alike).

`RequestContext`: a request id per request (a client's `X-Request-ID` if it is sane, else a
new one), set in `logs.request_id` for every log line of the request and sent back; one
access-log line per request; the request metrics; and the last word on anything
unexpected: logged with its traceback, answered 500 in the one error shape with
`Connection: close` and nothing of the server in it (Starlette's own handler would answer
and then re-raise, and uvicorn would drop the keep-alive connection without a word).

`BodyGuard`: limits that hold however the body comes (Content-Length or chunked):
- GET, HEAD, OPTIONS and DELETE take no body: one declared or sent gets 413 at once;
- a body needs Content-Type application/json or multipart/form-data (else 415);
- bytes are counted as they arrive: past the limit (`max_spec_bytes` for JSON,
  `max_upload_bytes` plus framing for multipart) the request gets 413 and nothing more is
  read; a declared Content-Length over it gets 413 before any is read;
- the whole body must arrive within `body_timeout` seconds (else 408): a client sending a
  byte a second is dropped;
- a JSON body is read whole (it is small), checked (`bodies.parse_json`: valid, not too
  deep, no control characters; else 422) and handed on;
- a route that answers before it has read the whole body (a 401 on an upload) answers with
  `Connection: close`, so the rest is not read (uvicorn would drain it, unbounded).
The error responses close the connection.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
import uuid
from typing import TYPE_CHECKING

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ..errors import SpecError, Timeout, TooLarge, TsuyaError, Unsupported
from ..logs import request_id
from .bodies import parse_json
from .handlers import error_response

if TYPE_CHECKING:  # annotations only: no imports at run time
    from ..settings import Settings
    from .metrics import Metrics

access = logging.getLogger("tsuya.access")
log = logging.getLogger("tsuya.api")
RID = re.compile(r"^[A-Za-z0-9._:-]{1,64}$")
FRAMING = 1024 * 1024  # multipart boundaries and part headers
NO_BODY = ("GET", "HEAD", "OPTIONS", "DELETE")


class RequestContext:
    def __init__(self, app: ASGIApp, metrics: Metrics | None = None) -> None:
        self.app, self.metrics = app, metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        given = _header(scope, b"x-request-id")
        rid = given if given and RID.match(given) else uuid.uuid4().hex[:16]
        token = request_id.set(rid)
        status: list[int | None] = [None]

        async def send_with_id(msg: Message) -> None:
            if msg["type"] == "http.response.start":
                status[0] = msg["status"]
                msg["headers"] = [*msg.get("headers", []), (b"x-request-id", rid.encode())]
            await send(msg)

        t0 = time.perf_counter()
        try:
            await self.app(scope, receive, send_with_id)
        except Exception:
            log.exception("%s %s", scope["method"], scope["path"][:200])
            if status[0] is None:
                status[0] = 500
                r = error_response(
                    500,
                    "server",
                    f"internal error; the operator can find it by the request id {rid}",
                    {"Connection": "close"},
                )
                await r(scope, receive, send_with_id)
        finally:
            dt = time.perf_counter() - t0
            route = scope.get("route")
            code = status[0] or 499  # the client went away before an answer
            access.info(
                "%s %s %d %.1f ms",
                scope["method"],
                scope["path"][:200],
                code,
                dt * 1e3,
                extra={"status": code, "ms": round(dt * 1e3, 2)},
            )
            if self.metrics is not None:
                self.metrics.request(scope["method"], getattr(route, "path", "other"), code, dt)
            request_id.reset(token)


def _header(scope: Scope, name: bytes) -> str | None:
    for k, v in scope.get("headers", ()):
        if k == name:
            value: str = v.decode("latin-1")
            return value
    return None


class _Abort(Exception):
    def __init__(self, error: TsuyaError) -> None:
        self.error = error


class BodyGuard:
    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app, self.s = app, settings

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        try:
            if scope["method"] in NO_BODY:
                clen = _header(scope, b"content-length")
                chunked = "chunked" in (_header(scope, b"transfer-encoding") or "").lower()
                if chunked or (clen is not None and clen.strip() not in ("", "0")):
                    raise _Abort(TooLarge("body", f"a {scope['method']} request takes no body"))
                return await self.app(scope, receive, send)
            await self._guard(scope, receive, send)
        except _Abort as a:
            await _respond(send, a.error)

    async def _guard(self, scope: Scope, receive: Receive, send: Send) -> None:
        s = self.s
        clen = _header(scope, b"content-length")
        chunked = "chunked" in (_header(scope, b"transfer-encoding") or "").lower()
        if clen is not None:
            if not clen.strip().isdigit():
                raise _Abort(SpecError("Content-Length", "not a number"))
            n = int(clen)
        else:
            n = None
        if not chunked and not n:
            return await self.app(scope, receive, send)  # no body
        ctype = (_header(scope, b"content-type") or "").split(";")[0].strip().lower()
        if ctype == "multipart/form-data":
            limit, kind = s.max_upload_bytes + FRAMING, "multipart"
        elif ctype == "application/json" or ctype.endswith("+json"):
            limit, kind = s.max_spec_bytes, "json"
        else:
            raise _Abort(
                Unsupported(
                    "Content-Type",
                    f"send application/json or multipart/form-data, not {ctype or 'no type'}",
                )
            )
        if n is not None and n > limit:
            raise _Abort(TooLarge("body", f"{n} bytes is over the limit of {limit} bytes"))
        deadline = asyncio.get_running_loop().time() + s.body_timeout
        got, whole = [0], [False]
        failed: list[TsuyaError] = []

        async def receive_limited() -> Message:
            left = deadline - asyncio.get_running_loop().time()
            try:
                msg = await asyncio.wait_for(receive(), timeout=max(0.001, left))
            except asyncio.TimeoutError:
                failed.append(
                    Timeout(
                        "body",
                        f"not received within {s.body_timeout:g} s; the connection is closed",
                    )
                )
                raise _Abort(failed[-1]) from None
            if msg["type"] == "http.request":
                got[0] += len(msg.get("body", b""))
                whole[0] = not msg.get("more_body")
                if got[0] > limit:
                    failed.append(TooLarge("body", f"over the limit of {limit} bytes"))
                    raise _Abort(failed[-1])
            return msg

        if kind == "json":
            chunks = []
            while True:
                msg = await receive_limited()
                if msg["type"] != "http.request":
                    return  # the client went away
                chunks.append(msg.get("body", b""))
                if not msg.get("more_body"):
                    break
            body = b"".join(chunks)
            try:
                parse_json(body, s.max_json_depth)
            except SpecError as e:
                raise _Abort(e) from None
            sent = [False]

            async def replay() -> Message:
                if not sent[0]:
                    sent[0] = True
                    return {"type": "http.request", "body": body, "more_body": False}
                return await receive()

            return await self.app(scope, replay, send)

        started = [False]

        async def send_unless_failed(msg: Message) -> None:
            if failed:
                return
            if msg["type"] == "http.response.start":
                started[0] = True
                if not whole[0]:  # answered before the body was read: close, do not drain it
                    msg = {**msg, "headers": [*msg.get("headers", []), (b"connection", b"close")]}
            await send(msg)

        try:
            await self.app(scope, receive_limited, send_unless_failed)
        except Exception:
            if not failed:
                raise
        if failed and not started[0]:
            raise _Abort(failed[0])


async def _respond(send: Send, e: TsuyaError) -> None:
    r = error_response(e.status, e.field, e.reason, {"Connection": "close"})
    await send({"type": "http.response.start", "status": r.status_code, "headers": r.raw_headers})
    await send({"type": "http.response.body", "body": r.body})

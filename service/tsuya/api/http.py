"""The HTTP server's connection-level limits, on uvicorn's h11 protocol: the request line and
headers must arrive within `header_timeout` seconds of the connection opening (or of the
previous response), else the connection is closed; an idle keep-alive connection is closed
after `idle_timeout`; past `max_connections` open connections (or requests in flight) a
request gets 503 with Retry-After. What the protocol answers itself (a malformed request:
400; too many connections: 503) is in the one error shape, with `Connection: close`, like
every other error. (The body limits and timeout are `middleware.BodyGuard`'s.)"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import h11
from starlette.types import ASGIApp, Receive, Scope, Send
from uvicorn.protocols.http.h11_impl import H11Protocol

from .handlers import error_response

log = logging.getLogger("tsuya.http")


def _over(limit: int, retry_after: int) -> ASGIApp:
    async def over(scope: Scope, receive: Receive, send: Send) -> None:
        r = error_response(
            503,
            "server",
            "too many connections; retry later",
            {"Retry-After": str(retry_after), "Connection": "close"},
        )
        await r(scope, receive, send)

    return over


def protocol(
    header_timeout: float, max_connections: int | None = None, retry_after: int = 10
) -> type[H11Protocol]:
    class Protocol(H11Protocol):
        _hdr: asyncio.TimerHandle | None = None

        def __init__(self, *args: Any, **kw: Any) -> None:
            super().__init__(*args, **kw)
            # uvicorn's own bound answers in plain text: this one answers in the one shape
            self.limit_concurrency = None
            if max_connections:
                inner, over = self.app, _over(max_connections, retry_after)

                async def admit(scope: Scope, receive: Receive, send: Send) -> None:
                    busy = (
                        len(self.connections) > max_connections or len(self.tasks) > max_connections
                    )
                    await (over if busy else inner)(scope, receive, send)

                self.app = admit

        def send_400_response(self, msg: str) -> None:
            r = error_response(
                400, "request", "not a valid HTTP/1.1 request", {"Connection": "close"}
            )
            event = h11.Response(status_code=400, headers=r.raw_headers)
            try:
                for ev in (event, h11.Data(data=bytes(r.body)), h11.EndOfMessage()):
                    self.transport.write(self.conn.send(ev))
            except h11.LocalProtocolError:  # a response was under way already
                pass
            self.transport.close()

        def _arm(self) -> None:
            self._disarm()
            self._hdr = self.loop.call_later(header_timeout, self._headers_late)

        def _disarm(self) -> None:
            if self._hdr is not None:
                self._hdr.cancel()
                self._hdr = None

        def _headers_late(self) -> None:
            self._hdr = None
            if not self.transport.is_closing() and self.conn.their_state is h11.IDLE:
                log.info(
                    "closing a connection that sent no complete headers in %g s", header_timeout
                )
                self.transport.close()

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._arm()

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            if self.conn.their_state is not h11.IDLE:
                self._disarm()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing() and self.conn.their_state is h11.IDLE:
                self._arm()

    return Protocol

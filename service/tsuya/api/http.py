"""The HTTP server's connection-level limits, on uvicorn's h11 protocol: the request line and
headers must arrive within `header_timeout` seconds of the connection opening (or of the
previous response), else the connection is closed; an idle keep-alive connection is closed
after `idle_timeout`; past `max_connections` open connections a request gets 503. (The body
timeout is `middleware.BodyGuard`'s.)"""

from __future__ import annotations

import logging

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

log = logging.getLogger("tsuya.http")


def protocol(header_timeout: float):
    class Protocol(H11Protocol):
        _hdr = None

        def _arm(self):
            self._disarm()
            self._hdr = self.loop.call_later(header_timeout, self._headers_late)

        def _disarm(self):
            if self._hdr is not None:
                self._hdr.cancel()
                self._hdr = None

        def _headers_late(self):
            self._hdr = None
            if not self.transport.is_closing() and self.conn.their_state is h11.IDLE:
                log.info(
                    "closing a connection that sent no complete headers in %g s", header_timeout
                )
                self.transport.close()

        def connection_made(self, transport):
            super().connection_made(transport)
            self._arm()

        def connection_lost(self, exc):
            self._disarm()
            super().connection_lost(exc)

        def data_received(self, data):
            super().data_received(data)
            if self.conn.their_state is not h11.IDLE:
                self._disarm()

        def on_response_complete(self):
            super().on_response_complete()
            if not self.transport.is_closing() and self.conn.their_state is h11.IDLE:
                self._arm()

    return Protocol

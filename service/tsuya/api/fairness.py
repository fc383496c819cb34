"""Fair shares: what one token may hold at once, so that one tenant cannot starve another.

- requests in flight (each holds a connection): `connections_per_token`, counted by the
  `Admission` middleware for every request, the editor's included;
- server-sent event streams open: `streams_per_token`, taken by GET /v1/jobs/{id}/events
  for as long as the stream lasts.

Past either, 429 with Retry-After in the one error shape, before anything is read. Both
bounds are below the server's own `max_connections` (answered by `http`, 503), so a full
share of one token leaves room for the others. The token is the bearer credential's owner
id (`public` when auth is off; requests without a known token share one `anonymous`
share, and get their 401 within it)."""

from __future__ import annotations

import threading

from starlette.types import ASGIApp, Receive, Scope, Send

from ..errors import QueueFull, Unauthorized
from ..jobs.owners import owner_for
from ..settings import Settings
from .handlers import error_response

ANONYMOUS = "anonymous"
KINDS = {
    "requests": "requests in flight",
    "streams": "event streams open",
}


class TokenLimits:
    """Counters of what each owner holds, against their bounds."""

    def __init__(self, bounds: dict[str, int]) -> None:
        self.bounds = bounds
        self._held: dict[tuple[str, str], int] = {}
        self._lock = threading.Lock()

    def enter(self, owner: str, kind: str) -> None:
        """Take one `kind` for `owner`; QueueFull (429) at the bound."""
        with self._lock:
            n = self._held.get((owner, kind), 0)
            if n >= self.bounds[kind]:
                raise QueueFull(
                    kind,
                    f"this token has {n} {KINDS[kind]}, as many as it may; "
                    "finish or close some and retry",
                )
            self._held[(owner, kind)] = n + 1

    def leave(self, owner: str, kind: str) -> None:
        with self._lock:
            n = self._held.get((owner, kind), 0) - 1
            if n > 0:
                self._held[(owner, kind)] = n
            else:
                self._held.pop((owner, kind), None)

    def held(self, owner: str, kind: str) -> int:
        return self._held.get((owner, kind), 0)


def request_owner(settings: Settings, scope: Scope) -> str:
    auth = None
    for k, v in scope.get("headers", ()):
        if k == b"authorization":
            auth = v.decode("latin-1")
            break
    try:
        return owner_for(settings.tokens, auth)
    except Unauthorized:
        return ANONYMOUS


class Admission:
    """ASGI middleware: one of the token's `requests` for each request, or 429."""

    def __init__(self, app: ASGIApp, settings: Settings, limits: TokenLimits) -> None:
        self.app, self.settings, self.limits = app, settings, limits

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        owner = request_owner(self.settings, scope)
        try:
            self.limits.enter(owner, "requests")
        except QueueFull as e:
            r = error_response(
                e.status, e.field, e.reason, {"Retry-After": str(self.settings.retry_after_seconds)}
            )
            return await r(scope, receive, send)
        try:
            await self.app(scope, receive, send)
        finally:
            self.limits.leave(owner, "requests")

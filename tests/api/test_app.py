"""The app's last word, without a server: an exception no layer expected is answered 500 in
the one error shape, with `Connection: close` and nothing of the server in it, and goes no
further (Starlette's own handler answered and re-raised, and uvicorn then dropped the
keep-alive connection without a word)."""

from __future__ import annotations

import asyncio
import json
import logging

from tsuya.server import create_app
from tsuya.settings import Settings


def _call(app, path: str) -> list[dict]:
    msgs: list[dict] = []
    scope = {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": "GET",
        "scheme": "http",
        "path": path,
        "raw_path": path.encode(),
        "root_path": "",
        "query_string": b"",
        "headers": [(b"host", b"t")],
        "server": ("t", 80),
        "client": ("c", 1),
    }

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(m):
        msgs.append(m)

    asyncio.run(app(scope, receive, send))  # raises if the exception gets past the app
    return msgs


def test_an_unexpected_error_is_500_in_the_one_shape_and_closes(tmp_path, caplog):
    app = create_app(Settings(storage=tmp_path / "st"), previews=False)

    @app.get("/boom")
    def boom():
        raise KeyError(f"secret {tmp_path}")

    with caplog.at_level(logging.ERROR, logger="tsuya.api"):
        msgs = _call(app, "/boom")
    start, body = msgs[0], json.loads(msgs[1]["body"])
    assert start["status"] == 500
    headers = dict(start["headers"])
    assert headers[b"connection"] == b"close" and b"x-request-id" in headers
    assert set(body) == {"detail", "field", "reason"} and body["field"] == "server"
    assert "secret" not in msgs[1]["body"].decode() and "KeyError" not in body["reason"]
    assert headers[b"x-request-id"].decode() in body["reason"]  # what the operator greps for
    assert any("secret" in r.exc_text for r in caplog.records if r.exc_text)  # logged in full


def test_fair_shares_default_below_the_bound_and_fail_fast(tmp_path):
    import pydantic
    import pytest

    s = Settings(storage=tmp_path, max_connections=20)
    assert (s.connections_per_token, s.streams_per_token) == (5, 2)
    assert Settings(storage=tmp_path).connections_per_token == 250
    with pytest.raises(pydantic.ValidationError, match="max_connections_per_token"):
        Settings(storage=tmp_path, max_connections=20, max_connections_per_token=30)
    with pytest.raises(pydantic.ValidationError, match="max_streams_per_token"):
        Settings(storage=tmp_path, max_connections_per_token=4, max_streams_per_token=5)

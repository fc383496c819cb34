"""FastAPI dependencies: the app's state, bearer-token auth, and the few checks a route
declares rather than codes (a JSON body, an id of the right shape)."""

from __future__ import annotations

import hashlib
import hmac
from typing import Annotated

from fastapi import Depends, Path, Request
from fastapi.security import HTTPBearer

from ..errors import Unauthorized, Unsupported

bearer = HTTPBearer(auto_error=False, description="required once the service has tokens configured")

JOB_ID = r"^[0-9a-f]{32}$"
SHA = r"^(sha256:)?[0-9a-f]{64}$"


def state(request: Request):
    return request.app.state.tsuya


def owner_of(token: str) -> str:
    """An owner id: a digest of the token (tokens are never stored)."""
    return "t:" + hashlib.sha256(token.encode()).hexdigest()[:24]


def _token(request: Request) -> str | None:
    h = request.headers.get("authorization", "")
    scheme, _, cred = h.partition(" ")
    if scheme.lower() != "bearer" or not cred.strip():
        return None
    return cred.strip()


def authenticate(request: Request) -> str:
    """The caller's owner id ('public' when no tokens are configured); Unauthorized else."""
    tokens = request.app.state.tsuya.settings.tokens
    if not tokens:
        return "public"
    cred = _token(request)
    if cred is None:
        e = Unauthorized("Authorization", "a bearer token is required")
        e.headers = {"WWW-Authenticate": "Bearer"}
        raise e
    if not any(hmac.compare_digest(cred.encode(), t.encode()) for t in tokens):
        e = Unauthorized("Authorization", "unknown token")
        e.headers = {"WWW-Authenticate": 'Bearer error="invalid_token"'}
        raise e
    return owner_of(cred)


def auth(request: Request, _doc=Depends(bearer)) -> str:
    """Routers declare this once; routes read the result with `Owner`."""
    request.state.owner = authenticate(request)
    return request.state.owner


def _owner(request: Request) -> str:
    return request.state.owner


Owner = Annotated[str, Depends(_owner)]
JobId = Annotated[str, Path(pattern=JOB_ID, description="a job id (32 hex digits)")]
Sha = Annotated[str, Path(pattern=SHA, description="sha256:HEX or HEX")]


def metrics_auth(request: Request) -> None:
    """GET /metrics: the metrics token when one is set."""
    want = request.app.state.tsuya.settings.metrics_token
    if want is None:
        return
    cred = _token(request)
    if cred is None or not hmac.compare_digest(cred.encode(), want.encode()):
        e = Unauthorized("Authorization", "the metrics token is required")
        e.headers = {"WWW-Authenticate": "Bearer"}
        raise e


def json_body(request: Request) -> None:
    """A route that takes only JSON: 415 for any other body."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype != "application/json":
        raise Unsupported(
            "Content-Type", f"send the body as application/json, not {ctype or 'no type'}"
        )


def multipart_body(request: Request) -> None:
    """A route that takes only files: 415 for any other body."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype != "multipart/form-data":
        raise Unsupported(
            "Content-Type", f"send the file as multipart/form-data, not {ctype or 'no type'}"
        )

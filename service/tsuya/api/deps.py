"""FastAPI dependencies: the app's state and bearer-token auth."""

from __future__ import annotations

import hashlib
import hmac

from fastapi import HTTPException, Request
from fastapi.security import HTTPBearer

bearer = HTTPBearer(auto_error=False, description="required once the service has tokens configured")


def state(request: Request):
    return request.app.state.tsuya


def owner_of(token: str) -> str:
    """A job's owner: a digest of the token that made it (tokens are never stored)."""
    return "t:" + hashlib.sha256(token.encode()).hexdigest()[:24]


def auth(request: Request) -> str:
    """The caller's owner id; 'public' when no tokens are configured."""
    tokens = request.app.state.tsuya.settings.tokens
    if not tokens:
        return "public"
    h = request.headers.get("authorization", "")
    scheme, _, cred = h.partition(" ")
    if scheme.lower() != "bearer" or not cred.strip():
        raise HTTPException(
            401, "Authorization: a bearer token is required", headers={"WWW-Authenticate": "Bearer"}
        )
    cred = cred.strip()
    if not any(hmac.compare_digest(cred.encode(), t.encode()) for t in tokens):
        raise HTTPException(
            401,
            "Authorization: unknown token",
            headers={"WWW-Authenticate": 'Bearer error="invalid_token"'},
        )
    return owner_of(cred)

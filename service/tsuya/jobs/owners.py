"""Who is asking: a bearer token becomes an owner id, the key every job, asset, preview and
editor scene is filed under (tokens themselves are never stored). No HTTP here: the API's
and the editor's dependencies call `owner_for` with the request's Authorization header."""

from __future__ import annotations

import hashlib
import hmac

from ..errors import Unauthorized

PUBLIC = "public"  # the one owner when no tokens are configured


def owner_of(token: str) -> str:
    """An owner id: a digest of the token."""
    return "t:" + hashlib.sha256(token.encode()).hexdigest()[:24]


def bearer(authorization: str | None) -> str | None:
    """The credential of an `Authorization: Bearer X` header, or None."""
    scheme, _, cred = (authorization or "").partition(" ")
    if scheme.lower() != "bearer" or not cred.strip():
        return None
    return cred.strip()


def owner_for(tokens: list[str], authorization: str | None) -> str:
    """The caller's owner id (`PUBLIC` when no tokens are configured); Unauthorized (with
    its WWW-Authenticate header) for no token or an unknown one."""
    if not tokens:
        return PUBLIC
    cred = bearer(authorization)
    if cred is None:
        raise Unauthorized("Authorization", "a bearer token is required")
    if not any(hmac.compare_digest(cred.encode(), t.encode()) for t in tokens):
        raise Unauthorized("Authorization", "unknown token", 'Bearer error="invalid_token"')
    return owner_of(cred)

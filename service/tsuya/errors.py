"""Domain errors. Each carries the field it concerns and a reason a user can act on.

The CLI prints them as one line and exits nonzero (`exit_code`); the service answers
them with `status` and the body {"detail": "FIELD: REASON", "field", "reason"}, the
message intact. That is the one mapping: nothing below the API layer raises HTTP errors.
"""

from __future__ import annotations


class TsuyaError(Exception):
    """Base class: `field` names the input at fault (dotted path), `reason` says why."""

    exit_code = 1
    status = 500

    def __init__(self, field: str, reason: str):
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}" if field else reason)


class SpecError(TsuyaError):
    """The job spec or key file is invalid (bad value, bad path, bad combination)."""

    exit_code = 2
    status = 422


class MeshError(TsuyaError):
    """A mesh file cannot be used (unreadable, no triangles, non-finite positions...)."""

    exit_code = 2
    status = 422


class ImageError(TsuyaError):
    """An image file cannot be used (unreadable, too large, non-finite values...)."""

    exit_code = 2
    status = 422


class RenderError(TsuyaError):
    """The GL core failed (no context, shader compile error, GL error)."""

    exit_code = 3


class MissingDependency(TsuyaError):
    """A command needs an optional package that is not installed (its extra names it)."""

    exit_code = 3

    def __init__(self, command: str, module: str, extra: str):
        super().__init__(command, f"needs {module}: pip install 'tsuya[{extra}]'")
        self.module, self.extra = module, extra
        Exception.__init__(self, f"{command} {self.reason}")


# ---------------------------------------------------------------- the service's own


class IdempotencyMismatch(SpecError):
    """An Idempotency-Key reused with another request body."""


class Unauthorized(TsuyaError):
    """No bearer token, or one the service does not know (HTTP 401); `challenge` is the
    response's WWW-Authenticate header."""

    exit_code = 2
    status = 401

    def __init__(self, field: str, reason: str, challenge: str = "Bearer"):
        super().__init__(field, reason)
        self.headers = {"WWW-Authenticate": challenge}


class NotFound(TsuyaError):
    """No such job, frame or asset, or not this token's (HTTP 404)."""

    exit_code = 2
    status = 404


class Conflict(TsuyaError):
    """The request does not fit the current state (HTTP 409): a job not done yet, an asset
    a live job uses."""

    exit_code = 2
    status = 409


class Timeout(TsuyaError):
    """The client did not send its request in time (HTTP 408)."""

    exit_code = 3
    status = 408


class TooLarge(TsuyaError):
    """A payload over a size limit (HTTP 413)."""

    exit_code = 2
    status = 413


class Unsupported(TsuyaError):
    """A file or body of a format the service does not take (HTTP 415)."""

    exit_code = 2
    status = 415


class QueueFull(TsuyaError):
    """Too many active jobs, or a token's quota used up (HTTP 429 with Retry-After)."""

    exit_code = 3
    status = 429


class Unavailable(TsuyaError):
    """A backing service (the job table's database, the queue, the GL context) cannot be
    reached right now (HTTP 503 with Retry-After)."""

    exit_code = 3
    status = 503

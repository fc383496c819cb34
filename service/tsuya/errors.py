"""Domain errors. Each carries the field it concerns and a reason a user can act on.

The CLI prints them as one line and exits nonzero; the service maps them to 4xx/5xx
with the message intact. Nothing below the API layer raises HTTP errors.
"""

from __future__ import annotations


class TsuyaError(Exception):
    """Base class: `field` names the input at fault (dotted path), `reason` says why."""

    exit_code = 1

    def __init__(self, field: str, reason: str):
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}" if field else reason)


class SpecError(TsuyaError):
    """The job spec or key file is invalid (bad value, bad path, bad combination)."""

    exit_code = 2


class MeshError(TsuyaError):
    """A mesh file cannot be used (unreadable, no triangles, non-finite positions...)."""

    exit_code = 2


class ImageError(TsuyaError):
    """An image file cannot be used (unreadable, too large, non-finite values...)."""

    exit_code = 2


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

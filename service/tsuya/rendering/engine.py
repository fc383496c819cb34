"""The process's GL engine: one warm context with its compiled programs, and calls run on it.

`shared()` is the engine of the process: the batch (`rendering.batch`), previews and the key
editor (`rendering.live`), the Python API, workers, the bench and the tests all draw on it,
so a process holds one context however many of them draw. This module is the one place
in the package that creates a GL context (`gl.context.create_context`).

Threads take turns. A context is current on one thread at a time (EGL refuses to make it
current on a second thread while the first holds it), so every use of the context runs
inside a turn: `with engine.current():` or `engine.call(fn, *args)`. The outermost turn on
a thread takes a re-entrant lock and makes the context current there; when it ends, the
context is released (current nowhere) and the lock let go, so the next thread can make it
current. Turns nested on one thread cost nothing; a turn's make-current and release cost
about 2 µs (Mesa, EGL). A dedicated GL thread would serialise the calls as well, but every
call would run away from its caller: a batch's progress and cancel callbacks, its Ctrl-C
and its tracebacks stay on the caller's thread this way, and the batch holds one turn for
the whole job (no per-frame hand-over). The batch's writer threads touch no GL and run
beside the turn as before.

A context that cannot be made is remembered (`error`): later turns fail with the same
reason at once (RenderError "renderer"), rather than trying every backend again.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import moderngl

from ..errors import RenderError, TsuyaError
from ..gl.context import (
    create_context,
    fingerprint,
    make_current,
    release_current,
    renderer_info,
)
from ..gl.programs import Programs

T = TypeVar("T")


class Engine:
    """One GL context and its program cache, made on first use (or by `open`).

    ctx and programs: None until opened; info: `gl.context.renderer_info`; fingerprint:
    the renderer's key for goldens and manifests; ready: the context exists; error: why
    it could not be made (None: it was not tried, or it worked)."""

    def __init__(self, backend: str | None = None) -> None:
        self.backend = backend  # None: TSUYA_GL_BACKEND, else auto
        self.ctx: moderngl.Context | None = None
        self.programs: Programs | None = None
        self.info: dict[str, Any] = {}
        self.fingerprint = ""
        self.error: str | None = None
        self._lock = threading.RLock()
        self._depth = 0  # nested turns of the thread holding the lock

    @property
    def ready(self) -> bool:
        return self.ctx is not None

    def open(self) -> Engine:
        """Make the context now, if it is not made yet; returns the engine. Raises
        RenderError (and keeps the reason in `error`) where no context can be made."""
        with self._lock:
            if self.ctx is not None:
                return self
            if self.error is not None:
                raise RenderError("renderer", f"no GL context: {self.error}")
            try:
                ctx = create_context(self.backend)
            except TsuyaError as e:
                self.error = str(e)
                raise
            self.ctx, self.programs = ctx, Programs(ctx)
            self.info = renderer_info(ctx)
            self.fingerprint = fingerprint(self.info)
            if self._depth == 0:
                release_current(ctx)  # made current here; a turn makes it current
        return self

    @contextmanager
    def current(self) -> Iterator[moderngl.Context]:
        """A turn: the context, current on this thread until the block ends."""
        with self._lock:
            self.open()
            ctx = self.ctx
            assert ctx is not None
            if self._depth == 0:
                make_current(ctx)
            self._depth += 1
            try:
                yield ctx
            finally:
                self._depth -= 1
                if self._depth == 0:
                    release_current(ctx)

    def call(self, fn: Callable[..., T], *args: Any) -> T:
        """`fn(*args)` in a turn (see the module docstring); its result."""
        with self.current():
            return fn(*args)

    def close(self) -> None:
        """Release the programs and the context (not inside a turn). A later turn makes a
        new context."""
        with self._lock:
            if self.ctx is None:
                return
            if self._depth:
                raise RenderError("renderer", "the engine cannot close inside a turn")
            ctx, programs = self.ctx, self.programs
            self.ctx = self.programs = None
            make_current(ctx)
            try:
                if programs is not None:
                    programs.release()
            finally:
                ctx.release()


_shared: Engine | None = None
_shared_lock = threading.Lock()


def shared() -> Engine:
    """The process's engine (its context is made on first use)."""
    global _shared
    with _shared_lock:
        if _shared is None:
            _shared = Engine()
        return _shared

"""The GL engine (rendering.engine): one context per process, made in one place; calls
from several threads take turns on it; a context that cannot be made is remembered.

These tests take their own turns (they do not use the `engine` fixture, whose turn would
hold the context for the whole test and keep other threads waiting)."""

from __future__ import annotations

import ast
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from tests.test_layers import MODULES
from tsuya.errors import RenderError
from tsuya.rendering import engine as engine_mod
from tsuya.rendering.engine import Engine, shared


def _fill(ctx, k: int) -> bytes:
    """A 2x2 texture of value k made and read back on the context current here (moderngl
    fails where none is)."""
    tex = ctx.texture((2, 2), 4, np.full((2, 2, 4), k, np.uint8).tobytes())
    try:
        return tex.read()
    finally:
        tex.release()


def test_one_process_one_engine():
    e = shared()
    assert shared() is e
    e.open()
    assert e.ready and e.error is None and e.fingerprint and e.info["GL_RENDERER"]


def test_calls_from_several_threads_take_turns():
    e = shared()
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda k: e.call(lambda: _fill(e.ctx, k)), range(24)))
    assert got == [bytes([k]) * 16 for k in range(24)]


def test_a_turn_holds_the_context_until_it_ends():
    e = shared()
    order, asked = [], threading.Event()

    def other():
        asked.set()
        with e.current() as ctx:
            order.append("other")
            order.append(_fill(ctx, 7) == bytes([7]) * 16)

    with e.current() as ctx:
        th = threading.Thread(target=other)
        th.start()
        asked.wait(5)
        time.sleep(0.2)  # time for the other thread to get in, were it let in
        order.append("this turn ends")
        assert _fill(ctx, 3) == bytes([3]) * 16
    th.join(10)
    assert order == ["this turn ends", "other", True]


def test_nested_turns_keep_the_context_current():
    e = shared()
    with e.current() as ctx:
        with e.current():
            pass
        assert _fill(ctx, 5) == bytes([5]) * 16  # the inner turn did not let it go


def test_a_context_that_cannot_be_made_is_remembered(monkeypatch):
    tries = []

    def fail(backend=None):
        tries.append(backend)
        raise RenderError("gl.backend", "no OpenGL 4.5 core context could be created")

    monkeypatch.setattr(engine_mod, "create_context", fail)
    e = Engine("egl")
    with pytest.raises(RenderError, match=r"no OpenGL 4\.5"):
        e.open()
    assert not e.ready and "no OpenGL 4.5" in e.error
    with pytest.raises(RenderError) as again:
        e.call(lambda: None)
    assert again.value.field == "renderer" and "no GL context: gl.backend" in again.value.reason
    assert tries == ["egl"]  # not tried again


def test_close_releases_and_a_later_turn_reopens():
    e = Engine()
    e.open()
    first = e.ctx
    e.close()
    assert not e.ready and e.programs is None
    assert e.call(lambda: _fill(e.ctx, 9)) == bytes([9]) * 16
    assert e.ready and e.ctx is not first
    e.close()


def test_one_place_in_the_package_creates_contexts():
    """`gl.context.create_context` is called by the engine alone; moderngl's own makers by
    `gl.context` alone."""
    calls: dict[str, set[str]] = {}
    makers = ("create_context", "create_standalone_context", "init_context")
    for mod, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call):
                f = node.func
                name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)
                if name in makers:
                    calls.setdefault(name, set()).add(mod)
    assert calls["create_context"] == {"tsuya.rendering.engine"}
    assert calls["create_standalone_context"] | calls["init_context"] == {"tsuya.gl.context"}

"""Tests for tsuya.gl.context: EGL and OSMesa contexts, info, seamless cube maps, errors."""

from __future__ import annotations

import ctypes
import ctypes.util

import numpy as np
import pytest

from tsuya.errors import RenderError
from tsuya.gl import context as glctx
from tsuya.gl.context import (
    GL_TEXTURE_CUBE_MAP_SEAMLESS,
    check_gl_error,
    create_context,
    fingerprint,
    gl_is_enabled,
    renderer_info,
)

INFO_KEYS = {"backend", "GL_RENDERER", "GL_VENDOR", "GL_VERSION", "glsl", "mesa", "moderngl"}


def _have_osmesa() -> bool:
    for name in ("libOSMesa.so.8", ctypes.util.find_library("OSMesa")):
        if not name:
            continue
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


needs_osmesa = pytest.mark.skipif(
    not _have_osmesa(), reason="libOSMesa (libOSMesa.so.8) is not installed"
)


@pytest.fixture
def egl_ctx():
    ctx = create_context("egl")
    yield ctx
    ctx.release()


@pytest.fixture
def osmesa_ctx():
    if not _have_osmesa():
        pytest.skip("libOSMesa (libOSMesa.so.8) is not installed")
    ctx = create_context("osmesa")
    yield ctx
    ctx.release()


def _clear_and_read(ctx, colour):
    tex = ctx.texture((4, 4), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[tex])
    fbo.use()
    fbo.clear(*colour)
    data = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32).reshape(4, 4, 4)
    fbo.release()
    tex.release()
    return data


def test_egl_context_info(egl_ctx):
    info = renderer_info(egl_ctx)
    assert set(info) == INFO_KEYS
    assert info["backend"] == "egl"
    assert egl_ctx.extra["backend"] == "egl"
    assert egl_ctx.version_code >= 450
    assert info["GL_VERSION"].startswith("4.")
    assert "Core Profile" in info["GL_VERSION"]
    assert info["glsl"] is not None and float(info["glsl"].split()[0]) >= 4.5
    fp = fingerprint(info)
    assert fp.startswith(info["GL_RENDERER"])
    if info["mesa"] is not None:
        assert fp == f"{info['GL_RENDERER']} | Mesa {info['mesa']}"
        assert info["mesa"] in info["GL_VERSION"]


def test_egl_clear_readback_exact(egl_ctx):
    colour = (0.25, 0.5, 0.125, 0.75)
    data = _clear_and_read(egl_ctx, colour)
    np.testing.assert_array_equal(data, np.broadcast_to(np.array(colour, np.float32), (4, 4, 4)))
    check_gl_error(egl_ctx, "test.egl")


@needs_osmesa
def test_osmesa_context_renders_clear_colour(osmesa_ctx):
    info = renderer_info(osmesa_ctx)
    assert set(info) == INFO_KEYS
    assert info["backend"] == "osmesa"
    assert osmesa_ctx.extra["backend"] == "osmesa"
    assert osmesa_ctx.version_code >= 450
    assert "Core Profile" in info["GL_VERSION"]
    colour = (0.25, 0.5, 0.125, 0.75)
    data = _clear_and_read(osmesa_ctx, colour)
    np.testing.assert_array_equal(data, np.broadcast_to(np.array(colour, np.float32), (4, 4, 4)))
    check_gl_error(osmesa_ctx, "test.osmesa")


@needs_osmesa
def test_egl_and_osmesa_fingerprints_match():
    a = create_context("egl")
    info_a = renderer_info(a)
    a.release()
    b = create_context("osmesa")
    info_b = renderer_info(b)
    b.release()
    assert fingerprint(info_a) == fingerprint(info_b)


def test_bad_backend_name():
    with pytest.raises(RenderError) as exc:
        create_context("vulkan")
    assert exc.value.field == "gl.backend"
    assert "vulkan" in exc.value.reason


def test_bad_backend_from_environment(monkeypatch):
    monkeypatch.setenv("TSUYA_GL_BACKEND", "nope")
    with pytest.raises(RenderError) as exc:
        create_context()
    assert exc.value.field == "gl.backend"
    assert "nope" in exc.value.reason


def test_environment_selects_backend(monkeypatch):
    monkeypatch.setenv("TSUYA_GL_BACKEND", "egl")
    ctx = create_context()
    try:
        assert ctx.extra["backend"] == "egl"
    finally:
        ctx.release()


def test_all_backends_failing_lists_each(monkeypatch):
    def broken(reason):
        def create():
            raise RuntimeError(reason)

        return create

    monkeypatch.setattr(
        glctx, "_CREATORS", {"egl": broken("no EGL display"), "osmesa": broken("no\nosmesa lib")}
    )
    with pytest.raises(RenderError) as exc:
        create_context("auto")
    assert exc.value.field == "gl.backend"
    lines = exc.value.reason.splitlines()
    assert "  egl: no EGL display" in lines
    assert "  osmesa: no osmesa lib" in lines
    assert "Traceback" not in str(exc.value)


def _gl_disable(ctx, cap):
    fn = ctx._tsuya_procs.get("glDisable")
    assert fn != 0
    ctypes.CFUNCTYPE(None, ctypes.c_uint)(fn)(cap)


@pytest.mark.parametrize("backend", ["egl", pytest.param("osmesa", marks=needs_osmesa)])
def test_seamless_cube_map_enabled(backend):
    ctx = create_context(backend)
    try:
        assert gl_is_enabled(ctx, GL_TEXTURE_CUBE_MAP_SEAMLESS) is True
        # the query path is real: disabling shows up, and the enabling path restores it
        _gl_disable(ctx, GL_TEXTURE_CUBE_MAP_SEAMLESS)
        assert gl_is_enabled(ctx, GL_TEXTURE_CUBE_MAP_SEAMLESS) is False
        glctx._ensure_seamless(ctx)
        assert gl_is_enabled(ctx, GL_TEXTURE_CUBE_MAP_SEAMLESS) is True
    finally:
        ctx.release()


def test_check_gl_error_raises_with_name(egl_ctx):
    check_gl_error(egl_ctx, "test.clean")  # no error pending
    fn = egl_ctx._tsuya_procs.get("glEnable")
    ctypes.CFUNCTYPE(None, ctypes.c_uint)(fn)(0xFFFF)  # invalid capability
    with pytest.raises(RenderError) as exc:
        check_gl_error(egl_ctx, "test.where")
    assert exc.value.field == "test.where"
    assert exc.value.reason == "GL_INVALID_ENUM"
    check_gl_error(egl_ctx, "test.after")  # the flag was consumed


def test_fingerprint_without_mesa():
    info = {
        "GL_RENDERER": "GeForce  RTX",
        "GL_VENDOR": "NVIDIA",
        "GL_VERSION": "4.6.0 NVIDIA 550.1",
        "mesa": None,
    }
    assert fingerprint(info) == "GeForce RTX | NVIDIA 4.6.0 NVIDIA 550.1"


@needs_osmesa
def test_make_current_switches_between_backends():
    a = create_context("egl")
    b = create_context("osmesa")
    try:
        glctx.make_current(a)
        assert np.array_equal(
            _clear_and_read(a, (0.5, 0.25, 1.0, 1.0))[0, 0], [0.5, 0.25, 1.0, 1.0]
        )
        glctx.make_current(b)
        assert np.array_equal(
            _clear_and_read(b, (0.125, 0.5, 0.0, 1.0))[0, 0], [0.125, 0.5, 0.0, 1.0]
        )
        assert renderer_info(b)["backend"] == "osmesa"
    finally:
        glctx.make_current(b)
        b.release()
        glctx.make_current(a)
        a.release()

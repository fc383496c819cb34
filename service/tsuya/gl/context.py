"""Headless OpenGL 4.5 core contexts for moderngl: EGL or OSMesa.

Backends
--------
* ``egl``: ``moderngl.create_standalone_context(backend="egl", require=450)``
  (glcontext's EGL backend; on this machine Mesa llvmpipe through libglvnd).
* ``osmesa``: glcontext 3.1 has no OSMesa backend, so the context is made here
  with ctypes on ``libOSMesa.so.8``. Mesa 22.3's gallium OSMesa implements
  ``OSMesaCreateContextAttribs`` and gives a real **4.5 core profile** context
  when asked for ``OSMESA_PROFILE=OSMESA_CORE_PROFILE`` with major 4 / minor 5
  (checked: GL_VERSION "4.5 (Core Profile) Mesa 22.3.6", renderer llvmpipe).
  ``OSMesaCreateContextExt`` (a compatibility context) is only the fallback for
  libraries that lack the Attribs entry point; the 4.5 check still applies.
  OSMesa needs a colour buffer to make a context current: we give it a 1x1 RGBA
  buffer (everything is rendered into FBOs). moderngl is handed a loader object
  over ``OSMesaGetProcAddress`` through ``moderngl.init_context(loader=...)``;
  moderngl 5.13 calls ``loader.load_opengl_function(name) -> int`` for every
  entry point, ``loader.release()`` from ``Context.release()`` and
  ``loader.__enter__/__exit__`` from ``with ctx:`` (see make_current below).
* ``auto`` (default): EGL, then OSMesa.

The backend is chosen by the argument, else the ``TSUYA_GL_BACKEND`` environment
variable, else ``auto``. The chosen name is stored in ``ctx.extra["backend"]``.

Seamless cube maps
------------------
moderngl 5.13 already enables ``GL_TEXTURE_CUBE_MAP_SEAMLESS`` when it sets up a
context (its C ``create_context`` calls ``glEnable(GL_TEXTURE_CUBE_MAP_SEAMLESS)``
next to the primitive-restart setup; the GL default is disabled, and
``glIsEnabled(0x884F)`` right after ``create_standalone_context`` returns 1 on
both backends here). We do not rely on that implementation detail: after
creation we query ``glIsEnabled`` through the same proc-address path the
context uses (``eglGetProcAddress`` for EGL, ``OSMesaGetProcAddress`` for
OSMesa) and call ``glEnable`` if it is off, then check again.

Current context
---------------
A new context is current on the calling thread, and GL calls (moderngl's and
the ctypes helpers here) go to whatever context is current. Beware: glcontext's
EGL ``__exit__`` makes EGL_NO_CONTEXT current, so after ``with ctx: ...`` an EGL
context is *not* current any more (moderngl calls then fail, e.g. "cannot create
texture"). To switch back to a context after creating another, call
``make_current(ctx)`` (no ``with``). An EGL context current on one thread cannot be made
current on another (eglMakeCurrent fails, silently here) until the first thread lets it
go: ``release_current(ctx)``. ``tsuya.rendering.engine`` is the one caller of
``create_context`` in the package and takes care of both.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import re

import moderngl

from tsuya.errors import RenderError

__all__ = [
    "BACKENDS",
    "GL_TEXTURE_CUBE_MAP_SEAMLESS",
    "check_gl_error",
    "create_context",
    "fingerprint",
    "finisher",
    "gl_is_enabled",
    "make_current",
    "release_current",
    "renderer_info",
]

GL_TEXTURE_CUBE_MAP_SEAMLESS = 0x884F
GL_SHADING_LANGUAGE_VERSION = 0x8B8C
GL_CONTEXT_CORE_PROFILE_BIT = 0x1

BACKENDS = ("egl", "osmesa")
_REQUIRE = 450

# OSMesa constants (GL/osmesa.h)
_OSMESA_RGBA = 0x1908  # == GL_RGBA
_GL_UNSIGNED_BYTE = 0x1401
_OSMESA_FORMAT = 0x22
_OSMESA_DEPTH_BITS = 0x30
_OSMESA_STENCIL_BITS = 0x31
_OSMESA_ACCUM_BITS = 0x32
_OSMESA_PROFILE = 0x33
_OSMESA_CORE_PROFILE = 0x34
_OSMESA_CONTEXT_MAJOR_VERSION = 0x36
_OSMESA_CONTEXT_MINOR_VERSION = 0x37

_GL_IS_ENABLED = ctypes.CFUNCTYPE(ctypes.c_ubyte, ctypes.c_uint)
_GL_ENABLE = ctypes.CFUNCTYPE(None, ctypes.c_uint)
_GL_GET_STRING = ctypes.CFUNCTYPE(ctypes.c_char_p, ctypes.c_uint)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text


# --------------------------------------------------------------------------- EGL


class _EGLProcs:
    """Resolves GL entry points through libEGL's eglGetProcAddress."""

    def __init__(self) -> None:
        name = ctypes.util.find_library("EGL") or "libEGL.so.1"
        self.lib = ctypes.CDLL(name)
        self.lib.eglGetProcAddress.restype = ctypes.c_void_p
        self.lib.eglGetProcAddress.argtypes = [ctypes.c_char_p]

    def get(self, name: str) -> int:
        return self.lib.eglGetProcAddress(name.encode("ascii")) or 0


def _create_egl() -> tuple[moderngl.Context, object]:
    ctx = moderngl.create_standalone_context(backend="egl", require=_REQUIRE)  # type: ignore[arg-type]  # the stub types backend as a settings dict
    return ctx, _EGLProcs()


# ------------------------------------------------------------------------ OSMesa


def _load_osmesa() -> ctypes.CDLL:
    candidates: list[str | None] = []
    env = os.environ.get("TSUYA_OSMESA_LIBRARY")
    if env:
        candidates.append(env)
    candidates += ["libOSMesa.so.8", ctypes.util.find_library("OSMesa"), "libOSMesa.so"]
    errors = []
    for cand in candidates:
        if not cand:
            continue
        try:
            return ctypes.CDLL(cand)
        except OSError as exc:
            errors.append(_one_line(exc))
    raise RuntimeError("libOSMesa not found (" + "; ".join(errors) + ")")


class _OSMesaLoader:
    """An OSMesa 4.5 core context plus the loader protocol moderngl expects.

    Holds the library handle, the context handle and the (1x1) colour buffer for
    the context's whole life; moderngl keeps a reference to this object.
    """

    def __init__(self) -> None:
        lib = _load_osmesa()
        self.lib = lib
        lib.OSMesaGetProcAddress.restype = ctypes.c_void_p
        lib.OSMesaGetProcAddress.argtypes = [ctypes.c_char_p]
        lib.OSMesaMakeCurrent.restype = ctypes.c_ubyte
        lib.OSMesaMakeCurrent.argtypes = [
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_uint,
            ctypes.c_int,
            ctypes.c_int,
        ]
        lib.OSMesaDestroyContext.restype = None
        lib.OSMesaDestroyContext.argtypes = [ctypes.c_void_p]

        handle = None
        how = ""
        if hasattr(lib, "OSMesaCreateContextAttribs"):
            lib.OSMesaCreateContextAttribs.restype = ctypes.c_void_p
            lib.OSMesaCreateContextAttribs.argtypes = [
                ctypes.POINTER(ctypes.c_int),
                ctypes.c_void_p,
            ]
            attribs = (ctypes.c_int * 15)(
                _OSMESA_FORMAT,
                _OSMESA_RGBA,
                _OSMESA_DEPTH_BITS,
                24,
                _OSMESA_STENCIL_BITS,
                8,
                _OSMESA_ACCUM_BITS,
                0,
                _OSMESA_PROFILE,
                _OSMESA_CORE_PROFILE,
                _OSMESA_CONTEXT_MAJOR_VERSION,
                4,
                _OSMESA_CONTEXT_MINOR_VERSION,
                5,
                0,
            )
            handle = lib.OSMesaCreateContextAttribs(attribs, None)
            how = "OSMesaCreateContextAttribs(4.5 core)"
        if not handle and hasattr(lib, "OSMesaCreateContextExt"):
            lib.OSMesaCreateContextExt.restype = ctypes.c_void_p
            lib.OSMesaCreateContextExt.argtypes = [
                ctypes.c_uint,
                ctypes.c_int,
                ctypes.c_int,
                ctypes.c_int,
                ctypes.c_void_p,
            ]
            handle = lib.OSMesaCreateContextExt(_OSMESA_RGBA, 24, 8, 0, None)
            how = "OSMesaCreateContextExt"
        if not handle:
            raise RuntimeError("OSMesa could not create a 4.5 core context")
        self.handle = handle
        self.how = how
        self.width = self.height = 1
        self.buffer = (ctypes.c_ubyte * (4 * self.width * self.height))()
        self.released = False
        self.make_current()

    def make_current(self) -> None:
        ok = self.lib.OSMesaMakeCurrent(
            self.handle,
            ctypes.cast(self.buffer, ctypes.c_void_p),
            _GL_UNSIGNED_BYTE,
            self.width,
            self.height,
        )
        if not ok:
            raise RuntimeError("OSMesaMakeCurrent failed")

    # --- the loader protocol used by moderngl.init_context ---
    def load_opengl_function(self, name: str) -> int:
        return self.lib.OSMesaGetProcAddress(name.encode("ascii")) or 0

    def get(self, name: str) -> int:
        return self.load_opengl_function(name)

    def release(self) -> None:
        if not self.released:
            self.released = True
            self.lib.OSMesaDestroyContext(self.handle)

    def __enter__(self):
        self.make_current()
        return self

    def __exit__(self, *args) -> None:
        return None


def _create_osmesa() -> tuple[moderngl.Context, object]:
    loader = _OSMesaLoader()
    try:
        moderngl.init_context(loader=loader)  # returns None in 5.13; sets the default
        ctx = moderngl.get_context()
        if ctx.version_code < _REQUIRE:
            got = ctx.version_code
            ctx.release()
            raise RuntimeError(f"{loader.how} gave OpenGL {got // 100}.{got % 100 // 10}, need 4.5")
    except Exception:
        loader.release()
        raise
    return ctx, loader


_CREATORS = {"egl": _create_egl, "osmesa": _create_osmesa}


# ----------------------------------------------------------------------- public


def _procs(ctx: moderngl.Context):
    procs = getattr(ctx, "_tsuya_procs", None)
    if procs is None:
        raise RenderError("gl.context", "context was not made by tsuya.gl.context.create_context")
    return procs


def make_current(ctx: moderngl.Context) -> None:
    """Make `ctx` current on this thread and leave it current (no `with`)."""
    ctx.mglo.__enter__()


def release_current(ctx: moderngl.Context) -> None:
    """Make `ctx` current on no thread (call it on the thread where it is current), so
    that another thread may make it current: EGL refuses a context current elsewhere.
    OSMesa has no such rule, and its loader's exit does nothing."""
    ctx.mglo.__exit__(None, None, None)


def gl_is_enabled(ctx: moderngl.Context, cap: int) -> bool:
    """glIsEnabled(cap) through the backend's own proc-address path (`ctx` must be current)."""
    fn = _procs(ctx).get("glIsEnabled")
    if not fn:
        raise RenderError("gl.context", "glIsEnabled is not available")
    return bool(_GL_IS_ENABLED(fn)(cap))


_GL_FINISH = ctypes.CFUNCTYPE(None)


def finisher(ctx: moderngl.Context):
    """A glFinish that releases the GIL while it waits (a ctypes call does; moderngl's
    `ctx.finish()` holds it), so the writer thread encodes while the rasteriser works."""
    fn = _procs(ctx).get("glFinish")
    if not fn:
        return ctx.finish
    return _GL_FINISH(fn)


def _ensure_seamless(ctx: moderngl.Context) -> None:
    if gl_is_enabled(ctx, GL_TEXTURE_CUBE_MAP_SEAMLESS):
        return  # moderngl enabled it already (the case with moderngl 5.13)
    fn = _procs(ctx).get("glEnable")
    if not fn:
        raise RenderError("gl.context", "glEnable is not available")
    _GL_ENABLE(fn)(GL_TEXTURE_CUBE_MAP_SEAMLESS)
    if not gl_is_enabled(ctx, GL_TEXTURE_CUBE_MAP_SEAMLESS):
        raise RenderError("gl.context", "could not enable GL_TEXTURE_CUBE_MAP_SEAMLESS")


def create_context(backend: str | None = None) -> moderngl.Context:
    """Create a headless OpenGL 4.5 core moderngl context.

    `backend`: "egl", "osmesa" or "auto" (EGL then OSMesa); None reads
    TSUYA_GL_BACKEND (default "auto"). Raises RenderError("gl.backend", ...)
    for an unknown name, or listing every backend tried and why it failed.
    The context has seamless cube map filtering enabled and
    ``ctx.extra == {"backend": name}``.
    """
    if backend is None:
        backend = os.environ.get("TSUYA_GL_BACKEND", "") or "auto"
    name = str(backend).strip().lower()
    if name == "auto":
        order = list(BACKENDS)
    elif name in BACKENDS:
        order = [name]
    else:
        raise RenderError(
            "gl.backend", f"unknown backend {backend!r}; use one of 'egl', 'osmesa', 'auto'"
        )

    failures = []
    for candidate in order:
        try:
            ctx, procs = _CREATORS[candidate]()
        except Exception as exc:  # any failure of one backend: try the next
            failures.append(f"{candidate}: {_one_line(exc)}")
            continue
        try:
            profile = ctx.info.get("GL_CONTEXT_PROFILE_MASK", GL_CONTEXT_CORE_PROFILE_BIT)
            if not (int(profile) & GL_CONTEXT_CORE_PROFILE_BIT):
                raise RuntimeError("context is not a core profile")
            ctx._tsuya_procs = procs  # type: ignore[attr-defined]  # keeps the ctypes objects alive with the context
            ctx.extra = {"backend": candidate}
            _ensure_seamless(ctx)
        except Exception as exc:
            try:
                ctx.release()
            except Exception:
                pass
            failures.append(f"{candidate}: {_one_line(exc)}")
            continue
        return ctx

    raise RenderError(
        "gl.backend",
        "no OpenGL 4.5 core context could be created; tried:\n  " + "\n  ".join(failures),
    )


_MESA_RE = re.compile(r"Mesa\s+(\d+\.\d+(?:\.\d+)?(?:-[0-9A-Za-z.]+)?)")


def renderer_info(ctx: moderngl.Context) -> dict:
    """Describe the GL implementation behind `ctx`.

    Keys: backend, GL_RENDERER, GL_VENDOR, GL_VERSION, glsl (or None), mesa
    (Mesa version from GL_VERSION, or None), moderngl (package version).
    """
    info = ctx.info
    version = str(info.get("GL_VERSION", ""))
    glsl = info.get("GL_SHADING_LANGUAGE_VERSION")
    if glsl is None:
        procs = getattr(ctx, "_tsuya_procs", None)
        fn = procs.get("glGetString") if procs is not None else 0
        if fn:
            raw = _GL_GET_STRING(fn)(GL_SHADING_LANGUAGE_VERSION)
            glsl = raw.decode("utf-8", "replace") if raw else None
    match = _MESA_RE.search(version)
    extra = ctx.extra if isinstance(ctx.extra, dict) else {}
    return {
        "backend": extra.get("backend"),
        "GL_RENDERER": str(info.get("GL_RENDERER", "")),
        "GL_VENDOR": str(info.get("GL_VENDOR", "")),
        "GL_VERSION": version,
        "glsl": glsl,
        "mesa": match.group(1) if match else None,
        "moderngl": moderngl.__version__,  # type: ignore[attr-defined]  # not in moderngl's stub
    }


def fingerprint(info: dict) -> str:
    """Short stable key for golden images, e.g. "llvmpipe (LLVM 15.0.6, 256 bits) | Mesa 22.3.6".

    Independent of the backend (EGL and OSMesa on the same Mesa render alike).
    """
    renderer = " ".join(str(info.get("GL_RENDERER", "")).split()) or "unknown renderer"
    mesa = info.get("mesa")
    if mesa:
        return f"{renderer} | Mesa {mesa}"
    vendor = " ".join(str(info.get("GL_VENDOR", "")).split())
    version = " ".join(str(info.get("GL_VERSION", "")).split())
    return f"{renderer} | {vendor} {version}".strip()


def check_gl_error(ctx: moderngl.Context, where: str) -> None:
    """Raise RenderError(where, "GL_...") if the GL error flag of `ctx` is set."""
    errors = []
    for _ in range(8):  # glGetError returns one flag per call; drain a few
        err = ctx.error
        if err == "GL_NO_ERROR":
            break
        errors.append(err)
    if errors:
        raise RenderError(where, ", ".join(dict.fromkeys(errors)))

"""Shader sources from the `shaders/` folder: `#include`, defines, one cache per context.

`#version 450 core` goes first, then the defines, then the file with its includes
resolved (recursively, with a cycle guard). `#line` directives number each file so a
compile error names the file and line it came from.
"""

from __future__ import annotations

import importlib.resources
import re
from functools import cache

import moderngl

from ..constants import SHADER_DEFINES
from ..errors import RenderError

VERSION = "#version 450 core"
_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$', re.M)
_ERR_LINE = re.compile(r"(\d+):(\d+)\((\d+)\)")


@cache
def read_shader(name: str) -> str:
    """Text of one file of the shaders folder."""
    try:
        return importlib.resources.files("tsuya.shaders").joinpath(name).read_text()
    except FileNotFoundError:
        raise RenderError("shaders", f"no shader file {name!r}") from None


def preprocess(name: str, defines: dict[str, object] | None = None) -> tuple[str, list[str]]:
    """Full source of shader `name` and the list of files, indexed by #line source number."""
    files: list[str] = []

    def expand(fname: str, stack: tuple[str, ...]) -> str:
        if fname in stack:
            raise RenderError("shaders", "include cycle: " + " -> ".join(stack + (fname,)))
        files.append(fname)
        idx = len(files) - 1
        out = [f"#line 1 {idx}"]
        for lineno, line in enumerate(read_shader(fname).splitlines(), start=1):
            m = _INCLUDE.match(line)
            if m:
                out.append(expand(m.group(1), stack + (fname,)))
                out.append(f"#line {lineno + 1} {idx}")
            else:
                out.append(line)
        return "\n".join(out)

    head = [VERSION] + [
        f"#define {k} {'' if v is True else _glsl(v)}".rstrip()
        for k, v in {**SHADER_DEFINES, **(defines or {})}.items()
        if v is not False and v is not None
    ]
    return "\n".join(head) + "\n" + expand(name, ()), files


def _glsl(v) -> str:
    """A define's value as GLSL: floats always with a point or exponent (1e-06, 65504.0)."""
    return repr(float(v)) if isinstance(v, float) else str(v)


def _named(message: str, files: list[str]) -> str:
    """Rewrite Mesa's `0:12(3)` error positions as `file.glsl:12`."""

    def sub(m):
        i = int(m.group(1))
        return f"{files[i]}:{m.group(2)}" if i < len(files) else m.group(0)

    return _ERR_LINE.sub(sub, message)


class Programs:
    """Compiled programs of one context, cached by (vertex, fragment, defines)."""

    def __init__(self, ctx: moderngl.Context):
        self.ctx = ctx
        self._cache: dict[tuple, moderngl.Program] = {}

    def get(
        self, vert: str, frag: str, defines: dict[str, object] | None = None
    ) -> moderngl.Program:
        """The program for these files and defines, compiled on first use."""
        key = (vert, frag, tuple(sorted((defines or {}).items(), key=lambda kv: kv[0])))
        prog = self._cache.get(key)
        if prog is None:
            vs, vfiles = preprocess(vert, defines)
            fs, ffiles = preprocess(frag, defines)
            try:
                prog = self.ctx.program(vertex_shader=vs, fragment_shader=fs)
            except moderngl.Error as e:
                raise RenderError(
                    "shaders",
                    f"{vert} + {frag} failed to compile: "
                    + _named(str(e), ffiles if "fragment" in str(e).lower() else vfiles),
                ) from None
            self._cache[key] = prog
        return prog

    def release(self) -> None:
        for p in self._cache.values():
            p.release()
        self._cache.clear()

"""The shader preprocessor (gl/programs.py): `#version` first, then the defines, then the
file with its includes resolved (a cycle is an error naming it); `#line` numbers each
file, so a compile error names the file and line it came from."""

from __future__ import annotations

import re

import pytest

from tsuya.constants import SHADER_DEFINES
from tsuya.errors import RenderError
from tsuya.gl import programs
from tsuya.gl.programs import VERSION, Programs, preprocess, read_shader

FILES = {
    "main.frag": '#include "a.glsl"\nout vec4 o;\nvoid main() { o = vec4(A); }\n',
    "a.glsl": '#include "b.glsl"\nconst float A = B;\n',
    "b.glsl": "const float B = 0.5;\n",
    "loop.frag": '#include "x.glsl"\n',
    "x.glsl": '#include "y.glsl"\n',
    "y.glsl": '#include "x.glsl"\n',
    "plain.vert": "void main() { gl_Position = vec4(0.0); }\n",
    "broken.frag": '#include "b.glsl"\nout vec4 o;\nvoid main() {\n  o = vec4(nope);\n}\n',
}


@pytest.fixture
def files(monkeypatch):
    """The preprocessor reads these instead of the package's shaders."""

    def read(name: str) -> str:
        if name not in FILES:
            raise RenderError("shaders", f"no shader file {name!r}")
        return FILES[name]

    monkeypatch.setattr(programs, "read_shader", read)


def test_version_first_then_defines_then_the_files(files):
    src, names = preprocess("main.frag", {"FLAG": True, "OFF": False, "NONE": None, "K": 3})
    lines = src.splitlines()
    assert lines[0] == VERSION
    defines = [ln for ln in lines if ln.startswith("#define")]
    assert "#define FLAG" in defines and "#define K 3" in defines
    assert not any(re.match(r"#define (OFF|NONE)\b", d) for d in defines)
    for k in SHADER_DEFINES:  # constants.py feeds every shader
        assert any(d.split()[1] == k for d in defines), k
    assert lines.index(defines[-1]) < lines.index("#line 1 0")
    assert names == ["main.frag", "a.glsl", "b.glsl"]
    # each file numbered from its first line; after an include, back to the line after it
    body = lines[lines.index("#line 1 0") :]
    assert body[:5] == ["#line 1 0", "#line 1 1", "#line 1 2", "const float B = 0.5;", "#line 2 1"]
    assert "#line 2 0" in body and body[-1].startswith("void main()")


def test_floats_keep_their_point():
    assert programs._glsl(2.0) == "2.0" and programs._glsl(1e-6) == "1e-06"
    assert programs._glsl(7) == "7"


def test_an_include_cycle_is_an_error_naming_it(files):
    with pytest.raises(RenderError) as e:
        preprocess("loop.frag")
    assert e.value.field == "shaders"
    assert "include cycle: loop.frag -> x.glsl -> y.glsl -> x.glsl" in e.value.reason


def test_a_missing_file_is_named(files):
    with pytest.raises(RenderError, match=r"no shader file 'gone\.glsl'"):
        preprocess("gone.glsl")
    with pytest.raises(RenderError, match="no shader file"):
        read_shader("no_such_file.frag")  # the package's reader (not patched away here)


def test_the_package_shaders_preprocess():
    src, names = preprocess("shade.frag", {"NUM_LAYERS": 1})
    assert src.startswith(VERSION + "\n") and names[0] == "shade.frag" and len(names) > 1


def test_a_compile_error_names_the_file_and_line(files, engine):
    with pytest.raises(RenderError) as e:
        Programs(engine.ctx).get("plain.vert", "broken.frag")
    assert e.value.field == "shaders"
    assert "plain.vert + broken.frag failed to compile" in e.value.reason
    assert "broken.frag:4" in e.value.reason  # `nope` is on line 4 of broken.frag

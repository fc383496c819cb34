"""The import contract (docs/development.md, "Layers"): every module of the package read
with `ast`, its internal imports counted at module level and inside functions, each
pointing down the layers, and no cycle among them, function-level imports included.

Imports under `if TYPE_CHECKING:` are for annotations only (they never run) and are left
out. Run with `-s` to see the counts.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

import tsuya

PACKAGE = Path(tsuya.__file__).parent

# Layers, low to high: a module may import its own layer and those below. The most
# specific prefix names a module's layer.
LAYERS = [
    ("tsuya.constants", "tsuya.errors", "tsuya.version"),
    ("tsuya.method",),
    (  # the inputs: the job spec, its frames, files in and out
        "tsuya.spec",
        "tsuya.sequence",
        "tsuya.framing",
        "tsuya.camera",
        "tsuya.posing",
        "tsuya.io",
        "tsuya.logs",
        "tsuya.demo",
        "tsuya.farm.compare",
        "tsuya.farm.goldens",
        "tsuya.aim",
    ),
    (  # the resolved scene, and what reads it
        "tsuya.scene",
        "tsuya.meshinfo",
        "tsuya.sheet",
        "tsuya.quality",
        "tsuya.farm.pictures",
    ),
    ("tsuya.gl",),  # the GPU
    ("tsuya.rendering", "tsuya.settings"),  # scene to files; the service's settings
    (  # what uses the render path
        "tsuya.jobs",
        "tsuya.api",
        "tsuya.web",
        "tsuya.bench",
        "tsuya.farm.pytest_plugin",
    ),
    ("tsuya.server", "tsuya.supervisor"),  # the service's composition root; its processes
    ("tsuya.cli", "tsuya", "tsuya.__main__"),  # the command and the Python API
]
# method/ is pure float64: only these of the package
METHOD_MAY_IMPORT = ("tsuya.method", "tsuya.constants", "tsuya.errors")
# the HTTP framework, only where HTTP is served (the base install imports the rest)
FASTAPI = ("fastapi", "starlette")
FASTAPI_MODULES = ("tsuya.api", "tsuya.web", "tsuya.server")
# where internal imports may sit inside functions, and why
LAZY = {
    "tsuya": "`import tsuya` stays light: each API function imports what it needs on first use",
    "tsuya.cli": "a command imports what it needs: --help, compare and schema start without "
    "GL, and serve and worker need the service extra",
    "tsuya.farm.pytest_plugin": "pytest loads the plugin in every run where tsuya is "
    "installed, whatever the project: it imports nothing until a fixture runs",
    "tsuya.supervisor": "a worker process loads no FastAPI app and no uvicorn: each command "
    "imports its own",
    "tsuya.bench.editor_live": "the key editor and the service's settings need the service "
    "extra (FastAPI, pydantic-settings), which tsuya[bench] does not install",
    # not yet moved: the service wing is reworked by its own change
    "tsuya.api": "the service wing (not yet moved)",
    "tsuya.web": "the service wing (not yet moved)",
    "tsuya.jobs": "the service wing (not yet moved)",
    "tsuya.server": "the service wing (not yet moved)",
}


@dataclass(frozen=True)
class Import:
    module: str  # the importing module
    target: str  # an internal module, or the top-level name of an external one
    line: int
    in_function: bool


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PACKAGE.rglob("*.py")):
        rel = p.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(rel[:-1] if rel[-1] == "__init__" else rel)
        out[name] = p
    return out


MODULES = _modules()


def _targets(mod: str, is_pkg: bool, node: ast.Import | ast.ImportFrom) -> list[str]:
    """What an import statement imports: internal modules (a `from x import name` of a
    submodule counts as that submodule), or external top-level packages."""
    if isinstance(node, ast.Import):
        return [
            a.name if a.name.split(".")[0] == "tsuya" else a.name.split(".")[0] for a in node.names
        ]
    if node.level:
        base = mod.split(".") if is_pkg else mod.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        src = ".".join(base + ([node.module] if node.module else []))
    else:
        src = node.module or ""
    if src.split(".")[0] != "tsuya":
        return [src.split(".")[0]]
    return [f"{src}.{a.name}" if f"{src}.{a.name}" in MODULES else src for a in node.names]


def _walk(mod: str, is_pkg: bool, node: ast.AST, in_function: bool, out: list[Import]) -> None:
    for ch in ast.iter_child_nodes(node):
        if isinstance(ch, ast.If) and "TYPE_CHECKING" in ast.unparse(ch.test):
            continue  # annotations only: never imported at run time
        if isinstance(ch, (ast.Import, ast.ImportFrom)):
            for t in dict.fromkeys(_targets(mod, is_pkg, ch)):
                out.append(Import(mod, t, ch.lineno, in_function))
        inner = in_function or isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef))
        _walk(mod, is_pkg, ch, inner, out)


def _imports() -> list[Import]:
    out: list[Import] = []
    for mod, path in MODULES.items():
        tree = ast.parse(path.read_text(), str(path))
        _walk(mod, path.name == "__init__.py", tree, False, out)
    return out


IMPORTS = _imports()
INTERNAL = [i for i in IMPORTS if i.target.split(".")[0] == "tsuya"]


def _under(mod: str, prefixes) -> bool:
    """`mod` is one of `prefixes` or inside one (the package root names itself only)."""
    return any(mod == p or (p != "tsuya" and mod.startswith(p + ".")) for p in prefixes)


def layer(mod: str) -> int:
    """The layer of a module: that of the longest prefix naming it."""
    best, rank = -1, None
    for k, names in enumerate(LAYERS):
        for p in names:
            if (mod == p or mod.startswith(p + ".")) and len(p) > best:
                best, rank = len(p), k
    assert rank is not None, f"{mod} is in no layer: add it to LAYERS"
    return rank


def test_counts():
    """The counts (printed), and every module placed in a layer."""
    func = [i for i in INTERNAL if i.in_function]
    print(
        f"\n{len(MODULES)} modules, {len(INTERNAL)} internal imports, "
        f"{len(INTERNAL) - len(func)} at module level, {len(func)} inside functions"
    )
    for mod in MODULES:
        layer(mod)
    assert len(INTERNAL) > 300  # the reader sees the package (not an empty walk)


def test_imports_point_down_the_layers():
    up = [
        f"{i.module}:{i.line} imports {i.target} (layer {layer(i.target)} above {layer(i.module)})"
        for i in INTERNAL
        if layer(i.target) > layer(i.module)
    ]
    assert not up, "\n".join(up)


def test_method_imports_only_constants_and_errors():
    bad = [
        f"{i.module}:{i.line} imports {i.target}"
        for i in INTERNAL
        if _under(i.module, ("tsuya.method",)) and not _under(i.target, METHOD_MAY_IMPORT)
    ]
    assert not bad, "\n".join(bad)


def test_nothing_below_the_api_imports_fastapi():
    bad = [
        f"{i.module}:{i.line} imports {i.target}"
        for i in IMPORTS
        if i.target in FASTAPI and not _under(i.module, FASTAPI_MODULES)
    ]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("a,b", [("tsuya.api", "tsuya.web"), ("tsuya.web", "tsuya.api")])
def test_api_and_web_do_not_import_each_other(a, b):
    bad = [
        f"{i.module}:{i.line}"
        for i in INTERNAL
        if _under(i.module, (a,)) and _under(i.target, (b,))
    ]
    assert not bad, f"{a} imports {b}: " + ", ".join(bad)


def test_function_level_imports_have_a_reason():
    bad = [
        f"{i.module}:{i.line} imports {i.target} inside a function"
        for i in INTERNAL
        if i.in_function and not _under(i.module, LAZY)
    ]
    assert not bad, "move these to module level, or give the module a reason in LAZY:\n" + (
        "\n".join(bad)
    )


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), and modules
    importing themselves."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in edges.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles_function_level_included():
    edges: dict[str, set[str]] = {}
    for i in INTERNAL:
        edges.setdefault(i.module, set()).add(i.target)
    assert not _cycles(edges), _cycles(edges)


def test_cycles_are_found():
    """The cycle finder finds what it must (the contract above is only as good as it)."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []

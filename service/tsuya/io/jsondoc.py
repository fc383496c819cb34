"""JSON that users send (request bodies, key files, glTF documents): parsed once, with a
depth bound (a document nested 10,000 deep is a clear error, not a RecursionError), no
NaN or Infinity, and errors that name the field and say what is wrong, never a repr."""

from __future__ import annotations

import json

from ..errors import SpecError, TsuyaError

MAX_DEPTH = 64  # a file's nesting: a glTF or key file needs far less


def depth_error(obj, max_depth: int) -> bool:
    """Whether `obj` nests deeper than `max_depth` containers (no recursion)."""
    stack = [(obj, 1)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, (dict, list)):
            if d > max_depth:
                return True
            stack.extend((v, d + 1) for v in (o.values() if isinstance(o, dict) else o))
    return False


def _no_constant(c: str):
    raise ValueError(f"{c} is not allowed")


def _say(what: str, text: str) -> str:
    return f"{what} is {text}" if what else text


def loads(
    raw: bytes | str,
    field: str,
    what: str = "",
    error: type[TsuyaError] = SpecError,
    max_depth: int = MAX_DEPTH,
):
    """The parsed document; `error(field, ...)` for text that is not JSON, too deep, or
    holds NaN/Infinity. `what` names the document in the reason ("head.gltf")."""
    deep = _say(what, f"nested deeper than {max_depth} levels")
    try:
        if isinstance(raw, bytes):
            raw = raw.decode("utf-8")
        obj = json.loads(raw, parse_constant=_no_constant)
    except RecursionError:
        raise error(field, deep) from None
    except UnicodeDecodeError:
        raise error(field, _say(what, "not UTF-8 text")) from None
    except ValueError as e:
        raise error(field, _say(what, f"not valid JSON ({e})")) from None
    if depth_error(obj, max_depth):
        raise error(field, deep)
    return obj

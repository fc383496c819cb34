"""JSON bodies as the service takes them: parsed once, with a depth limit (a body nested
10,000 deep is a 422, not a RecursionError) and no control characters in any string (a NUL
in a path is a 422, not an OS error). Errors name the offending field."""

from __future__ import annotations

import json
from typing import Any

from ..errors import SpecError
from ..io.uploads import CONTROL


def _label(path: str, key: object) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


def check_tree(obj: object, max_depth: int, root: str = "") -> None:
    """SpecError for nesting past `max_depth` or a control character in a string or key."""
    stack = [(obj, 1, root)]
    while stack:
        o, depth, path = stack.pop()
        if isinstance(o, str):
            m = CONTROL.search(o)
            if m:
                raise SpecError(
                    path or "body", f"contains a control character (U+{ord(m.group()):04X})"
                )
            continue
        if not isinstance(o, (dict, list)):
            continue
        if depth > max_depth:
            raise SpecError(path or "body", f"nested deeper than {max_depth} levels")
        items = o.items() if isinstance(o, dict) else enumerate(o)
        for k, v in items:
            if isinstance(k, str) and CONTROL.search(k):
                raise SpecError(path or "body", "a key contains a control character")
            stack.append((v, depth + 1, _label(path, k)))


def parse_json(raw: bytes | str, max_depth: int, field: str = "body") -> Any:
    """The parsed body; SpecError (422) for invalid JSON, too deep, or control characters."""
    try:
        obj = json.loads(raw)
    except RecursionError:
        raise SpecError(field, f"nested deeper than {max_depth} levels") from None
    except (ValueError, UnicodeDecodeError) as e:
        raise SpecError(field, f"not valid JSON ({e})") from None
    check_tree(obj, max_depth, "" if field == "body" else field)
    return obj

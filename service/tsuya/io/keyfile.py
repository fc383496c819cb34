"""Writing key files: a key added in its place, and the file laid out as the samples are.

`with_key` puts a key into a key file: a key at the same view and light is replaced
(one key per view and light), and the keys are sorted by their relative rotation (dry,
then drx: the order the curves read them in). `dumps` writes the file's JSON with one
key per line and only the fields the file (or the new key) gives, so a file written
here diffs as a hand-written one does. `write` is atomic (io/atomic.py).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..method.angles import relative, wrap
from ..spec import Key, KeyFile
from .atomic import write_text


def _angles(k: Key) -> tuple[float, float, float, float]:
    return (float(wrap(k.view.rx)), float(wrap(k.view.ry)), float(wrap(k.light.rx)),
            float(wrap(k.light.ry)))  # fmt: skip


def with_key(kf: KeyFile, key: Key) -> KeyFile:
    """`kf` with `key` added (replacing a key at the same view and light), sorted by
    relative rotation (dry, then drx)."""
    keys = [k for k in kf.keys if _angles(k) != _angles(key)] + [key]

    def order(k):
        drx, dry = relative((k.view.rx, k.view.ry), (k.light.rx, k.light.ry))
        return (dry, drx)

    return kf.model_copy(update={"keys": sorted(keys, key=order)})


def dumps(kf: KeyFile) -> str:
    """The key file's JSON, one key per line."""
    d = kf.model_dump(mode="json", exclude_none=True, exclude_unset=True)
    keys = d.pop("keys")
    head = [f"  {json.dumps(k)}: {json.dumps(v)}" for k, v in d.items()]
    body = ",\n".join(f"    {json.dumps(k)}" for k in keys)
    return "{\n" + ",\n".join(head + [f'  "keys": [\n{body}\n  ]']) + "\n}\n"


def write(path: Path, kf: KeyFile) -> Path:
    """Write `kf` to `path` atomically; returns the path."""
    write_text(Path(path), dumps(kf))
    return Path(path)

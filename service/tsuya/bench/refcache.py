"""A disk cache of float64 reference images, for the bench and the tests that measure
against the reference (`measure.reference`).

A reference costs seconds to minutes and changes only when what it is computed from
does: the scene (the spec less how GL renders it), what its mesh and textures hold, and
the code that loads and resolves the scene and computes the reference (the package's
source less the GL frame pass and the service). The key hashes all of them, so a stale
entry is never read. Off unless `TSUYA_REFERENCE_CACHE` names a folder (the tests set
.cache/reference in the checkout); entries are written atomically, so xdist workers can
share the folder.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..io.atomic import replacing
from ..io.digests import source_digest

ENV = "TSUYA_REFERENCE_CACHE"
# the GL frame pass and the service: their changes cannot change a reference
_NOT_THE_REFERENCE = frozenset({"gl", "api", "web", "jobs", "farm"})


def cached(parts: tuple, compute: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """compute(), or what an earlier compute() with the same `parts` (strings and numbers
    naming everything the result depends on besides the source) stored."""
    folder = os.environ.get(ENV)
    if not folder:
        return compute()
    key = hashlib.sha256(repr((parts, source_digest(_NOT_THE_REFERENCE))).encode()).hexdigest()
    path = Path(folder) / f"{key}.npz"
    if path.is_file():
        try:
            with np.load(path) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError):  # a damaged entry is computed again
            pass
    result = compute()
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, Any] = dict(result)  # (savez's stubs read ** as its allow_pickle too)
    with replacing(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)
    return result

"""Where the pyrender peer lives: not in the tsuya environment but in a folder of its own.

pyrender 0.1.45 pins PyOpenGL 3.1.0 (which fails on EGL with Python 3.11) and networkx
2.2, so it cannot sit in the venv without breaking `pip check`. `make setup` installs it
with working versions of its pins into `VENV/peers/pyrender` (`pip install --target`);
the bench and the camera cross-check run it in a child process with that folder on
PYTHONPATH (numpy and trimesh still come from the venv). `TSUYA_PYRENDER_PATH` names
another folder.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def path() -> Path | None:
    """The folder holding pyrender, or None where there is none."""
    p = Path(os.environ.get("TSUYA_PYRENDER_PATH") or Path(sys.prefix) / "peers" / "pyrender")
    return p if (p / "pyrender" / "__init__.py").is_file() else None


def env() -> dict[str, str]:
    """The environment of a child process that imports pyrender (EGL platform)."""
    p = path()
    extra = [str(p)] if p is not None else []
    old = os.environ.get("PYTHONPATH")
    return dict(
        os.environ,
        PYOPENGL_PLATFORM="egl",
        PYTHONPATH=os.pathsep.join(extra + ([old] if old else [])),
    )

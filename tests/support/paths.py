"""Where the tests find things: the checkout, its sample jobs and goldens, and the shared
assets beside the checkout (`../shared/assets`, used in place, never copied; a checkout
elsewhere, such as a git worktree, points at them with $TSUYA_SHARED_ASSETS)."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
JOBS = ROOT / "jobs"
DOCS = ROOT / "docs"
GOLDENS = ROOT / "tests" / "goldens"
SHARED_ASSETS = Path(os.environ.get("TSUYA_SHARED_ASSETS") or ROOT.parent / "shared" / "assets")

"""Where the tests find things: the checkout, its sample jobs and goldens, and the shared
assets beside the checkout (`../shared/assets`, used in place, never copied)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
JOBS = ROOT / "jobs"
DOCS = ROOT / "docs"
GOLDENS = ROOT / "tests" / "goldens"
SHARED_ASSETS = ROOT.parent / "shared" / "assets"

"""Backoff for chunks that failed: exponential, capped, with jitter (so a fleet of workers
that failed together does not retry together)."""

from __future__ import annotations

import random


def backoff(failures: int, base: float, cap: float, rng: random.Random | None = None) -> float:
    """Seconds to wait before try `failures + 1`: half of min(cap, base * 2^(failures-1))
    plus a uniform jitter of up to the other half ("equal jitter")."""
    if failures <= 0 or base <= 0:
        return 0.0
    d = min(cap, base * 2.0 ** (failures - 1))
    return d / 2 + (rng or random).uniform(0, d / 2)

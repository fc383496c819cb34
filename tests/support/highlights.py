"""What a rendered highlight looks like, in numbers: the largest blob of its ink and the
tests' rules for a shaped star (an eye sparkle) and a hair band, as the sample-job tests
check them on frames (tests/test_sample_avatars.py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import label

INK = 0.3  # a highlight's alpha above this is ink


@dataclass(frozen=True)
class Blob:
    """The largest 4-connected blob of an ink image: its pixels ((H, W) bool), bounding
    box (x0, y0, w, h in pixels), fill (its share of that box) and share (its share of all
    the ink)."""

    pixels: np.ndarray
    x0: int
    y0: int
    w: int
    h: int
    fill: float
    share: float


def largest_blob(ink: np.ndarray) -> Blob | None:
    """The largest blob of `ink` ((H, W) bool), or None where there is no ink."""
    lab, n = label(ink)
    if n == 0:
        return None
    big = lab == (1 + np.argmax(np.bincount(lab.ravel())[1:]))
    ys, xs = np.nonzero(big)
    h, w = int(np.ptp(ys)) + 1, int(np.ptp(xs)) + 1
    return Blob(big, int(xs.min()), int(ys.min()), w, h, big.sum() / (h * w), big.sum() / ink.sum())


def assert_star(alpha: np.ndarray, mask: np.ndarray, name: str) -> Blob:
    """A shaped star (the sparkle texture's), not a dot or an arc, in the layer whose
    mask AOV is `mask`: its largest blob is at least 7 px across both ways and fills
    less than 0.6 of its box (a dot fills about 0.8, the sample jobs' stars about 0.4)."""
    b = largest_blob(alpha * mask > INK)
    assert b is not None, f"no sparkle on {name}"
    assert b.h >= 7 and b.w >= 7 and b.fill < 0.6, (name, b.w, b.h, round(b.fill, 2))
    return b


def assert_band(alpha: np.ndarray, mask: np.ndarray, name: str) -> Blob:
    """A band across the hair, not a patch or specks, in the layer whose mask AOV is
    `mask`: one blob holds at least 90 % of the ink, at least 3 times as wide as it is
    tall and at least 0.35 of the masked width across its rows."""
    b = largest_blob(alpha * mask > INK)
    assert b is not None, f"no band on {name}"
    rows = np.nonzero((mask[b.y0 : b.y0 + b.h] > 0).any(axis=0))[0]
    across = int(np.ptp(rows)) + 1
    ok = b.share >= 0.9 and b.w >= 3 * b.h and b.w >= 0.35 * across
    assert ok, (name, b.w, b.h, across, round(b.share, 2))
    return b

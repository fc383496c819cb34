"""What a rendered highlight looks like, in numbers: the largest blob of its ink and the
tests' rules for a shaped star (an eye sparkle) and a hair band, as the sample-job tests
check them on frames (tests/test_sample_avatars.py); a gaussian highlight texture and
the sub-pixel peak of its image, for the aim tests (tests/test_aim.py)."""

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


def gaussian(n: int = 65, sigma: float = 0.2) -> np.ndarray:
    """(n, n, 4) premultiplied white gaussian (sigma in units of the half width), centred
    on the middle texel (n odd), so that bilinear sampling peaks exactly at the centre."""
    c = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    x, y = np.meshgrid(c, c)
    a = np.exp(-(x * x + y * y) / (2.0 * sigma * sigma))
    return np.stack([a, a, a, a], axis=-1)


def peak(img: np.ndarray, where: np.ndarray | None = None) -> np.ndarray:
    """Sub-pixel (x, y) of the brightest pixel of an (H, W) image of a gaussian blob
    (among the pixels `where` is true, when given): the vertex of the quadric fitted to
    the log of its 3 x 3 neighbourhood (a gaussian of any orientation is one), pixel
    centres at +0.5; the pixel's centre where a neighbour is dark or not `where`."""
    where = np.ones(img.shape, bool) if where is None else where
    y, x = np.unravel_index(int(np.argmax(np.where(where, img, -1.0))), img.shape)
    win = np.pad(np.where(where, img, 0.0), 1)[y : y + 3, x : x + 3]
    if not np.all(win > 1e-6):
        return np.array([x + 0.5, y + 0.5])
    lg = np.log(win).ravel()
    dy, dx = np.mgrid[-1:2, -1:2]
    dx, dy = dx.ravel().astype(float), dy.ravel().astype(float)
    a = np.stack([dx * dx, dy * dy, dx * dy, dx, dy, np.ones(9)], axis=1)
    cxx, cyy, cxy, cx, cy, _ = np.linalg.lstsq(a, lg, rcond=None)[0]
    h = np.array([[2 * cxx, cxy], [cxy, 2 * cyy]])
    ok = np.linalg.det(h) > 0 and h[0, 0] < 0
    off = np.linalg.solve(h, [-cx, -cy]) if ok else np.zeros(2)
    return np.array([x + 0.5, y + 0.5]) + np.clip(off, -1.0, 1.0)

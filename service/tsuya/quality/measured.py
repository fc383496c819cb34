"""Measured highlight error: the p99.9 of one rendering's highlight AOV against another's
(the renderer converged at many samples a pixel, or the float64 reference) over the
interior pixels a highlight touches, away from geometry edges, lookup seams and mask
borders, which `env.tolerance` does not bound (docs/accuracy.md). What the pilot
(rendering.pilot) measures its candidates by, and the tests' independent check."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_erosion

Z_REL = 1e-3  # an occlusion edge: the depth's second difference over this of the depth
STEP_SHARE = 0.5  # ... and over this share of the larger first difference beside it
N_JUMP = 0.15  # a crease or a lookup seam: N or Nb stepping this much to a neighbour
STEP_RATIO = 2.0  # ... and this many times the steps beside it
SHOWS = 1e-4  # the highlight's alpha where it shows
AOVS = ("highlight", "Z", "N", "Nb")  # what `interior` reads, with each layer's mask


def aov_names(layers) -> list[str]:
    """The EXR AOVs `interior` reads of a job whose highlight layers are named `layers`."""
    return [*AOVS, *(f"{n}.mask" for n in layers)]


def interior(ref: dict[str, np.ndarray], layers) -> np.ndarray:
    """(H, W) bool: covered pixels inside some layer's mask (eroded by one), with no
    occlusion edge (Z), crease or lookup seam (N, Nb) at them or their neighbours, where
    the highlight shows (alpha over SHOWS). ref: (H, W, C) arrays by AOV name
    (`aov_names`)."""
    z = ref["Z"][..., 0]
    cov = np.isfinite(z) & (z != 0) & (np.abs(z) < 1e30)
    zz = np.where(cov, z, 0.0)
    edge = ~cov
    for ax in (0, 1):
        # an occlusion edge is a step: the second difference there is as large as the
        # larger first difference beside it (STEP_SHARE of it); a steep smooth slope
        # (a sphere toward its rim) bends far less than it climbs
        d1 = np.abs(np.diff(zz, 1, axis=ax))
        d2 = np.abs(np.diff(zz, 2, axis=ax))
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[ax], hi[ax] = slice(0, -1), slice(1, None)
        climb = np.maximum(d1[tuple(lo)], d1[tuple(hi)])
        step = (d2 > Z_REL * np.maximum(np.abs(zz), 1e-6)[tuple(_mid(ax))]) & (
            d2 > STEP_SHARE * climb
        )
        pad = [(1, 1) if q == ax else (0, 0) for q in (0, 1)]
        edge |= np.pad(step, pad)
    for name in ("N", "Nb"):
        n = ref[name][..., :3]
        for ax in (0, 1):
            # a crease or a seam is a step too: a jump well over the jumps beside it (a
            # sphere's normals toward its rim turn fast, but evenly)
            j = np.linalg.norm(np.diff(n, axis=ax), axis=-1)
            side = [(1, 1) if q == ax else (0, 0) for q in (0, 1)]
            jp = np.pad(j, side)
            prev = jp[tuple(_shift(ax, 0, j.shape[ax]))]
            nxt = jp[tuple(_shift(ax, 2, j.shape[ax]))]
            jump = (j > N_JUMP) & (j > STEP_RATIO * np.maximum(prev, nxt))
            pad = [(0, 1) if q == ax else (0, 0) for q in (0, 1)]
            edge |= np.pad(jump, pad) | np.pad(jump, [(p[1], p[0]) for p in pad])
    inside = np.zeros(z.shape, bool)
    for name in layers:
        inside |= binary_erosion(ref[f"{name}.mask"][..., 0] > 0.999, iterations=1)
    return binary_erosion(~edge, iterations=1) & inside & (ref["highlight"][..., 3] > SHOWS)


def _shift(ax: int, start: int, n: int) -> list[slice]:
    """Slices taking `n` entries along `ax` from `start` (the others whole)."""
    m = [slice(None), slice(None)]
    m[ax] = slice(start, start + n)
    return m


def _mid(ax: int) -> list[slice]:
    """The slices of the pixels a second difference along `ax` is centred on."""
    m = [slice(None), slice(None)]
    m[ax] = slice(1, -1)
    return m


def highlight_errors(got: dict, ref: dict, where: np.ndarray) -> np.ndarray:
    """(n,) |got - ref| of the highlight AOV, the largest over its channels, at the
    pixels `where` (H, W) bool, in 1/255."""
    return (
        np.abs(np.asarray(got["highlight"], np.float64) - ref["highlight"]).max(axis=-1)[where]
        * 255.0
    )


def p999(errors: list[np.ndarray]) -> float:
    """The p99.9 of errors pooled over frames (0 where there are none): the statistic
    `env.tolerance` bounds, over the interior pixels of a job's frames."""
    e = np.concatenate([np.ravel(x) for x in errors]) if errors else np.zeros(0)
    return float(np.percentile(e, 99.9)) if e.size else 0.0

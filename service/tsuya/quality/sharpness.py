"""How much a texture changes at each scale: what the error model reads of a texture.

The environment sees a texture as a continuous image f: bilinear between texel centres,
clamped at its border; a highlight narrower than a turn is transparent outside [0, 1]^2
(a step wherever its border texels are not: `AxisDetail.step`), one a whole turn wide
(w = 1) meets its own other edge, a lat-long background wraps.

A pixel whose footprint is sigma texels wide is, in the reference, the mean of f over that
box. The renderer takes K points across it (K = SSAA factor, times the boxes each direct
lookup is split into), each a lookup blurred by some width b (a cube texel, a mip level).
The table `err[K, r, sigma]`, per axis (s along the rows, t down the columns), is the
largest |mean of K points of box_{r sigma} f - box_sigma f| over every position, line and
channel: r = 0 is a point lookup, K -> infinity the blur alone. A 2-D footprint is bounded
by the sum of its two axes (box filters are separable).

Scales run over `SCALES` (texels); below them the error falls linearly (the texel grid's
kinks), above them it holds. `detail` caches by the texture's bytes: once per texture.
"""

from __future__ import annotations

import hashlib
from collections import Counter, OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import map_coordinates, uniform_filter1d

SCALES = 2.0 ** np.arange(-1, 15)  # 1/2 .. 16384 texels
KS = (1, 2, 4, 8, 16)  # points per axis
RATIOS = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)  # a lookup's blur, in units of the box
BLUR_BOXES = 3  # a blur of width b: b-wide boxes, three times (a texel, then bilinear)
MAX_LINES = 24  # rows (columns) looked at: the ones that change most
EDGES = ("zero", "wrap_step", "periodic", "clamp")
_CACHE: OrderedDict[tuple, Detail] = OrderedDict()
_CACHE_SIZE = 32


@dataclass(frozen=True)
class AxisDetail:
    """One axis: err (len(KS), len(RATIOS), len(SCALES)) of the texture clamped at its
    border, and `step`, the largest jump from its border texels to transparent (0 where
    the axis wraps)."""

    err: np.ndarray
    step: float

    def at(self, k, b, sigma) -> np.ndarray:
        """The error of k points (k >= 1) of lookups blurred by b texels across boxes of
        sigma texels; arrays, broadcast."""
        k, b, sigma = np.broadcast_arrays(
            np.maximum(np.asarray(k, float), 1.0),
            np.maximum(np.asarray(b, float), 0.0),
            np.maximum(np.asarray(sigma, float), 1e-12),
        )
        return _lookup(self.err, k, b / sigma, sigma)


@dataclass(frozen=True)
class Detail:
    """A texture's tables on both axes, and its size (h, w) in texels."""

    s: AxisDetail
    t: AxisDetail
    shape: tuple[int, int]


def step_err(k, b, sigma) -> np.ndarray:
    """`AxisDetail.at` of a unit step (scale-free): the border of a highlight whose edge
    texels are opaque, seen through a blurring lookup (a cube texel)."""
    k, b, sigma = np.broadcast_arrays(
        np.maximum(np.asarray(k, float), 1.0), np.asarray(b, float), np.asarray(sigma, float)
    )
    return _lookup(_STEP, k, np.maximum(b, 0.0) / np.maximum(sigma, 1e-12), np.ones(k.shape))


def _lookup(table, k, r, sigma) -> np.ndarray:
    """table (K, R, S) at fractional positions, trilinear: log2 k, r (linear in RATIOS,
    held beyond the last), log2 sigma (linear in sigma below the grid: the kinks' error
    shrinks with the box; held above it)."""
    ls = np.log2(sigma)
    coords = np.stack(
        [
            np.clip(np.log2(k), 0.0, len(KS) - 1.0).ravel(),
            np.interp(r, RATIOS, np.arange(len(RATIOS))).ravel(),
            np.clip(ls - np.log2(SCALES[0]), 0.0, len(SCALES) - 1.0).ravel(),
        ]
    )
    out = map_coordinates(table, coords, order=1, mode="nearest").reshape(np.shape(sigma))
    return out * np.exp2(np.minimum(ls - np.log2(SCALES[0]), 0.0))


def detail(img: np.ndarray, kind: str = "highlight", whole_turn: bool = False) -> Detail:
    """The texture's tables, cached by its bytes. img (h, w, C) float, linear premultiplied
    as the shader samples it. kind "highlight": clamped inside, its border a step to
    transparent (kept apart in `AxisDetail.step`: the direct lookup filters it exactly),
    except horizontally when `whole_turn` (w = 1: its edges meet each other); kind
    "background": wraps horizontally, clamps vertically."""
    img = np.ascontiguousarray(img, dtype=np.float32)
    key = (hashlib.sha1(img.tobytes()).hexdigest(), img.shape, kind, whole_turn)
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    if kind == "highlight":
        edges = ("wrap_step" if whole_turn else "zero", "zero")
    elif kind == "background":
        edges = ("periodic", "clamp")
    else:
        raise ValueError(f"kind must be 'highlight' or 'background', not {kind!r}")
    h, w = img.shape[:2]
    d = Detail(_axis(img, edges[0]), _axis(np.swapaxes(img, 0, 1), edges[1]), (h, w))
    _CACHE[key] = d
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return d


def _axis(img: np.ndarray, edge: str) -> AxisDetail:
    """The table along axis 1 of img (lines, L, C)."""
    if edge not in EDGES:
        raise ValueError(f"edge must be one of {EDGES}, not {edge!r}")
    n, L, C = img.shape
    lines = np.unique(img.reshape(n, -1), axis=0).reshape(-1, L, C)  # repeats add nothing
    # the border's step to transparent is kept apart; the table sees the texture clamped
    step = float(np.abs(lines[:, [0, -1]]).max()) if edge == "zero" else 0.0
    edge = "clamp" if edge == "zero" else edge
    f1 = np.swapaxes(lines, 1, 2).reshape(-1, L)
    if len(f1) > MAX_LINES:
        # the lines that change most: largest kinks (second differences) and range
        d2 = np.abs(np.diff(f1, 2, axis=1)).max(axis=1) if L > 2 else np.zeros(len(f1))
        rng = np.ptp(f1, axis=1)
        keep = np.union1d(np.argsort(d2)[-MAX_LINES // 2 :], np.argsort(rng)[-MAX_LINES // 2 :])
        f1 = f1[keep]
    return AxisDetail(_table(np.ascontiguousarray(f1, dtype=np.float32), edge), step)


def _table(f1: np.ndarray, edge: str) -> np.ndarray:
    L = f1.shape[1]
    err = np.zeros((len(KS), len(RATIOS), len(SCALES)))
    top = max(2.0 * L, SCALES[0])  # beyond a couple of periods nothing changes
    levels: dict[float, list[int]] = {}
    for i, sc in enumerate(SCALES):
        if sc <= top:
            levels.setdefault(_density(sc), []).append(i)
    for U, idx in levels.items():
        pad = int(np.ceil((BLUR_BOXES * RATIOS[-1] + 1.0) * SCALES[idx[-1]] * U)) + 2
        f, a, b = _samples(f1, U, edge, pad)
        boxes: dict[tuple[int, int], np.ndarray] = {}

        def box(width: float, times: int = 1, U=U, f=f, boxes=boxes) -> np.ndarray:
            """f through `times` boxes of `width` texels."""
            size = _odd(width * U)
            if size == 1 or times == 0:
                return f
            if (size, times) not in boxes:
                prev = box(width, times - 1)
                boxes[size, times] = uniform_filter1d(prev, size, axis=1, mode="nearest")
            return boxes[size, times]

        for i in idx:
            sc = SCALES[i]
            N = _odd(sc * U)  # the box's samples: [j - N // 2, j + N // 2]
            ref = box(sc)
            for jr, r in enumerate(RATIOS):
                g = box(r * sc, BLUR_BOXES)
                blur = None  # the blur's own error: many points, as the box itself
                for jk, K in enumerate(KS):
                    if N < 2 * K:
                        # too few samples to place K points apart: the points' own error
                        # (the texel grid's kinks) falls as 1 / K^2 towards the blur's
                        if blur is None:
                            blur = _peak(uniform_filter1d(g, N, axis=1, mode="nearest") - ref, a, b)
                        prev = err[jk - 1, jr, i]
                        err[jk, jr, i] = blur + max(prev - blur, 0.0) / 4.0
                        continue
                    # K points at the centres of K equal parts of the box's window
                    offs = Counter(-(N // 2) + int((q + 0.5) * N / K) for q in range(K))
                    comb = np.zeros_like(g)
                    for o, c in offs.items():
                        comb += _shift(g, o) * np.float32(c / K)
                    err[jk, jr, i] = _peak(comb - ref, a, b)
    last = max(i for i, sc in enumerate(SCALES) if sc <= top)
    err[:, :, last + 1 :] = err[:, :, last : last + 1]
    return err


def _odd(samples: float) -> int:
    """A box's size in samples: odd, so that it is centred (an even box shifts by half a
    sample, and three of them by one and a half)."""
    return max(1, round(float(samples)) | 1)


def _density(sigma: float) -> float:
    """Samples per texel for boxes of width sigma: 8, or 32 samples across the box (fewer
    than one per texel above 32 texels: box means of texels)."""
    return float(min(8.0, 2.0 ** np.floor(np.log2(32.0 / sigma))))


def _samples(f1: np.ndarray, U: float, edge: str, pad: int) -> tuple[np.ndarray, int, int]:
    """The lines f1 (rows, L) as the environment sees them, at U samples per texel
    (U >= 1: the bilinear image at x = (j + 0.5) / U; U < 1: means of 1/U texels),
    padded by `pad` samples each side as `edge` says; and the range [a, b) of samples
    whose box can see the texture."""
    L = f1.shape[1]
    wrap = edge in ("wrap_step", "periodic")
    if U >= 1:
        U = int(U)
        x = (np.arange(L * U) + 0.5) / U - 0.5  # in texel-centre units
        if edge == "periodic":
            i0 = np.floor(x).astype(int)
            fx = (x - i0)[None, :]
            f = f1[:, i0 % L] * (1 - fx) + f1[:, (i0 + 1) % L] * fx
        else:
            xc = np.clip(x, 0.0, L - 1.0)
            i0 = np.minimum(np.floor(xc).astype(int), L - 1)
            fx = (xc - i0)[None, :]
            f = f1[:, i0] * (1 - fx) + f1[:, np.minimum(i0 + 1, L - 1)] * fx
    else:
        m = round(1.0 / U)
        k = -(-L // m) * m  # whole blocks: wrap or repeat the edge texel
        idx = np.arange(k)
        g = f1[:, idx % L] if wrap else f1[:, np.minimum(idx, L - 1)]
        f = g.reshape(g.shape[0], -1, m).mean(axis=2)
    f = np.ascontiguousarray(f, dtype=np.float32)
    n = f.shape[1]
    if wrap:
        reps = int(np.ceil(pad / n)) + 1
        f = np.concatenate([f] * (2 * reps + 1), axis=1)[:, reps * n - pad : reps * n + n + pad]
        return f, pad, pad + n
    return np.pad(f, ((0, 0), (pad, pad)), mode="edge"), pad, pad + n


def _shift(f: np.ndarray, o: int) -> np.ndarray:
    """f shifted by o samples along axis 1 (f[j + o]), edges repeated."""
    if o == 0:
        return f
    out = np.empty_like(f)
    if o > 0:
        out[:, :-o] = f[:, o:]
        out[:, -o:] = f[:, -1:]
    else:
        out[:, -o:] = f[:, :o]
        out[:, :-o] = f[:, :1]
    return out


def _peak(d: np.ndarray, a: int, b: int) -> float:
    return float(np.abs(d[:, a:b]).max()) if b > a else 0.0


def _step_table() -> np.ndarray:
    """err of a unit step, scale-free: a step between two texels read at boxes 32 texels
    wide (its one-texel ramp is then a thirty-second of the box)."""
    f1 = np.zeros((1, 256), np.float32)
    f1[:, 128:] = 1.0
    t = _table(f1, "clamp")
    i = int(np.argmin(np.abs(SCALES - 32.0)))
    return np.repeat(t[:, :, i : i + 1], len(SCALES), axis=2)


_STEP = _step_table()

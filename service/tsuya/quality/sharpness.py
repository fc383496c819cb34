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
from scipy.ndimage import maximum_filter, uniform_filter1d

SCALES = 2.0 ** np.arange(-1, 15)  # 1/2 .. 16384 texels
KS = (1, 2, 4, 8, 16)  # points per axis
RATIOS = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)  # a lookup's blur, in units of the box
BLUR_BOXES = 3  # a blur of width b: b-wide boxes, three times (a texel, then bilinear)
BLOCKS = 8  # the tables are kept per block of the texture, BLOCKS x BLOCKS of them
LINES_PER_BLOCK = 4  # rows (columns) looked at in each block: the ones that change most
EDGES = ("zero", "wrap_step", "periodic", "clamp")
_CACHE: OrderedDict[tuple, Detail] = OrderedDict()
_CACHE_SIZE = 32


@dataclass(frozen=True)
class AxisDetail:
    """One axis: err (len(KS), len(RATIOS), len(SCALES), Bo, Bp) of the texture clamped at
    its border, per block (Bo across the axis, Bp along it; each block's value is its own
    and its neighbours' largest, so a point anywhere in a block may read it), and `step`
    (Bo,): the largest jump from the border texels to transparent (0 where the axis wraps)."""

    err: np.ndarray
    step: np.ndarray

    def at(self, k, b, sigma, across=0.5, along=0.5) -> np.ndarray:
        """The error of k points (k >= 1) of lookups blurred by b texels across boxes of
        sigma texels, at the texture position (across, along) in [0, 1] (t and s for the
        s axis); arrays, broadcast."""
        k, b, sigma, across, along = np.broadcast_arrays(
            np.maximum(np.asarray(k, float), 1.0),
            np.maximum(np.asarray(b, float), 0.0),
            np.maximum(np.asarray(sigma, float), 1e-12),  # no blur at all: as sharp as it gets
            np.asarray(across, float),
            np.asarray(along, float),
        )
        bo, bp = self.err.shape[3:]
        return _lookup(self.err, k, b / sigma, sigma, _block(across, bo), _block(along, bp))

    def step_at(self, across=0.5, along=0.5) -> np.ndarray:
        """The border's step at a texture position: its block's, at the border's blocks."""
        across, along = np.broadcast_arrays(np.asarray(across, float), np.asarray(along, float))
        bp = self.err.shape[4]
        i = _block(along, bp)
        edge = (i == 0) | (i == bp - 1)
        return np.where(edge, self.step[_block(across, len(self.step))], 0.0)


def _block(x: np.ndarray, n: int) -> np.ndarray:
    return np.clip(np.floor(np.asarray(x, float) * n), 0, n - 1).astype(int)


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
    zero = np.zeros(k.shape, int)
    r = np.maximum(b, 0.0) / np.maximum(sigma, 1e-12)  # sigma 0: no blur, the step whole
    return _lookup(_STEP, k, r, np.ones(k.shape), zero, zero)


def _lookup(table, k, r, sigma, bo, bp) -> np.ndarray:
    """table (K, R, S, Bo, Bp) at fractional positions, trilinear: log2 k, r (linear in
    RATIOS, held beyond the last), log2 sigma (linear in sigma below the grid: the kinks'
    error shrinks with the box; held above it); blocks bo, bp exact (integers). The eight
    corners are gathered directly (scipy's map_coordinates would weigh 32 of a 5-D grid)."""
    shape = np.shape(sigma)
    ls = np.log2(sigma)
    pos = [
        np.clip(np.log2(k), 0.0, len(KS) - 1.0),
        np.interp(r, RATIOS, np.arange(len(RATIOS))),
        np.clip(ls - np.log2(SCALES[0]), 0.0, len(SCALES) - 1.0),
    ]
    pos = [np.broadcast_to(x, shape).ravel() for x in pos]
    lo = [np.minimum(np.floor(x).astype(np.intp), n - 2) for x, n in zip(pos, table.shape)]
    fr = [x - i for x, i in zip(pos, lo)]
    bo = np.broadcast_to(np.asarray(bo, np.intp), shape).ravel()
    bp = np.broadcast_to(np.asarray(bp, np.intp), shape).ravel()
    out = np.zeros(bo.shape)
    for corner in np.ndindex(2, 2, 2):
        w = np.ones(bo.shape)
        for f, c in zip(fr, corner):
            w = w * (f if c else 1.0 - f)
        out += w * table[lo[0] + corner[0], lo[1] + corner[1], lo[2] + corner[2], bo, bp]
    return out.reshape(shape) * np.exp2(np.minimum(ls - np.log2(SCALES[0]), 0.0))


def detail(img: np.ndarray, kind: str = "highlight", whole_turn: bool = False) -> Detail:
    """The texture's tables, cached by its bytes. img (h, w, C) float, linear premultiplied
    as the shader samples it. kind "highlight": clamped inside, its border a step to
    transparent (kept apart in `AxisDetail.step`: the direct lookup filters it exactly),
    except horizontally when `whole_turn` (w = 1: its edges meet each other); kind
    "background": wraps horizontally, clamps vertically."""
    img = np.ascontiguousarray(img, dtype=np.float32)
    key = (hashlib.sha1(img.data).hexdigest(), img.shape, kind, whole_turn)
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
    """The table along axis 1 of img (lines, L, C), per block."""
    if edge not in EDGES:
        raise ValueError(f"edge must be one of {EDGES}, not {edge!r}")
    n, L = img.shape[:2]
    bo, bp = min(BLOCKS, n), min(BLOCKS, L)
    rows, tags, step = [], [], np.zeros(bo)
    for j in range(bo):
        block = img[j * n // bo : (j + 1) * n // bo]
        # the border's step to transparent is kept apart; the table sees the texture clamped
        if edge == "zero":
            step[j] = float(np.abs(block[:, [0, -1]]).max())
        f = _distinct(np.swapaxes(block, 1, 2).reshape(-1, L))  # a row per line and channel
        if len(f) > LINES_PER_BLOCK:
            # the rows that change most: the largest kinks (second differences) and range
            d2 = np.abs(np.diff(f, 2, axis=1)).max(axis=1) if L > 2 else np.zeros(len(f))
            half = LINES_PER_BLOCK // 2
            keep = np.union1d(np.argsort(d2)[-half:], np.argsort(np.ptp(f, axis=1))[-half:])
            f = f[keep]
        rows.append(f)
        tags += [j] * len(f)
    f1 = np.ascontiguousarray(np.concatenate(rows), dtype=np.float32)
    err = _table(f1, "clamp" if edge == "zero" else edge, np.array(tags), bo, bp)
    # a point anywhere in a block may see its neighbours' detail within its footprint
    err = maximum_filter(err, size=(1, 1, 1, 3, 3), mode="nearest")
    return AxisDetail(err, step)


def _distinct(f: np.ndarray) -> np.ndarray:
    """The distinct rows of f (rows, L), in their first order, told apart by two random
    projections (sorting whole rows, np.unique(axis=0), took a second per block of an
    8192-texel texture). Two rows that differ and still tie on both are all but
    impossible; it would only leave one of them out of the rows weighed."""
    if len(f) < 2:
        return f
    proj = np.random.default_rng(0).standard_normal((f.shape[1], 2)).astype(np.float32)
    key = f @ proj
    _, first = np.unique(key, axis=0, return_index=True)
    return f[np.sort(first)]


def _table(f1: np.ndarray, edge: str, tags=None, bo: int = 1, bp: int = 1) -> np.ndarray:
    """err (K, R, S, bo, bp) of the rows f1 (rows, L); tags: each row's block across."""
    L = f1.shape[1]
    tags = np.zeros(len(f1), int) if tags is None else tags
    err = np.zeros((len(KS), len(RATIOS), len(SCALES), bo, bp))
    top = max(2.0 * L, SCALES[0])  # beyond a couple of periods nothing changes
    levels: dict[float, list[int]] = {}
    for i, sc in enumerate(SCALES):
        if sc <= top:
            levels.setdefault(_density(sc), []).append(i)
    for U, idx in levels.items():
        pad = int(np.ceil((BLUR_BOXES * RATIOS[-1] + 1.0) * SCALES[idx[-1]] * U)) + 2
        f, a, b = _samples(f1, U, edge, pad)
        # the texel position of each sample, and so its block along
        x = (np.arange(f.shape[1]) - pad + 0.5) / U
        along = np.clip(np.floor(x * bp / L), 0, bp - 1).astype(int)[a:b]
        starts = np.r_[0, np.flatnonzero(np.diff(along)) + 1]
        present = along[starts]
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

        def peak(d: np.ndarray, a=a, b=b, starts=starts, present=present) -> np.ndarray:
            """(bo, bp) largest |d| per block."""
            m = np.maximum.reduceat(np.abs(d[:, a:b]), starts, axis=1)  # (rows, blocks present)
            out = np.zeros((bo, bp))
            for j in range(bo):
                sel = tags == j
                if sel.any():
                    out[j, present] = m[sel].max(axis=0)
            return out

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
                            blur = peak(uniform_filter1d(g, N, axis=1, mode="nearest") - ref)
                        prev = err[jk - 1, jr, i]
                        err[jk, jr, i] = blur + np.maximum(prev - blur, 0.0) / 4.0
                        continue
                    # K points at the centres of K equal parts of the box's window
                    offs = Counter(-(N // 2) + int((q + 0.5) * N / K) for q in range(K))
                    comb = np.zeros_like(g)
                    for o, c in offs.items():
                        comb += _shift(g, o) * np.float32(c / K)
                    err[jk, jr, i] = peak(comb - ref)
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


def _step_table() -> np.ndarray:
    """err of a unit step, scale-free: a step between two texels read at boxes 32 texels
    wide (its one-texel ramp is then a thirty-second of the box)."""
    f1 = np.zeros((1, 256), np.float32)
    f1[:, 128:] = 1.0
    t = _table(f1, "clamp")
    i = int(np.argmin(np.abs(SCALES - 32.0)))
    return np.repeat(t[:, :, i : i + 1], len(SCALES), axis=2)


_STEP = _step_table()

"""quality.sharpness: a texture's detail tables against direct computations on the
continuous (bilinear) image, and the cases whose answer is known exactly."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import uniform_filter1d

from tsuya.quality import sharpness as S


def _peak(axis: S.AxisDetail, k, b, sigma) -> float:
    """The largest error over every block of the texture (the tables are per block)."""
    bo, bp = axis.err.shape[3:]
    c = lambda n: (np.arange(n) + 0.5) / n
    across, along = np.meshgrid(c(bo), c(bp), indexing="ij")
    return float(axis.at(k, b, sigma, across, along).max())


def _line(values) -> np.ndarray:
    """A 1-row texture whose s axis is `values` (all four channels)."""
    v = np.asarray(values, np.float32)
    return np.repeat(v[None, :, None], 4, axis=2)


def test_constant_texture_has_no_detail():
    d = S.detail(np.full((8, 8, 4), 0.7, np.float32), "background")
    assert np.abs(d.s.err).max() < 1e-6 and np.abs(d.t.err).max() < 1e-6
    assert d.s.step.max() == d.t.step.max() == 0.0
    # as a highlight its border is a step of 0.7 to transparent, kept apart
    h = S.detail(np.full((8, 8, 4), 0.7, np.float32))
    np.testing.assert_allclose(h.s.step, 0.7)
    np.testing.assert_allclose(h.t.step, 0.7)
    assert np.abs(h.s.err).max() < 1e-6
    # ... and seen at the border's blocks only
    assert h.s.step_at(0.5, 0.01) == pytest.approx(0.7) and h.s.step_at(0.5, 0.5) == 0.0


def test_unit_step_errs_half_with_one_point_and_halves_with_each_doubling():
    # the step-to-transparent of an opaque highlight's border, scale-free
    for k, want in ((1, 0.5), (2, 0.25), (4, 0.125)):
        assert float(S.step_err(k, 0.0, 3.0)) == pytest.approx(want, abs=0.02)
    # a blur as wide as the box cannot match the box (three boxes are smoother than one)
    assert 0.05 < float(S.step_err(1, 1.0, 1.0)) < 0.5


def test_point_error_against_a_direct_computation():
    """K = 1, r = 0: max |f(x) - box_sigma f(x)| over the bilinear image, computed here at
    64 samples per texel, against the table."""
    rng = np.random.default_rng(1)
    vals = rng.uniform(size=40)
    d = S.detail(_line(vals), "background")
    U = 64
    x = (np.arange(40 * U) + 0.5) / U - 0.5
    f = np.interp(x, np.arange(40), vals, period=40)
    for sigma in (1.0, 2.0, 4.0):
        n = int(sigma * U) | 1
        want = np.abs(f - uniform_filter1d(f, n, mode="wrap")).max()
        got = _peak(d.s, 1, 0.0, sigma)
        assert got == pytest.approx(want, rel=0.12), sigma


def test_more_points_and_matching_blur_err_less():
    rng = np.random.default_rng(2)
    d = S.detail(rng.uniform(size=(16, 16, 4)).astype(np.float32))
    for sigma in (1.0, 4.0):
        e = [_peak(d.s, k, 0.0, sigma) for k in (1, 2, 4, 8, 16)]
        assert np.all(np.diff(e) <= 0), e
        assert e[-1] < 0.25 * e[0]
    # one point: a blur about half the box (three boxes of b have the spread of a box
    # of ~1.7 b) gets nearer the box than none does, a much wider one gets far from it
    point, half, wide = (_peak(d.s, 1, r * 4.0, 4.0) for r in (0.0, 0.5, 4.0))
    assert half < point and wide > half


def test_sharper_textures_have_more_detail_and_the_scale_matters():
    yy, xx = np.mgrid[0:64, 0:64]
    r = np.hypot(xx + 0.5 - 32, yy + 0.5 - 32) / 32
    soft = np.repeat(np.exp(-(r**2) / 0.1)[..., None], 4, -1).astype(np.float32)
    hard = np.repeat((r < 0.6)[..., None], 4, -1).astype(np.float32)
    ds, dh = S.detail(soft), S.detail(hard)
    for sigma in (0.5, 2.0, 8.0):
        assert _peak(dh.s, 1, 0, sigma) > 2 * _peak(ds.s, 1, 0, sigma)
    # below a texel the error of a one-texel edge shrinks with the box
    assert _peak(dh.s, 1, 0, 0.1) < 0.3 * _peak(dh.s, 1, 0, 1.0)
    # and the detail is where the edge is: none in the hard disc's flat middle and corners
    mid = lambda a, x, y: float(a.at(1, 0, 1.0, y, x))
    assert mid(dh.s, 0.02, 0.02) < 1e-6
    # a block reads its neighbours' detail: a disc whose edge lies beyond them leaves none
    yy, xx = np.mgrid[0:128, 0:128]
    small = np.repeat((np.hypot(xx + 0.5 - 64, yy + 0.5 - 64) < 50)[..., None], 4, -1)
    assert mid(S.detail(small.astype(np.float32)).s, 0.5, 0.5) < 1e-6
    assert mid(dh.s, 0.2, 0.5) > 0.05  # the edge at r = 0.6 crosses s = 0.2 at t = 0.5


def test_whole_turn_wraps_and_cache():
    band = np.zeros((8, 16, 4), np.float32)
    band[:, :8] = 1.0  # the left half lit: a step inside, and one where the edges meet
    a = S.detail(band)
    b = S.detail(band, whole_turn=True)
    assert a.s.step.max() == 1.0 and b.s.step.max() == 0.0  # a whole turn has no border in s
    assert float(b.s.at(1, 0, 1.0, 0.5, 0.99)) > 0.3  # ... but its edges meet in a step
    assert S.detail(band, whole_turn=True) is b  # cached by the texture's bytes


def test_every_distinct_line_can_be_kept():
    """Lines equal in every channel are one line; a block of few distinct lines keeps each
    (their channels are not counted as more lines), so no edge in it goes unread."""
    img = np.zeros((64, 64, 4), np.float32)
    img[0::2, 10:] = 1.0  # two distinct lines taking turns, an edge each, 4 channels
    img[1::2, 40:] = 1.0
    e = S.detail(img).s.err[0, 0, 1, 0]  # k = 1, no blur, a 1-texel box, along the blocks
    assert e[10 * 8 // 64] > 0.05 and e[40 * 8 // 64] > 0.05

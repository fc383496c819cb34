"""Tests for tsuya.method.keys: periodic key curves and the highlight path (u, v)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

from tsuya.method.angles import wrap
from tsuya.method.keys import Curve, HighlightPath, KeyConflict

SEED = 7310


def _random_keys(rng, n, spread=1.0):
    x = np.sort(rng.choice(np.arange(-180, 180, 0.5), size=n, replace=False))
    y = rng.uniform(0.0, spread, n)
    return x, y


def _path(dry, u, drx=None, v=None, **kw):
    drx = dry if drx is None else drx
    v = [0.5] * len(u) if v is None else v
    return HighlightPath(dry=dry, u=u, drx=drx, v=v, **kw)


# ----------------------------------------------------------------- step


def test_step_holds_last_key_cyclically():
    c = Curve([0.0, -90.0, 90.0], [0.2, 0.1, 0.3], mode="step")  # unsorted on purpose
    cases = {
        -90.0: 0.1,
        -45.0: 0.1,
        -1e-9: 0.1,
        0.0: 0.2,
        45.0: 0.2,
        89.999: 0.2,
        90.0: 0.3,
        179.999: 0.3,
        180.0: 0.3,
        -180.0: 0.3,
        -90.0001: 0.3,
        270.0: 0.1,
        -270.0: 0.3,
    }
    for a, want in cases.items():
        assert c(a) == want, a
    got = c(np.array(list(cases)))
    np.testing.assert_array_equal(got, list(cases.values()))


def test_step_before_first_key_holds_last_key():
    # Keys only in the positive half: everything before the first key holds the last.
    c = Curve([10.0, 50.0], [0.4, 0.6], mode="step")
    for a in (-180.0, -90.0, 0.0, 9.9999):
        assert c(a) == 0.6
    assert c(10.0) == 0.4 and c(49.0) == 0.4 and c(50.0) == 0.6 and c(179.0) == 0.6


def test_step_u_path():
    p = _path([-90.0, 90.0], [0.25, 0.75], mode="step")
    assert p.at(0.0, 0.0)[0] == 0.25
    assert p.at(0.0, 120.0)[0] == 0.75
    assert p.at(0.0, -120.0)[0] == 0.75


# ----------------------------------------------------------------- linear


def test_linear_values_and_closing_segment():
    c = Curve([-90.0, 0.0, 90.0], [0.1, 0.2, 0.4], mode="linear")
    assert c(-90.0) == pytest.approx(0.1, abs=1e-15)
    assert c(-45.0) == pytest.approx(0.15, abs=1e-15)
    assert c(45.0) == pytest.approx(0.3, abs=1e-15)
    assert c(90.0) == pytest.approx(0.4, abs=1e-15)
    # Closing segment 90 -> 270 (= -90): 0.4 -> 0.1, value not periodic.
    assert c(180.0) == pytest.approx(0.25, abs=1e-15)
    assert c(-180.0) == pytest.approx(0.25, abs=1e-15)
    assert c(135.0) == pytest.approx(0.325, abs=1e-15)
    assert c(-135.0) == pytest.approx(0.175, abs=1e-15)


# ----------------------------------------------------------------- periodicity


@pytest.mark.parametrize("mode", ["step", "linear", "smooth"])
@pytest.mark.parametrize("periodic_value", [False, True])
def test_periodic_in_angle(mode, periodic_value):
    rng = np.random.default_rng(SEED)
    x, y = _random_keys(rng, 9, spread=2.0)
    c = Curve(x, y, mode=mode, periodic_value=periodic_value)
    a = rng.uniform(-180, 180, 2000)
    # Avoid sampling within rounding of a key for step (a jump there).
    a = a[np.min(np.abs(wrap(a[:, None] - x[None, :])), axis=1) > 1e-6]
    for k in (-2, -1, 1, 3):
        np.testing.assert_allclose(c(a + 360.0 * k), c(a), atol=1e-10)


def test_smooth_passes_through_keys():
    rng = np.random.default_rng(SEED + 1)
    x, y = _random_keys(rng, 8)
    c = Curve(x, y, mode="smooth")
    np.testing.assert_allclose(c(x), y, atol=1e-14)
    np.testing.assert_allclose(c(x + 360.0), y, atol=1e-12)


# ----------------------------------------------------------------- smooth: monotone, PCHIP


@pytest.mark.parametrize("trial", range(20))
def test_smooth_never_overshoots(trial):
    rng = np.random.default_rng(SEED + 100 + trial)
    n = int(rng.integers(2, 12))
    x, y = _random_keys(rng, n)
    if trial % 3 == 0:
        y = np.round(y * 3) / 3  # plateaus: equal neighbours must stay flat
    c = Curve(x, y, mode="smooth")
    X = np.append(x, x[0] + 360.0)
    Y = np.append(y, y[0])
    s = np.linspace(0.0, 1.0, 401)
    for i in range(n):
        t = X[i] + s * (X[i + 1] - X[i])
        val = c(t)
        lo, hi = min(Y[i], Y[i + 1]), max(Y[i], Y[i + 1])
        assert np.all(np.isfinite(val))
        assert val.min() >= lo - 1e-12, (i, val.min(), lo)
        assert val.max() <= hi + 1e-12, (i, val.max(), hi)
        # Monotone within each segment.
        dv = np.diff(val)
        if Y[i + 1] >= Y[i]:
            assert dv.min() >= -1e-12
        else:
            assert dv.max() <= 1e-12


def test_smooth_v_stays_in_key_range_with_overshoot_prone_keys():
    # A sharp step: a natural cubic spline would overshoot here.
    drx = [-60.0, -50.0, 0.0, 10.0, 20.0]
    v = [0.3, 0.3, 0.7, 0.7, 0.3]
    p = HighlightPath(dry=drx, u=[0.5] * 5, drx=drx, v=v, mode="smooth")
    a = np.linspace(-180, 180, 20001)
    _, vv = p.at(a, np.zeros_like(a))
    assert vv.min() >= 0.3 - 1e-12 and vv.max() <= 0.7 + 1e-12
    # Between the two equal keys it is flat.
    seg = np.linspace(-60, -50, 101)
    np.testing.assert_allclose(p.at(seg, 0.0 * seg)[1], 0.3, atol=1e-12)


@pytest.mark.parametrize("trial", range(10))
@pytest.mark.parametrize("periodic_value", [False, True])
def test_smooth_matches_scipy_pchip_on_unrolled_extension(trial, periodic_value):
    rng = np.random.default_rng(SEED + 200 + trial)
    n = int(rng.integers(3, 10))
    x = np.sort(rng.choice(np.arange(-180, 180, 0.25), size=n, replace=False))
    if periodic_value:
        y = 0.3 + np.cumsum(rng.uniform(-0.3, 0.45, n))  # u may pass over the edge
    else:
        y = rng.uniform(0.0, 1.0, n)
    c = Curve(x, y, mode="smooth", periodic_value=periodic_value)
    offset = np.round(y[-1] - y[0]) if periodic_value else 0.0
    X = np.concatenate([x - 360.0, x, x + 360.0])
    Y = np.concatenate([y - offset, y, y + offset])
    ref = PchipInterpolator(X, Y)
    t = np.linspace(x[0], x[0] + 360.0, 3001)[:-1]
    np.testing.assert_allclose(c(t), ref(t), atol=1e-12, rtol=0)
    if periodic_value:
        # Through the path: u is the same modulo 1.
        p = HighlightPath(dry=x, u=y, drx=x, v=np.full(n, 0.5), mode="smooth")
        u, _ = p.at(np.zeros_like(t), t)
        diff = np.mod(u - ref(t) + 0.5, 1.0) - 0.5
        assert np.max(np.abs(diff)) < 1e-12


def test_smooth_u_never_swings_back():
    # Increasing u keys (crossing the edge): the unrolled u is monotone everywhere.
    dry = [-120.0, -30.0, 0.0, 60.0]
    u = [0.7, 0.8, 1.05, 1.3]  # closing: 1.3 -> 0.7 + round(0.6) = 1.7
    c = Curve(dry, u, mode="smooth", periodic_value=True)
    t = np.linspace(-120.0, 240.0, 5001)[:-1]  # 240 itself wraps back to -120
    val = c(t)
    assert np.all(np.diff(val) >= -1e-12)
    assert val[-1] == pytest.approx(1.7, abs=1e-3) and val[-1] < 1.7
    assert c(240.0) == pytest.approx(0.7, abs=1e-12)


# ----------------------------------------------------------------- u over the edge


@pytest.mark.parametrize("mode", ["linear", "smooth"])
def test_u_passes_over_the_edge(mode):
    p = _path([-30.0, 30.0], [0.95, 1.05], mode=mode)
    a = np.linspace(-30.0, 30.0, 601)
    u, _ = p.at(np.zeros_like(a), a)
    assert np.all(u >= 0.0) and np.all(u < 1.0)
    # Continuous on the circle, never going the long way (no |jump| near 0.5).
    du = np.mod(np.diff(u) + 0.5, 1.0) - 0.5
    assert np.max(np.abs(du)) < 0.01
    assert np.all(du >= -1e-15)  # moves forward across the edge
    if mode == "linear":
        assert p.at(0.0, 0.0)[0] == pytest.approx(0.0, abs=1e-12)
        assert p.at(0.0, 15.0)[0] == pytest.approx(0.025, abs=1e-12)
        assert p.at(0.0, -15.0)[0] == pytest.approx(0.975, abs=1e-12)
    assert p.at(0.0, 30.0)[0] == pytest.approx(0.05, abs=1e-12)


def test_u_result_is_in_half_open_unit_interval():
    # Values that land on -tiny must not come back as 1.0.
    p = _path([0.0, 180.0], [0.0, -1e-17], mode="linear")
    u, _ = p.at(0.0, 90.0)
    assert 0.0 <= u < 1.0
    rng = np.random.default_rng(SEED + 3)
    x, y = _random_keys(rng, 12, spread=5.0)
    p = _path(x, y - 2.5, mode="smooth")
    a = rng.uniform(-720, 720, 20000)
    u, _ = p.at(np.zeros_like(a), a)
    assert u.min() >= 0.0 and u.max() < 1.0


@pytest.mark.parametrize("mode", ["linear", "smooth"])
def test_closing_segment_crosses_edge_the_short_way(mode):
    # 0.9 -> 0.1: the short way is forward over the edge (0.9 -> 1.1).
    p = _path([-90.0, 90.0], [0.1, 0.9], mode=mode)
    a = np.linspace(90.0, 270.0, 721)
    u, _ = p.at(np.zeros_like(a), a)
    du = np.mod(np.diff(u) + 0.5, 1.0) - 0.5
    assert np.all(du >= -1e-15) and np.max(np.abs(du)) < 0.01
    # Total travel over the closing segment is +0.2, not -0.8.
    assert np.sum(du) == pytest.approx(0.2, abs=1e-9)
    assert p.at(0.0, 180.0)[0] == pytest.approx(0.0, abs=1e-12)
    if mode == "linear":
        assert p.at(0.0, 135.0)[0] == pytest.approx(0.95, abs=1e-12)
        assert p.at(0.0, -135.0)[0] == pytest.approx(0.05, abs=1e-12)


@pytest.mark.parametrize("mode", ["linear", "smooth"])
def test_closing_segment_without_crossing(mode):
    p = _path([-90.0, 90.0], [0.3, 0.6], mode=mode)
    a = np.linspace(90.0, 270.0, 721)
    u, _ = p.at(np.zeros_like(a), a)
    assert u.min() >= 0.3 - 1e-12 and u.max() <= 0.6 + 1e-12
    assert np.sum(np.diff(u)) == pytest.approx(-0.3, abs=1e-9)
    assert p.at(0.0, 180.0)[0] == pytest.approx(0.45, abs=1e-12)


def test_closing_segment_after_several_turns():
    # Keys that wind 1.7 forward: the closing segment goes 1.9 -> 2.2 (+0.3), not back 1.7.
    c = Curve([-90.0, 90.0], [0.2, 1.9], mode="linear", periodic_value=True)
    assert c(180.0) == pytest.approx(2.05, abs=1e-12)
    p = _path([-90.0, 90.0], [0.2, 1.9], mode="linear")
    assert p.at(0.0, 180.0)[0] == pytest.approx(0.05, abs=1e-12)
    # Without periodic values the closing segment returns to the first value.
    c = Curve([-90.0, 90.0], [0.2, 1.9], mode="linear", periodic_value=False)
    assert c(180.0) == pytest.approx(1.05, abs=1e-12)


# ----------------------------------------------------------------- v, single key, no keys


@pytest.mark.parametrize("mode", ["step", "linear", "smooth"])
def test_v_clamped_to_v_range(mode):
    drx = [-90.0, 0.0, 90.0]
    p = HighlightPath(
        dry=[0.0, 1.0, 2.0],
        u=[0.5, 0.5, 0.5],
        drx=drx,
        v=[0.1, 0.9, 0.5],
        mode=mode,
        v_range=(0.3, 0.6),
    )
    assert p.at(-90.0, 0.0)[1] == 0.3
    assert p.at(0.0, 0.0)[1] == 0.6
    assert p.at(90.0, 0.0)[1] == pytest.approx(0.5, abs=1e-15)
    a = np.linspace(-180, 180, 3601)
    _, v = p.at(a, np.zeros_like(a))
    assert v.min() == 0.3 and v.max() == 0.6


def test_v_range_must_be_ordered():
    with pytest.raises(ValueError):
        HighlightPath([0.0], [0.5], [0.0], [0.5], v_range=(0.6, 0.3))


@pytest.mark.parametrize("mode", ["step", "linear", "smooth"])
def test_single_key_constant(mode):
    p = HighlightPath(dry=[40.0], u=[1.25], drx=[-10.0], v=[0.35], mode=mode)
    for drx, dry in [(0.0, 0.0), (-10.0, 40.0), (170.0, -179.0), (1e3, -1e3)]:
        assert p.at(drx, dry) == (pytest.approx(0.25), pytest.approx(0.35))
    u, v = p.at(np.linspace(-180, 180, 7), np.linspace(-90, 90, 7))
    np.testing.assert_allclose(u, 0.25, atol=1e-15)
    np.testing.assert_allclose(v, 0.35, atol=1e-15)


def test_no_keys_fixed_position():
    p = HighlightPath(dry=[], u=[], drx=[], v=[], fixed=(0.7, 0.2))
    assert p.n == 0
    assert p.at(0.0, 0.0) == (0.7, 0.2)
    assert p.at(33.0, -120.0) == (0.7, 0.2)
    u, v = p.at(np.zeros((2, 3)), np.ones((2, 3)))
    assert u.shape == (2, 3) and v.shape == (2, 3)
    np.testing.assert_array_equal(u, 0.7)
    np.testing.assert_array_equal(v, 0.2)
    with pytest.raises(ValueError):
        Curve([], [])(0.0)


# ----------------------------------------------------------------- duplicates


def test_same_angle_different_values_conflict_names_both():
    with pytest.raises(KeyConflict) as ei:
        HighlightPath(
            dry=[10.0, 50.0, 10.0],
            u=[0.2, 0.4, 0.3],
            drx=[0.0, 1.0, 2.0],
            v=[0.5, 0.5, 0.5],
            labels=["keys[0]", "keys[1]", "keys[2]"],
        )
    e = ei.value
    assert isinstance(e, ValueError)
    assert set(e.labels) == {"keys[0]", "keys[2]"}
    assert "keys[0]" in str(e) and "keys[2]" in str(e)
    assert "keys[1]" not in str(e)


def test_conflict_on_v_curve_names_both():
    with pytest.raises(KeyConflict) as ei:
        HighlightPath(
            dry=[0.0, 90.0],
            u=[0.5, 0.6],
            drx=[-30.0, -30.0],
            v=[0.3, 0.4],
            labels=["first", "second"],
        )
    assert set(ei.value.labels) == {"first", "second"}
    assert "first" in str(ei.value) and "second" in str(ei.value)


def test_equal_values_merge():
    c = Curve([10.0, 10.0, 50.0, 10.0 + 1e-12], [0.3, 0.3, 0.6, 0.3], mode="linear")
    assert len(c.x) == 2
    np.testing.assert_allclose(c.x, [10.0, 50.0])
    assert c(30.0) == pytest.approx(0.45, abs=1e-12)


@pytest.mark.parametrize(
    "a, b", [(-180.0, 180.0), (180.0, -180.0), (540.0, -180.0), (-180.0, 180.0 - 1e-12)]
)
def test_minus_180_and_180_are_one_key(a, b):
    c = Curve([a, 0.0, b], [0.3, 0.6, 0.3], mode="linear")
    assert len(c.x) == 2
    assert c(-90.0) == pytest.approx(0.45, abs=1e-9)
    with pytest.raises(KeyConflict) as ei:
        Curve([a, 0.0, b], [0.3, 0.6, 0.4], labels=["ka", "k0", "kb"])
    assert set(ei.value.labels) == {"ka", "kb"}
    assert "ka" in str(ei.value) and "kb" in str(ei.value)


@pytest.mark.parametrize("mode", ["step", "linear", "smooth"])
def test_keys_a_thousandth_of_a_degree_apart(mode):
    c = Curve([0.0, 0.001, 120.0], [0.2, 0.8, 0.5], mode=mode)
    assert len(c.x) == 3
    assert c(0.0) == pytest.approx(0.2, abs=1e-12)
    assert c(0.001) == pytest.approx(0.8, abs=1e-12)
    t = np.linspace(-1e-4, 0.0011, 1001)
    val = c(t)
    assert np.all(np.isfinite(val))
    assert val.min() >= 0.2 - 1e-12 and val.max() <= 0.8 + 1e-12
    if mode == "linear":
        assert c(0.0005) == pytest.approx(0.5, abs=1e-9)
    # And the whole circle stays bounded by the key values.
    a = np.linspace(-180, 180, 10001)
    val = c(a)
    assert np.all(np.isfinite(val)) and val.min() >= 0.2 - 1e-12 and val.max() <= 0.8 + 1e-12


# ----------------------------------------------------------------- scale, bad input


@pytest.mark.parametrize("mode", ["step", "linear", "smooth"])
def test_ten_thousand_random_keys_vectorised(mode):
    rng = np.random.default_rng(SEED + 5)
    n = 10_000
    dry = rng.uniform(-180, 180, n)
    drx = rng.uniform(-180, 180, n)
    u = rng.uniform(0, 1, n)
    v = rng.uniform(0.2, 0.8, n)
    a = rng.uniform(-400, 400, (2, 100_000))
    t0 = time.perf_counter()
    p = HighlightPath(dry=dry, u=u, drx=drx, v=v, mode=mode)
    uu, vv = p.at(a[0], a[1])
    elapsed = time.perf_counter() - t0
    assert uu.shape == (100_000,) and vv.shape == (100_000,)
    assert np.all(np.isfinite(uu)) and np.all(np.isfinite(vv))
    assert uu.min() >= 0.0 and uu.max() < 1.0
    assert vv.min() >= 0.2 - 1e-12 and vv.max() <= 0.8 + 1e-12
    assert elapsed < 1.5


@pytest.mark.parametrize(
    "x, y",
    [
        ([0.0, np.nan], [0.1, 0.2]),
        ([0.0, 10.0], [0.1, np.nan]),
        ([np.inf, 10.0], [0.1, 0.2]),
        ([0.0, 10.0], [-np.inf, 0.2]),
    ],
)
def test_non_finite_key_is_value_error(x, y):
    with pytest.raises(ValueError):
        Curve(x, y)
    with pytest.raises(ValueError):
        HighlightPath(dry=x, u=y, drx=[0.0, 1.0], v=[0.5, 0.5])


def test_bad_mode_and_length_mismatch():
    with pytest.raises(ValueError, match="interpolation"):
        Curve([0.0], [0.5], mode="cubic")
    with pytest.raises(ValueError):
        Curve([0.0, 1.0], [0.5])


# ----------------------------------------------------------------- footprint shape channels


def _shaped(mode="linear", **channels):
    """A path with u, v keys at dry -90 / 90 and the given shape channels."""
    return HighlightPath([-90.0, 90.0], [0.4, 0.6], [0.0, 10.0], [0.5, 0.5], mode, **channels)


def test_keys_without_shape_channels_place_as_before():
    p = _path([-90.0, 90.0], [0.4, 0.6])
    assert not p.shaped and not p.turns
    for dry in (-120.0, -90.0, 0.0, 45.0, 179.0):
        pl = p.placement(0.0, dry)
        assert (pl.u, pl.v) == p.at(0.0, dry)
        assert (pl.scale, pl.rotation, pl.opacity) == ((1.0, 1.0), 0.0, 1.0)
        assert not pl.turned and pl.footprint((0.3, 0.1)) == (0.3, 0.1)


@pytest.mark.parametrize("mode", ["step", "linear", "smooth"])
def test_scale_and_opacity_follow_dry_and_stay_in_range(mode):
    p = _shaped(
        mode,
        scale=([-90.0, 0.0, 90.0], [[1.0, 2.0], [0.5, 0.01], [100.0, 1.0]], ["k0", "k1", "k2"]),
        opacity=([-90.0, 90.0], [0.0, 1.0], ["k0", "k2"]),
    )
    assert p.shaped and p.turns
    pl = p.placement(33.0, -90.0)  # drx is not what they follow
    assert pl.scale == (1.0, 2.0) and pl.opacity == 0.0
    assert p.placement(0.0, 0.0).scale == pytest.approx((0.5, 0.01))
    for dry in np.linspace(-180.0, 180.0, 721):
        pl = p.placement(0.0, float(dry))
        assert min(pl.scale) >= 0.01 and max(pl.scale) <= 100.0
        assert 0.0 <= pl.opacity <= 1.0
    if mode == "linear":
        assert p.placement(0.0, 0.0).opacity == pytest.approx(0.5)
        assert p.placement(0.0, 45.0).scale == pytest.approx((50.25, 0.505))


def test_scaled_footprint_is_capped_at_one_turn():
    p = _shaped(scale=([0.0], [[20.0, 0.5]], ["k0"]))
    pl = p.placement(0.0, 12.0)
    assert pl.footprint((0.2, 0.1)) == (1.0, pytest.approx(0.05))
    assert not pl.turned  # scale alone changes only the footprint's size


@pytest.mark.parametrize("mode", ["linear", "smooth"])
def test_rotation_is_periodic_like_u(mode):
    """As u: consecutive keys interpolate the values as written, the closing segment goes
    the shorter way round, the result is wrapped to [-180, 180)."""
    p = _shaped(mode, rotation=([-90.0, 90.0], [170.0, 190.0], ["k0", "k1"]))
    assert p.turns
    assert abs(abs(p.placement(0.0, 0.0).rotation) - 180.0) < 1e-9  # 180, wrapped
    rots = np.array([p.placement(0.0, float(a)).rotation for a in np.linspace(-180, 180, 361)])
    assert np.all((rots >= -180.0) & (rots < 180.0))
    assert np.all(np.abs(np.abs(rots) - 180.0) <= 10.0 + 1e-9)  # never far from 180
    # written 170 -> -170: the segment between the keys goes through 0, as written ...
    q = _shaped(mode, rotation=([-90.0, 90.0], [170.0, -170.0], ["k0", "k1"]))
    assert abs(q.placement(0.0, 0.0).rotation) < 1e-9
    # ... and the closing one (90 -> 270) the short way, through 180
    assert abs(abs(q.placement(0.0, 180.0).rotation) - 180.0) < 1e-9
    back = [abs(q.placement(0.0, float(a)).rotation) for a in np.linspace(90, 270, 37)]
    assert min(back) >= 170.0 - 1e-9


def test_shape_channels_use_only_the_keys_that_set_them():
    # only one key has an opacity: constant; no key has a rotation: 0
    p = _shaped(opacity=([90.0], [0.25], ["keys[1]"]))
    for dry in (-170.0, -90.0, 0.0, 90.0):
        pl = p.placement(0.0, dry)
        assert pl.opacity == 0.25 and pl.rotation == 0.0 and pl.scale == (1.0, 1.0)


def test_shape_by_drx():
    p = _shaped(shape_by="drx", opacity=([-40.0, 40.0], [0.2, 0.6], ["k0", "k1"]))
    assert p.placement(0.0, 77.0).opacity == pytest.approx(0.4)
    assert p.placement(-40.0, -150.0).opacity == pytest.approx(0.2)
    with pytest.raises(ValueError, match="shape_by"):
        _shaped(shape_by="ry")


def test_shape_conflict_names_both_keys():
    with pytest.raises(KeyConflict) as e:
        _shaped(rotation=([10.0, 10.0], [5.0, 15.0], ["keys[2]", "keys[5]"]))
    assert e.value.labels == ("keys[2]", "keys[5]")
    assert "rotation=5" in str(e.value) and "rotation=15" in str(e.value)


def test_min_scale_is_the_smallest_factor_reached():
    assert _path([0.0], [0.5]).min_scale() == 1.0
    p = _shaped("smooth", scale=([-90.0, 0.0, 90.0], [[1.0, 2.0], [0.5, 0.8], [3.0, 0.3]],
                                 ["k0", "k1", "k2"]))  # fmt: skip
    assert p.min_scale() == 0.3
    reached = min(min(p.placement(0.0, float(a)).scale) for a in np.linspace(-180, 180, 1441))
    assert reached == pytest.approx(0.3)

"""Tests for tsuya.method.angles: dir(rx, ry), rotation, angles(), wrap(), relative()."""

from __future__ import annotations

import numpy as np
import pytest

from tsuya.method.angles import POLE_EPS, angles, direction, relative, rot_x, rot_y, rotation, wrap

RNG_SEED = 20240611


def _dir_formula(rx, ry):
    a, b = np.radians(rx), np.radians(ry)
    return np.array([np.cos(a) * np.sin(b), -np.sin(a), np.cos(a) * np.cos(b)])


# ----------------------------------------------------------------- direction


@pytest.mark.parametrize(
    "rx, ry, expected",
    [
        (0.0, 0.0, (0.0, 0.0, 1.0)),
        (0.0, 90.0, (1.0, 0.0, 0.0)),
        (0.0, -90.0, (-1.0, 0.0, 0.0)),
        (0.0, 180.0, (0.0, 0.0, -1.0)),
        (90.0, 0.0, (0.0, -1.0, 0.0)),
        (-90.0, 0.0, (0.0, 1.0, 0.0)),
        (30.0, 0.0, (0.0, -0.5, np.sqrt(3) / 2)),
    ],
)
def test_direction_known_values(rx, ry, expected):
    np.testing.assert_allclose(direction(rx, ry), expected, atol=1e-15)


def test_direction_matches_formula_over_sweep():
    rng = np.random.default_rng(RNG_SEED)
    rx = rng.uniform(-180, 180, 500)
    ry = rng.uniform(-720, 720, 500)
    got = direction(rx, ry)
    assert got.shape == (500, 3)
    assert got.dtype == np.float64
    want = np.stack([_dir_formula(a, b) for a, b in zip(rx, ry)])
    np.testing.assert_allclose(got, want, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1.0, atol=1e-15)


def test_direction_broadcasts():
    got = direction(np.array([[10.0], [20.0]]), np.array([0.0, 45.0, 90.0]))
    assert got.shape == (2, 3, 3)
    np.testing.assert_allclose(got[1, 2], _dir_formula(20.0, 90.0), atol=1e-15)


@pytest.mark.parametrize("rx", [1e-6, 5.0, 30.0, 89.0])
def test_positive_rx_tilts_toward_minus_y(rx):
    for ry in (-170.0, 0.0, 60.0):
        assert direction(rx, ry)[1] < 0.0
        assert direction(-rx, ry)[1] > 0.0
        # Same tilt as the formula: y = -sin(rx).
        assert direction(rx, ry)[1] == pytest.approx(-np.sin(np.radians(rx)), abs=1e-15)


def test_rot_matrices_are_right_handed():
    # Right-handed rotation about +X by +90 takes +Y to +Z; about +Y by +90 takes +Z to +X.
    np.testing.assert_allclose(rot_x(90.0) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rot_y(90.0) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    # So rot_x(+rx) takes +Z toward -Y, which is why rx > 0 tilts down.
    np.testing.assert_allclose(rot_x(90.0) @ [0, 0, 1], [0, -1, 0], atol=1e-15)


def test_rotation_maps_z_to_direction():
    rng = np.random.default_rng(RNG_SEED + 1)
    for rx, ry in rng.uniform(-180, 180, (200, 2)):
        R = rotation(rx, ry)
        np.testing.assert_allclose(R @ np.array([0.0, 0.0, 1.0]), direction(rx, ry), atol=1e-14)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)
        np.testing.assert_allclose(R, rot_y(ry) @ rot_x(rx), atol=0)


# ----------------------------------------------------------------- angles()


def test_round_trip_direction_angles_direction():
    rng = np.random.default_rng(RNG_SEED + 2)
    rx = np.concatenate(
        [
            rng.uniform(-90, 90, 2000),
            rng.uniform(89.9, 89.99, 100),
            rng.uniform(-89.99, -89.9, 100),
            [89.99, -89.99, 89.95, -89.95, 0.0],
        ]
    )
    ry = rng.uniform(-180, 180, rx.size)
    for a, b in zip(rx, ry):
        d = direction(a, b)
        ra, rb = angles(d)
        np.testing.assert_allclose(direction(ra, rb), d, atol=1e-12)
        assert ra == pytest.approx(a, abs=1e-8)
        # ry comes back in (-180, 180], the same angle modulo 360.
        assert -180.0 <= rb <= 180.0
        assert abs(wrap(rb - b)) < 1e-6


def test_angles_normalises_and_matches_formula():
    d = np.array([3.0, -4.0, 12.0])  # |d| = 13
    rx, ry = angles(d)
    assert rx == pytest.approx(np.degrees(np.arcsin(4.0 / 13.0)), abs=1e-12)
    assert ry == pytest.approx(np.degrees(np.arctan2(3.0, 12.0)), abs=1e-12)
    assert rx > 0  # d.y < 0: tilted down, so rx > 0


@pytest.mark.parametrize("y, rx_expected", [(1.0, -90.0), (-1.0, 90.0)])
def test_pole_keeps_prev_ry_else_zero(y, rx_expected):
    d = np.array([0.0, y, 0.0])
    assert angles(d) == (rx_expected, 0.0)
    assert angles(d, prev_ry=37.5) == (rx_expected, 37.5)
    assert angles(d, prev_ry=-120.0)[1] == -120.0
    # Within 1e-9 of the pole (after normalisation) still counts as the pole.
    eps = 0.5e-9
    d2 = np.array([np.sqrt(1 - (1 - eps) ** 2), y * (1 - eps), 0.0])
    assert abs(abs(d2[1] / np.linalg.norm(d2)) - 1.0) <= POLE_EPS
    assert angles(d2, prev_ry=12.0)[1] == 12.0
    assert angles(d2)[1] == 0.0


def test_just_outside_pole_computes_ry():
    # |d.y| = 1 - 1e-6: not a pole, ry = atan2(d.x, d.z) whatever prev_ry is.
    y = 1.0 - 1e-6
    r = np.sqrt(1 - y * y)
    d = np.array([r * np.sin(np.radians(70.0)), y, r * np.cos(np.radians(70.0))])
    rx, ry = angles(d, prev_ry=-33.0)
    assert ry == pytest.approx(70.0, abs=1e-6)
    assert rx == pytest.approx(-np.degrees(np.arcsin(y)), abs=1e-9)


@pytest.mark.parametrize("bad", [[0.0, 0.0, 0.0], [np.nan, 0.0, 1.0], [np.inf, 0.0, 1.0]])
def test_angles_rejects_degenerate(bad):
    with pytest.raises(ValueError):
        angles(np.array(bad))


# ----------------------------------------------------------------- wrap()


@pytest.mark.parametrize(
    "a, expected",
    [
        (0.0, 0.0),
        (180.0, -180.0),
        (-180.0, -180.0),
        (540.0, -180.0),
        (-540.0, -180.0),
        (360.0, 0.0),
        (-360.0, 0.0),
        (179.9999, 179.9999),
        (-179.9999, -179.9999),
        (190.0, -170.0),
        (-190.0, 170.0),
        (720.0 + 45.0, 45.0),
        (-1e-300, -1e-300),
    ],
)
def test_wrap_values(a, expected):
    got = wrap(a)
    assert isinstance(got, float)
    assert got == pytest.approx(expected, abs=1e-9)
    assert -180.0 <= got < 180.0


def test_wrap_floating_edges_stay_in_range():
    near = np.array(
        [
            np.nextafter(180.0, 0.0),
            np.nextafter(-180.0, 0.0),
            np.nextafter(-180.0, -400.0),
            179.99999999999997,
            -180.0 - 1e-14,
            180.0 + 1e-13,
            540.0 - 1e-13,
            -1e-17,
            1e-17,
            1e16 + 0.5,
            1e20,
            -1e20,
        ]
    )
    got = wrap(near)
    assert isinstance(got, np.ndarray) and got.shape == near.shape
    assert np.all(got >= -180.0) and np.all(got < 180.0)
    # Just below 180 stays just below 180 (or lands on -180, the same angle);
    # just below -180 goes to just below 180.
    assert got[0] == pytest.approx(180.0, abs=1e-12) or got[0] == -180.0
    assert got[2] == pytest.approx(180.0, abs=1e-12) or got[2] == -180.0
    assert got[1] == pytest.approx(-180.0, abs=1e-12)
    assert got[7] == -1e-17 and got[8] == 1e-17


def test_wrap_sweep_is_congruent_and_in_range():
    rng = np.random.default_rng(RNG_SEED + 3)
    a = np.concatenate([rng.uniform(-1e4, 1e4, 5000), np.arange(-1080, 1081, 90.0)])
    w = wrap(a)
    assert np.all(w >= -180.0) and np.all(w < 180.0)
    k = (a - w) / 360.0
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    # Idempotent.
    np.testing.assert_array_equal(wrap(w), w)


# ----------------------------------------------------------------- relative()


def test_relative_wraps_both_components():
    assert relative((0.0, 0.0), (-30.0, 30.0)) == (-30.0, 30.0)
    drx, dry = relative((-100.0, -170.0), (100.0, 170.0))  # 200, 340
    assert (drx, dry) == (pytest.approx(-160.0), pytest.approx(-20.0))
    drx, dry = relative((100.0, 170.0), (-100.0, -170.0))  # -200, -340
    assert (drx, dry) == (pytest.approx(160.0), pytest.approx(20.0))
    # Exactly half a turn apart is -180 on both.
    assert relative((0.0, 0.0), (180.0, -180.0)) == (-180.0, -180.0)


def test_relative_sweep():
    rng = np.random.default_rng(RNG_SEED + 4)
    for vx, vy, lx, ly in rng.uniform(-720, 720, (300, 4)):
        drx, dry = relative((vx, vy), (lx, ly))
        for d, raw in ((drx, lx - vx), (dry, ly - vy)):
            assert -180.0 <= d < 180.0
            k = (raw - d) / 360.0
            assert k == pytest.approx(round(k), abs=1e-9)

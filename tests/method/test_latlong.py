"""Tests for tsuya.method.latlong: the lat-long mapping, sampling and compositing."""

from __future__ import annotations

import numpy as np
import pytest

from tsuya.method.angles import direction
from tsuya.method.latlong import (
    Environment,
    bilinear,
    from_latlong,
    highlight,
    over,
    to_latlong,
)

SEED = 4242
CLEAR = np.zeros(4)


def _blob(n=9, color=(1.0, 0.5, 0.25)):
    """(n, n, 4) premultiplied highlight: a soft disc, its centre texel a known colour."""
    c = (n - 1) / 2
    yy, xx = np.mgrid[0:n, 0:n]
    r = np.hypot(xx - c, yy - c) / (n / 2)
    a = np.clip(1.0 - r, 0.0, 1.0)
    img = np.zeros((n, n, 4))
    img[..., :3] = np.asarray(color) * a[..., None]
    img[..., 3] = a
    return img


# ----------------------------------------------------------------- mapping


def test_to_from_latlong_round_trip():
    rng = np.random.default_rng(SEED)
    u = rng.uniform(0.0, 1.0, 5000)
    v = rng.uniform(1e-6, 1 - 1e-6, 5000)
    d = from_latlong(u, v)
    assert d.shape == (5000, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-15)
    u2, v2 = to_latlong(d)
    du = np.mod(u2 - u + 0.5, 1.0) - 0.5  # u = 0 and u = 1 are the same meridian
    assert np.max(np.abs(du)) < 1e-12
    np.testing.assert_allclose(v2, v, atol=1e-9)
    # And from directions: d -> (u, v) -> d, unnormalised input accepted.
    dd = rng.normal(size=(2000, 3)) * rng.uniform(0.1, 10.0, (2000, 1))
    back = from_latlong(*to_latlong(dd))
    np.testing.assert_allclose(back, dd / np.linalg.norm(dd, axis=-1, keepdims=True), atol=1e-12)


def test_latlong_orientation():
    np.testing.assert_allclose(
        from_latlong(0.5, 0.5), [0.0, 0.0, 1.0], atol=1e-15
    )  # centre faces +Z
    np.testing.assert_allclose(from_latlong(0.3, 0.0), [0.0, 1.0, 0.0], atol=1e-15)  # v' = 0 is +Y
    np.testing.assert_allclose(from_latlong(0.3, 1.0), [0.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(
        from_latlong(0.75, 0.5), [1.0, 0.0, 0.0], atol=1e-15
    )  # +X right of centre
    np.testing.assert_allclose(from_latlong(0.25, 0.5), [-1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(from_latlong(0.0, 0.5), [0.0, 0.0, -1.0], atol=1e-15)
    u, v = to_latlong(np.array([0.0, 0.0, 1.0]))
    assert (float(u), float(v)) == (0.5, 0.5)
    u, v = to_latlong(np.array([0.0, 5.0, 0.0]))
    assert float(v) == 0.0
    u, v = to_latlong(np.array([2.0, 0.0, 0.0]))
    assert (float(u), float(v)) == (0.75, 0.5)


def test_position_is_direction_of_angles():
    rng = np.random.default_rng(SEED + 1)
    for u, v in rng.uniform(0.02, 0.98, (300, 2)):
        d = direction((v - 0.5) * 180.0, (u - 0.5) * 360.0)
        np.testing.assert_allclose(from_latlong(u, v), d, atol=1e-14)
        u2, v2 = to_latlong(d)
        assert float(u2) == pytest.approx(u, abs=1e-12)
        assert float(v2) == pytest.approx(v, abs=1e-9)


@pytest.mark.parametrize("pos", [(0.5, 0.5), (0.3, 0.25), (0.81, 0.7), (0.02, 0.4)])
def test_highlight_centre_seen_in_its_direction(pos):
    hl = _blob(9, color=(1.0, 0.5, 0.25))
    env = Environment(highlight=hl, footprint=(0.1, 0.1), position=pos, background=CLEAR)
    u, v = pos
    d = direction((v - 0.5) * 180.0, (u - 0.5) * 360.0)
    np.testing.assert_allclose(env.at(d), hl[4, 4], atol=1e-9)
    np.testing.assert_allclose(env.at(d), [1.0, 0.5, 0.25, 1.0], atol=1e-9)
    # Opposite side of the sphere: nothing.
    np.testing.assert_allclose(env.at(-d), CLEAR, atol=0)


def test_highlight_coords():
    env = Environment(
        highlight=_blob(), footprint=(0.2, 0.1), position=(0.4, 0.3), background=CLEAR
    )
    s, t = env.highlight_coords(0.4, 0.3)
    assert (s, t) == (pytest.approx(0.5), pytest.approx(0.5))
    s, t = env.highlight_coords(0.5, 0.35)  # right and down: s, t grow
    assert (s, t) == (pytest.approx(1.0), pytest.approx(1.0))
    s, t = env.highlight_coords(0.3, 0.25)
    assert (s, t) == (pytest.approx(0.0), pytest.approx(0.0))


def test_horizontal_wrap():
    hl = _blob(9)
    env = Environment(highlight=hl, footprint=(0.1, 0.1), position=(0.98, 0.5), background=CLEAR)
    s, t = env.highlight_coords(0.02, 0.5)
    assert float(s) == pytest.approx(0.9, abs=1e-12)
    assert float(t) == pytest.approx(0.5, abs=1e-12)
    # The sample at u' = 0.02 is that of s = 0.9 in the highlight, non-zero.
    want = bilinear(hl, np.array(0.9), np.array(0.5), wrap_s=False)
    got = env.at_latlong(0.02, 0.5)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert got[3] > 0.0
    # Mirror: a highlight at 0.02 shows at 0.98.
    env2 = Environment(highlight=hl, footprint=(0.1, 0.1), position=(0.02, 0.5), background=CLEAR)
    assert float(env2.highlight_coords(0.98, 0.5)[0]) == pytest.approx(0.1, abs=1e-12)
    assert env2.at_latlong(0.98, 0.5)[3] > 0.0
    # Far from it (the antipode in u) nothing.
    np.testing.assert_array_equal(env.at_latlong(0.48, 0.5), CLEAR)


# ----------------------------------------------------------------- sampling


def test_bilinear_texel_centres_hit_texels_exactly():
    rng = np.random.default_rng(SEED + 2)
    H, W = 5, 7
    img = rng.uniform(size=(H, W, 4))
    jj, ii = np.mgrid[0:H, 0:W]
    s = (ii + 0.5) / W
    t = (jj + 0.5) / H
    for wrap_s in (False, True):
        np.testing.assert_allclose(bilinear(img, s, t, wrap_s), img, atol=1e-15)
    # Halfway between two texel centres: their average.
    got = bilinear(img, np.array(2.0 / W), np.array(0.5 / H), wrap_s=False)
    np.testing.assert_allclose(got, 0.5 * (img[0, 1] + img[0, 2]), atol=1e-15)


def test_bilinear_top_left_origin_asymmetric():
    # A letter-F-like asymmetric image: row 0 is the top.
    img = np.zeros((4, 3, 4))
    img[0, :, :] = 1.0  # top bar
    img[:, 0, :] = 1.0  # left stem
    img[2, 1, :] = 1.0  # middle bar

    def at(i, j):
        return bilinear(img, np.array((i + 0.5) / 3), np.array((j + 0.5) / 4), wrap_s=False)[0]

    assert at(2, 0) == 1.0  # top-right: top bar
    assert at(2, 3) == 0.0  # bottom-right: empty
    assert at(0, 3) == 1.0  # bottom-left: stem
    assert at(1, 2) == 1.0 and at(2, 2) == 0.0
    # t near 0 reads row 0, t near 1 the last row (background sampler: clamps vertically).
    s = np.array(2.5 / 3)
    np.testing.assert_allclose(bilinear(img, s, np.array(0.01), True), 1.0)
    np.testing.assert_allclose(bilinear(img, s, np.array(0.99), True), 0.0)


def test_bilinear_background_wraps_horizontally_and_clamps_vertically():
    img = np.zeros((2, 4, 4))
    img[:, 0] = 1.0  # leftmost column
    # s = 0 is halfway between the last and first texel centres when wrapping.
    np.testing.assert_allclose(bilinear(img, np.array(0.0), np.array(0.25), True), 0.5)
    np.testing.assert_allclose(bilinear(img, np.array(1.0), np.array(0.25), True), 0.5)
    # Without wrap it clamps: s = 0 reads texel 0 fully.
    np.testing.assert_allclose(bilinear(img, np.array(0.0), np.array(0.25), False), 1.0)
    # Vertically both clamp: t = 0 reads row 0 fully.
    img2 = np.zeros((2, 4, 4))
    img2[0] = 1.0
    np.testing.assert_allclose(bilinear(img2, np.array(0.6), np.array(0.0), True), 1.0)
    np.testing.assert_allclose(bilinear(img2, np.array(0.6), np.array(0.0), False), 1.0)


def test_highlight_clamped_inside_transparent_outside():
    """METHOD.md: H is transparent outside [0, 1]^2 only; inside it is clamped bilinear,
    so the half texel between the last texel centre and the edge is the edge texel."""
    hl = np.ones((4, 4, 4))  # opaque white everywhere, premultiplied
    eps = 1e-9
    outside = [(-eps, 0.5), (1 + eps, 0.5), (0.5, -eps), (0.5, 1 + eps), (-0.7, 0.5), (0.5, 3.0)]
    for s, t in outside:
        np.testing.assert_array_equal(highlight(hl, np.array(s), np.array(t)), 0.0)
    for s, t in [(0.0, 0.5), (1.0, 0.5), (0.5, 0.0), (0.5, 1.0), (0.0, 0.0), (0.01, 0.99)]:
        np.testing.assert_array_equal(highlight(hl, np.array(s), np.array(t)), 1.0)
    # an asymmetric texture: the edge half texel holds the edge texel's value exactly
    ramp = np.zeros((1, 4, 4))
    ramp[0, :, 3] = [0.1, 0.2, 0.3, 0.4]
    np.testing.assert_allclose(highlight(ramp, np.array(0.05), np.array(0.5))[3], 0.1)
    np.testing.assert_allclose(highlight(ramp, np.array(0.99), np.array(0.5))[3], 0.4)
    # a 1x1 texture is flat over the whole footprint (no tent)
    one = np.array([[[0.9, 0.1, 0.2, 1.0]]])
    s, t = np.meshgrid(np.linspace(0.0, 1.0, 21), np.linspace(0.0, 1.0, 21))
    np.testing.assert_allclose(highlight(one, s, t), np.broadcast_to(one[0, 0], s.shape + (4,)))
    # Through the environment: outside the footprint, the background only.
    bg = np.array([0.1, 0.2, 0.3, 1.0])
    env = Environment(highlight=hl, footprint=(0.2, 0.2), position=(0.5, 0.5), background=bg)
    np.testing.assert_array_equal(env.at_latlong(0.5 + 0.1 + 1e-9, 0.5), bg)
    np.testing.assert_array_equal(env.at_latlong(0.5, 0.5 - 0.1 - 1e-9), bg)
    np.testing.assert_allclose(env.at_latlong(0.5 + 0.1 - 1e-9, 0.5), 1.0)
    np.testing.assert_allclose(env.at_latlong(0.5, 0.5), [1.0, 1.0, 1.0, 1.0])


def test_full_width_footprint_closes_without_a_seam():
    """w = 1: the footprint's two edges meet at du = +-0.5, where H reads its first and
    last columns; a texture whose edge columns are equal shows no seam there."""
    band = np.zeros((8, 16, 4))
    band[2:6] = 0.8  # a horizontal band, the same in every column
    env = Environment(highlight=band, footprint=(1.0, 0.2), position=(0.3, 0.5), background=CLEAR)
    up = 0.3 + np.array([-0.5, -0.5 + 1e-9, -0.25, 0.0, 0.25, 0.5 - 1e-9, 0.5])
    got = env.at_latlong(up % 1.0, np.full(up.shape, 0.5))
    np.testing.assert_allclose(got, 0.8, atol=1e-12)


# ----------------------------------------------------------------- compositing


def test_over_premultiplied():
    a = np.array([0.2, 0.1, 0.0, 0.4])
    b = np.array([0.5, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(over(a, b), [0.2 + 0.6 * 0.5, 0.1 + 0.6 * 0.5, 0.6, 1.0])
    np.testing.assert_allclose(over(CLEAR, b), b)
    np.testing.assert_allclose(over(np.array([0.3, 0.3, 0.3, 1.0]), b), [0.3, 0.3, 0.3, 1.0])


def test_white_soft_highlight_over_white_is_exactly_white():
    # Soft alpha edge, premultiplied white (rgb = alpha). An un-premultiplied
    # implementation (straight rgb = 1 filtered against transparent black, then
    # composited with alpha) would darken the edge.
    n = 16
    yy, xx = np.mgrid[0:n, 0:n]
    r = np.hypot(xx - (n - 1) / 2, yy - (n - 1) / 2) / (n / 2)
    alpha = np.clip(1.0 - r, 0.0, 1.0) ** 0.7
    hl = np.repeat(alpha[..., None], 4, axis=-1)
    white = np.ones(4)
    env = Environment(highlight=hl, footprint=(0.3, 0.3), position=(0.5, 0.5), background=white)
    up, vp = np.meshgrid(np.linspace(0.3, 0.7, 301), np.linspace(0.3, 0.7, 301))
    got = env.at_latlong(up, vp)
    assert got.shape == (301, 301, 4)
    np.testing.assert_allclose(got, 1.0, atol=1e-12, rtol=0)
    # The edge is really soft (so the test means something) ...
    hla = bilinear(hl, *env.highlight_coords(up, vp), wrap_s=False)[..., 3]
    assert np.sum((hla > 0.05) & (hla < 0.95)) > 1000
    # ... and the straight-alpha composite darkens it.
    straight_rgb = np.where(alpha > 0, 1.0, 0.0)
    straight = np.concatenate([np.repeat(straight_rgb[..., None], 3, -1), alpha[..., None]], -1)
    sample = bilinear(straight, *env.highlight_coords(up, vp), wrap_s=False)
    wrong = sample[..., :3] * sample[..., 3:] + (1 - sample[..., 3:]) * 1.0
    assert wrong.min() < 1.0 - 1e-3


def test_image_background_and_composite():
    bg = np.zeros((8, 16, 4))
    bg[..., 2] = 0.5
    bg[..., 3] = 1.0
    bg[:4, :, 0] = 1.0  # top half red-ish
    hl = _blob(9, color=(0.0, 1.0, 0.0))
    env = Environment(highlight=hl, footprint=(0.1, 0.1), position=(0.25, 0.75), background=bg)
    # Far from the highlight: the background as sampled.
    np.testing.assert_allclose(
        env.at_latlong(0.75 + 0.5 / 16, 0.25 - 0.5 / 8), [1.0, 0.0, 0.5, 1.0]
    )
    np.testing.assert_allclose(
        env.at_latlong(0.75 + 0.5 / 16, 0.75 + 0.5 / 8), [0.0, 0.0, 0.5, 1.0]
    )
    # At the centre: the opaque green centre texel covers it.
    np.testing.assert_allclose(env.at_latlong(0.25, 0.75), [0.0, 1.0, 0.0, 1.0], atol=1e-12)
    # At a half-transparent point: premultiplied over.
    s, t = 0.5 + 2 / 9, 0.5
    a = bilinear(hl, np.array(s), np.array(t), False)
    b = bilinear(bg, np.array(0.25 + (s - 0.5) * 0.1), np.array(0.75), True)
    np.testing.assert_allclose(
        env.at_latlong(0.25 + (s - 0.5) * 0.1, 0.75), a + (1 - a[3]) * b, atol=1e-12
    )
    assert 0.0 < a[3] < 1.0


# ----------------------------------------------------------------- shaped footprints


def _letter():
    """(5, 4, 4) asymmetric premultiplied texture: a bar on top and a stem on the left."""
    img = np.zeros((5, 4, 4))
    img[0, :] = 1.0
    img[:, 0] = 1.0
    return img


def _forward(pos, fp, rot, s, t):
    """Lat-long (u', v') of texture point (s, t) for a footprint turned counter-clockwise
    (as displayed) by rot degrees: the inverse of highlight_coords, written out."""
    xt, yt = (s - 0.5) * 2.0 * fp[0], (t - 0.5) * fp[1]
    r = np.radians(rot)
    x = xt * np.cos(r) + yt * np.sin(r)
    y = -xt * np.sin(r) + yt * np.cos(r)
    return np.mod(pos[0] + x / 2.0, 1.0), pos[1] + y


@pytest.mark.parametrize(
    "pos,rot",
    [((0.5, 0.5), 30.0), ((0.99, 0.45), 63.0), ((0.01, 0.5), -140.0), ((0.3, 0.04), 75.0)],
    ids=["centre", "seam_right", "seam_left", "near_pole"],
)
def test_rotated_footprint_round_trip_across_seam_and_pole(pos, rot):
    fp = (0.08, 0.12)
    env = Environment(_letter(), fp, pos, CLEAR, rotation=rot)
    rng = np.random.default_rng(SEED + 7)
    s, t = rng.uniform(0, 1, (2, 500))
    up, vp = _forward(pos, fp, rot, s, t)
    keep = (vp >= 0.0) & (vp <= 1.0)  # beyond a pole the footprint is not on the sphere
    assert keep.sum() > 100
    s2, t2 = env.highlight_coords(up[keep], vp[keep])
    np.testing.assert_allclose(s2, s[keep], atol=1e-9)
    np.testing.assert_allclose(t2, t[keep], atol=1e-9)
    if pos[0] > 0.9 or pos[0] < 0.1:  # the turned footprint does reach over the seam
        assert (up[keep] < 0.5).any() and (up[keep] > 0.5).any()


def test_rotation_turns_counter_clockwise_as_displayed():
    env = Environment(_letter(), (0.1, 0.2), (0.5, 0.5), CLEAR, rotation=90.0)
    # Unturned, the bar is on top (t = 0.1) and the stem on the left (s = 0.125). Turned 90
    # degrees counter-clockwise the top goes left and the left goes down: the bar's centre
    # (0.4 h above the middle = 0.08 v-units) lands 0.08 / 2 left in u', the stem's
    # (0.375 of 2w = 0.075 left) 0.075 below in v', the empty right side 0.075 above.
    bar = env.at_latlong(0.5 - 0.04, 0.5)
    stem = env.at_latlong(0.5, 0.5 + 0.075)
    empty = env.at_latlong(0.5, 0.5 - 0.075)
    assert bar[3] > 1 - 1e-12 and stem[3] > 1 - 1e-12 and empty[3] == 0.0
    unturned = Environment(_letter(), (0.1, 0.2), (0.5, 0.5), CLEAR)
    assert unturned.at_latlong(0.5, 0.5 - 0.08)[3] > 1 - 1e-12  # the bar, on top
    assert unturned.at_latlong(0.5 - 0.0375, 0.5)[3] > 1 - 1e-12  # the stem, on the left
    # 180 degrees is the texture flipped both ways
    e180 = Environment(_letter(), (0.1, 0.2), (0.5, 0.5), CLEAR, rotation=180.0)
    e0 = Environment(_letter()[::-1, ::-1], (0.1, 0.2), (0.5, 0.5), CLEAR)
    u, v = np.meshgrid(np.linspace(0.46, 0.54, 41), np.linspace(0.41, 0.59, 37))
    np.testing.assert_allclose(e180.at_latlong(u, v), e0.at_latlong(u, v), atol=1e-12)


def test_opacity_fades_the_highlight_not_the_background():
    bg = np.array([0.0, 0.2, 0.0, 0.5])
    hl = _blob(9)
    full = Environment(hl, (0.1, 0.1), (0.5, 0.5), bg)
    half = Environment(hl, (0.1, 0.1), (0.5, 0.5), bg, opacity=0.25)
    u, v = np.meshgrid(np.linspace(0.4, 0.6, 23), np.linspace(0.4, 0.6, 21))
    h = highlight(hl, *full.highlight_coords(u, v))
    np.testing.assert_allclose(half.at_latlong(u, v), over(0.25 * h, bg), atol=1e-15)
    np.testing.assert_allclose(half.at_latlong(0.9, 0.5), bg)  # outside: the background

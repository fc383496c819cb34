"""The highlight texture's border (METHOD.md): H is transparent outside [0, 1]^2 only;
inside it is clamped bilinear. So a footprint a whole turn wide (w = 1) closes on itself
with no seam where its two edges meet (du = +-0.5), and a 1x1 texture is flat over its
whole footprint (no tent). Both env modes, with and without anti-aliasing, measured
against the float64 reference on the analytic sphere (interior pixels, linear RGBA)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.support.sphere import FLAT, camera, errors, gl_render, interior, ref_sphere

W = 96
SS = 8  # reference samples per pixel side
# rows 4-11 of 16 lit, every column the same: its first and last columns are equal
BAND = np.zeros((16, 32, 4), np.float32)
BAND[4:12] = (0.8, 0.7, 0.9, 0.9)
ONE = np.array([[[0.9, 0.1, 0.2, 1.0]]], np.float32)
CLEAR = np.zeros(4, np.float32)
CAM = camera(0.0, 0.0, w=W, projection="orthographic")
MODES = [("cube", "none"), ("cube", "ssaa"), ("direct", "none"), ("direct", "ssaa")]
IDS = [f"{m}-{a}" for m, a in MODES]

# |GL - reference| bounds (p99.9, max) on interior pixels, measured (llvmpipe, Mesa
# 22.3.6) with a margin of about 1.5x. Before the fix the band's seam measured alpha 0.58
# against 0.9 and the 1x1 texture a tent (0.95 at the centre, 0.42 at the edge). The
# cube without anti-aliasing cannot follow a hard edge (the 1x1 texture's whole border,
# the band's one-texel ramps) closer than its texels' blur; and the reference's own
# error on an edge along a pixel row is up to a step / (2 SS), about 5/255 here.
BOUND = {
    ("band", "cube", "none"): (0.063, 0.07),
    ("band", "cube", "ssaa"): (0.014, 0.016),
    ("band", "direct", "none"): (0.038, 0.038),
    ("band", "direct", "ssaa"): (0.005, 0.005),
    ("one", "cube", "none"): (0.11, 0.18),
    ("one", "cube", "ssaa"): (0.062, 0.092),
    ("one", "direct", "none"): (0.022, 0.033),
    ("one", "direct", "ssaa"): (0.021, 0.035),
}


def _layer(hl, footprint, position):
    return dict(hl=hl, bg=CLEAR, footprint=footprint, position=position, gamma=1.0, lookup="normal")


@pytest.fixture(scope="module")
def refs():
    return {
        "band": ref_sphere([_layer(BAND, (1.0, 0.3), (0.0, 0.5))], CAM, SS, cel=FLAT),
        "one": ref_sphere([_layer(ONE, (0.4, 0.4), (0.5, 0.5))], CAM, SS, cel=FLAT),
    }


def _measure(engine, refs, failure_dir, name, layer, mode, aa):
    ref = refs[name]
    face = 64 if aa == "none" else 128  # no larger than the shading resolution: no mips
    got = gl_render(engine, [layer], CAM, mode, face, aa, cel=FLAT, aovs=("highlight",))
    mask = interior(ref["coverage"])
    rmse, p999, mx = errors(got["beauty"], ref["beauty"], mask)
    print(
        f"{name} {mode} {aa}: rmse {rmse * 255:.2f}/255 p99.9 {p999 * 255:.2f}/255 max {mx * 255:.2f}/255"
    )
    tol_p, tol_max = BOUND[(name, mode, aa)]
    if p999 > tol_p or mx > tol_max:
        failure_dir.save_diff(
            name, ref["beauty"] * mask[..., None], got["beauty"] * mask[..., None]
        )
    assert p999 <= tol_p and mx <= tol_max, (p999, mx)
    return ref, got, mask


@pytest.mark.parametrize("mode,aa", MODES, ids=IDS)
def test_full_width_footprint_has_no_seam(engine, refs, failure_dir, mode, aa):
    # lookup normal, orthographic, from the front: the sphere's centre column looks at
    # u' = 0.5, where the footprint centred on u = 0 has its two edges (du = +-0.5)
    ref, got, mask = _measure(
        engine, refs, failure_dir, "band", _layer(BAND, (1.0, 0.3), (0.0, 0.5)), mode, aa
    )
    # on the seam the band is as opaque as beside it (before the fix it dipped to 0.58)
    a = got["highlight"][..., 3]
    c = W // 2
    flat = ref["highlight"][:, c, 3] > 0.899  # the band's inside, off its ramps
    rows = np.flatnonzero(mask[:, c] & flat & np.roll(flat, 2) & np.roll(flat, -2))
    assert len(rows) > 5  # the band crosses the centre column
    np.testing.assert_allclose(a[rows, c - 6 : c + 6], 0.9, atol=2e-3)


@pytest.mark.parametrize("mode,aa", MODES, ids=IDS)
def test_one_by_one_texture_is_flat(engine, refs, failure_dir, mode, aa):
    ref, got, mask = _measure(
        engine, refs, failure_dir, "one", _layer(ONE, (0.4, 0.4), (0.5, 0.5)), mode, aa
    )
    # where every reference sample lies inside the footprint, GL shows the texel itself
    full = mask & (ref["highlight"][..., 3] == 1.0)
    full &= np.roll(full, 2, 0) & np.roll(full, -2, 0) & np.roll(full, 2, 1) & np.roll(full, -2, 1)
    assert full.sum() > 500
    np.testing.assert_allclose(
        got["highlight"][full], np.broadcast_to(ONE[0, 0], (int(full.sum()), 4)), atol=2e-3
    )

"""quality.model: the footprints it reads from the scene, and how its prediction moves
with the settings (the coefficients are the fitted ones' shape, set here)."""

from __future__ import annotations

import numpy as np
import pytest

from tsuya.method.angles import rotation
from tsuya.method.frame import Camera
from tsuya.quality import model as M
from tsuya.quality.inputs import layer_input, lookup_curvature, view_input

COEF = M.Coefficients(a0=0.001, a_cube=0.3, a_direct=0.3, a_border=0.3, phi_cube=1.0, phi_mip=1.0)


def _disc(n=64, edge=1.0):
    yy, xx = np.mgrid[0:n, 0:n]
    r = np.hypot(xx + 0.5 - n / 2, yy + 0.5 - n / 2) / (n / 2)
    a = np.clip((0.8 - r) * n / (2 * edge) + 0.5, 0, 1)
    return np.repeat(a[..., None], 4, -1).astype(np.float32)


SHARP, SOFT = _disc(edge=1.0), _disc(edge=12.0)


def _view(projection="orthographic", ry=0.0, w=128):
    cam = Camera(0.0, ry, np.zeros(3), 5.0, w, w, projection=projection, ortho_height=2.2)
    return view_input([cam], 1.0)


def _layer(img=SHARP, footprint=(0.3, 0.3), position=(0.5, 0.5), lookup="normal", space="view"):
    return layer_input("hl", img, None, footprint, 1.0, lookup, space, 1.0, [position])


def test_footprint_at_the_centre_is_the_curvature_times_the_pixel():
    view = _view()
    base = 2.2 / 128  # world units per pixel; the unit sphere turns 1 rad per unit
    for lookup, k in (("normal", 1.0), ("reflect", 2.0)):
        lay = _layer(footprint=(1e-4, 1e-4), lookup=lookup)
        fp = M.footprints(lay, view)
        np.testing.assert_allclose(fp.ext_u, k * base, rtol=1e-3)
        np.testing.assert_allclose(fp.ext_v, k * base, rtol=1e-3)
    # toward the silhouette the radial footprint grows as 1 / cos
    lay = _layer(footprint=(1e-4, 1e-4), position=(0.5 + 60 / 360, 0.5))  # 60 deg off
    fp = M.footprints(lay, view)
    np.testing.assert_allclose(fp.ext_u, base / np.cos(np.radians(60)), rtol=1e-2)
    np.testing.assert_allclose(fp.ext_v, base, rtol=1e-2)


def test_the_curvature_of_a_sphere_is_one_over_its_radius():
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=3, radius=2.5)
    v = np.asarray(ico.vertices)
    for gamma in (0.0, 1.0):
        k = lookup_curvature(v + 7.0, v / 2.5, ico.faces, np.full(3, 7.0), gamma)
        assert k == pytest.approx(1 / 2.5, rel=0.02)


def test_what_no_interior_pixel_shows_is_not_predicted():
    # normal lookup in view space: directions facing away from the camera are never seen
    lay = _layer(position=(0.0, 0.5), footprint=(0.2, 0.2))
    p = M.predict(lay, _view(), M.Candidate("cube", 64, 1), COEF)
    assert p.error == 0.0 and p.frame == -1


def test_world_space_follows_the_camera():
    # a world-space layer at u = 0.5 + 40/360 seen from a camera at ry = 40 is the
    # view-space layer at the centre
    view_w = _view(ry=40.0)
    w = _layer(position=(0.5 + 40 / 360, 0.5), space="world", footprint=(1e-4, 1e-4))
    v = _layer(position=(0.5, 0.5), footprint=(1e-4, 1e-4))
    a, b = M.footprints(w, view_w), M.footprints(v, _view())
    np.testing.assert_allclose(a.ext_u, b.ext_u, rtol=1e-3)
    np.testing.assert_allclose(rotation(0, 40)[0, 0], np.cos(np.radians(40)))


def test_near_a_pole_u_is_stretched():
    view = _view()
    lay_eq = _layer(position=(0.5, 0.5), footprint=(1e-4, 1e-4), lookup="reflect")
    lay_pole = _layer(position=(0.5, 0.03), footprint=(1e-4, 1e-4), lookup="reflect")
    e = M.footprints(lay_eq, view)
    p = M.footprints(lay_pole, view)
    s_eq, _ = M._to_texels(lay_eq.detail, lay_eq.footprint, e.ext_u, e.ext_v, e.sin_p)
    s_pole, _ = M._to_texels(lay_pole.detail, lay_pole.footprint, p.ext_u, p.ext_v, p.sin_p)
    assert s_pole.max() > 5 * s_eq.max()


def test_prediction_falls_with_supersampling_face_size_and_softness():
    view = _view("perspective")
    sharp, soft = _layer(SHARP, lookup="reflect"), _layer(SOFT, lookup="reflect")
    pred = lambda lay, *s: M.predict(lay, view, M.Candidate(*s), COEF).error
    assert pred(sharp, "cube", 128, 1) > pred(sharp, "cube", 128, 2) > pred(sharp, "cube", 256, 4)
    assert pred(sharp, "direct", None, 1) > pred(sharp, "direct", None, 4)
    assert pred(sharp, "cube", 32, 4) > pred(sharp, "cube", 64, 4) > pred(sharp, "cube", 128, 4)
    for s in (("cube", 64, 1), ("cube", 128, 2), ("direct", None, 1)):
        assert pred(soft, *s) < 0.5 * pred(sharp, *s)
    # the term that decides: a tiny cube (supersampled) is the cube; a big one without AA,
    # the points
    assert M.predict(sharp, view, M.Candidate("cube", 32, 4), COEF).deciding == "cube"
    assert M.predict(sharp, view, M.Candidate("cube", 256, 1), COEF).deciding == "sampling"

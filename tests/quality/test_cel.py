"""quality.cel: the cel terminator's error term, its table and what it reads of a mesh."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tests.quality.test_model import COEF, SOFT, _layer, _view
from tsuya.method.frame import Camera, Cel
from tsuya.method.material import MaterialShade
from tsuya.quality import cel as Q
from tsuya.quality import choose as C
from tsuya.quality.model import Candidate, predict

COST = C.Cost(
    px_ns=70.0, direct_px_ns=45.0, cube_px_ns=5.0, tap_ns=12.0, texel_ns=9.0, rebuild_ms=3.0
)


def test_a_step_errs_by_half_its_contrast_over_k_at_most():
    for k in (1, 2, 4):
        e = float(Q.ramp_error(k, 0.0))
        # a pixel's k x k points see the step in steps of about 1 / k^2 .. 1 / k of it
        assert 0.25 / k**2 < e <= 0.5 / k
    assert Q.ramp_error(1, 0.0) > Q.ramp_error(2, 0.0) > Q.ramp_error(4, 0.0)


def test_a_wide_ramp_is_resolved():
    r = np.array([0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0])
    for k in (1, 2, 4):
        e = Q.ramp_error(k, r)
        assert np.all(np.diff(e) <= 0.0)  # never worse for a wider ramp
        assert e[-1] < 0.01 * e[0]
    assert float(Q.ramp_error(1, np.inf)) == 0.0  # no terminator in view
    # a linear ramp (MToon's) has kinks: it resolves no faster than the smoothstep
    assert Q.ramp_error(2, 2.0, "linear") >= Q.ramp_error(2, 2.0, "smooth")


def _shade(softness, lit=(1.0, 1.0, 1.0), shade=(0.55, 0.55, 0.7), **kw):
    return MaterialShade(cel=Cel(0.0, softness, lit, shade), **kw)


def test_contrast_is_the_largest_channel_of_lit_minus_shade():
    assert Q.contrast(_shade(0.1)) == pytest.approx(0.45)
    assert Q.contrast(_shade(0.1, factor=(0.5, 1.0, 1.0, 1.0))) == pytest.approx(0.45)
    assert Q.contrast(_shade(0.1, factor=(0.5, 0.5, 0.5, 1.0))) == pytest.approx(0.225)
    assert Q.contrast(_shade(0.1, shade=(1.0, 1.0, 1.0))) == 0.0
    # a flat shade colour is not multiplied by the base
    flat = _shade(0.1, shade=(0.2, 0.2, 0.2), factor=(0.5, 0.5, 0.5, 1.0), shade_from="flat")
    assert Q.contrast(flat) == pytest.approx(0.3)


def _sphere_scene(softness, res=256, ortho_height=2.5, light=(1.0, 0.0, 0.0)):
    m = trimesh.creation.icosphere(5)
    cam = Camera(0.0, 0.0, np.zeros(3), 5.0, res, res, "orthographic", ortho_height=ortho_height)
    radius_px = res / ortho_height
    return Q.cel_input(
        m.vertices,
        m.vertex_normals,
        m.faces,
        np.zeros(len(m.faces), int),
        [_shade(softness)],
        [cam],
        np.array([light], float),
        radius_px,
    ), radius_px


def test_the_ramp_width_on_a_sphere_lit_from_the_side():
    # light along x, orthographic view along -z: t = N . L = x / R, so the ramp is
    # softness * R pixels wide everywhere on the terminator (a vertical line)
    for soft in (0.01, 0.04):
        d, radius_px = _sphere_scene(soft)
        assert d.widths.shape == (1, 1)
        assert d.widths[0, 0] == pytest.approx(soft * radius_px, rel=0.05)
    # a step is a step; a material without contrast is not looked at
    assert _sphere_scene(0.0)[0].widths[0, 0] == 0.0
    m = trimesh.creation.icosphere(2)
    cam = Camera(0.0, 0.0, np.zeros(3), 5.0, 64, 64, "orthographic")
    none = Q.cel_input(
        m.vertices, m.vertex_normals, m.faces, np.zeros(len(m.faces), int),
        [_shade(0.0, shade=(1.0, 1.0, 1.0))], [cam], np.array([[1.0, 0, 0]]), 32.0,
    )  # fmt: skip
    assert none is None


def test_a_terminator_behind_the_sphere_is_not_seen():
    # lit from the camera: the terminator is the silhouette, outside the interior
    d, _ = _sphere_scene(0.0, light=(0.0, 0.0, 1.0))
    assert np.isinf(d.widths[0, 0])
    assert Q.cel_error(d, 1, 1.0) == (0.0, -1)
    # in perspective, lit 15 degrees off the view: the near side's terminator is inside
    # the silhouette's rim; the far side's is on back faces, which a closed mesh never
    # shows (a two-sided open one may)
    m = trimesh.creation.icosphere(5)
    cam = Camera(0.0, 0.0, np.zeros(3), 5.0, 512, 512)
    a = np.radians(15.0)
    args = (m.vertices, m.vertex_normals, m.faces, np.zeros(len(m.faces), int), [_shade(0.05)])
    rest = ([cam], np.array([[np.sin(a), 0.0, np.cos(a)]]), 190.0)
    assert np.isinf(Q.cel_input(*args, *rest, closed=True).widths[0, 0])
    assert np.isfinite(Q.cel_input(*args, *rest, closed=False).widths[0, 0])


def test_an_opaque_environment_hides_the_diffuse():
    d, _ = _sphere_scene(0.0)
    m = trimesh.creation.icosphere(5)
    cam = Camera(0.0, 0.0, np.zeros(3), 5.0, 256, 256, "orthographic", ortho_height=2.5)
    args = (m.vertices, m.vertex_normals, m.faces, np.zeros(len(m.faces), int), [_shade(0.0)])
    rest = ([cam], np.array([[1.0, 0.0, 0.0]]), 102.4)
    half = Q.cel_input(*args, *rest, visible=0.4)
    assert half.contrast[0] == pytest.approx(0.4 * d.contrast[0])
    assert Q.cel_error(half, 2, 1.0)[0] == pytest.approx(0.4 * Q.cel_error(d, 2, 1.0)[0])
    assert Q.cel_input(*args, *rest, visible=0.0) is None


def test_terminators_get_the_edge_filter_and_are_recorded_not_bounded():
    """env.tolerance bounds the highlight alone: a sharp terminator neither raises the
    choice nor its predicted error; `aa: auto` gives it (and every edge) the stated
    pixel filter, EDGE_SSAA x EDGE_SSAA, and the record says what the cel model expects
    of it there."""
    lay = _layer(SOFT)
    opts = C.candidates("auto", "auto", "auto", None, 128)
    assert {o.ssaa for o in opts} == {C.EDGE_SSAA, 4}
    s0, rec0 = C.choose([lay], _view(), opts, 0.02, 128, 128, True, COEF, COST)
    assert s0.ssaa == C.EDGE_SSAA and rec0["met"]  # a soft highlight: the edges' filter only
    assert rec0["bounds"] == "highlight" and rec0["edges"]["cel_predicted_p999"] == 0.0
    d, _ = _sphere_scene(0.0, res=128)
    s, rec = C.choose([lay], _view(), opts, 0.02, 128, 128, True, COEF, COST, diffuse=d)
    assert s == s0 and rec["predicted_p999"] == rec0["predicted_p999"]
    hl = predict(lay, _view(), s, COEF).error
    assert rec["predicted_p999"] == pytest.approx(hl, abs=1e-6)
    assert "cel" not in rec["deciding"]["terms"]
    cel = rec["edges"]["cel_predicted_p999"]
    assert cel == pytest.approx(Q.cel_error(d, s.ssaa, COEF.a_cel)[0], abs=1e-6) and cel > 0.02
    # no highlight at all: nothing bounded, met, the edges' filter
    only = [Candidate("direct", None, k) for k in (C.EDGE_SSAA, 4)]
    s2, rec2 = C.choose([], _view(), only, 0.02, 128, 128, False, COEF, COST, diffuse=d)
    assert s2.ssaa == C.EDGE_SSAA and rec2["met"] and rec2["predicted_p999"] == 0.0
    assert "deciding" not in rec2

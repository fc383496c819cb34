"""Reflection vectors straight up and down (the lat-long poles): the error against the
float64 reference converges with supersampling in both env modes. A footprint that
straddles u = 0/1 while the camera orbits through Δry = ±180: finite output, bounded
error (interior pixels, linear RGBA).

Measured on llvmpipe (Mesa 22.3.6); each bound is the measurement with a margin.
"""

from __future__ import annotations

import numpy as np
import pytest

from ._util import all_finite, fixed_position, render_and_measure, sphere_spec

ENVS = [{"mode": "cube", "face_size": 256}, {"mode": "direct"}]
ENV_IDS = ["cube256", "direct"]

SEAM_BOUND = {"cube": (0.010, 0.10), "direct": (0.010, 0.10)}

# A wide band centred on a pole: every direction near straight up (or down) reads it; the
# sphere seen from the front reflects straight up (down) at the normal halfway between V
# and +Y (-Y), so the pole is on screen with u' taking every value around it. The texture
# (the bench's ellipse, with its notch in the top-left third) is not uniform along a row,
# so the pole, where a whole row of it meets in one point, is a hard case for filtering.
POLE_RES = 128
# |GL - reference| bounds (max, linear RGBA) at SSAA 4 (cube face 512 = the shading
# resolution), measured (llvmpipe, Mesa 22.3.6) with a margin of about 1.5-3x: beyond 3 px
# of the pole cube 1.3/255, direct 0.38/255; within 3 px 3.9/255 and 0.32/255. Before the
# closed-form derivatives, the footprint split and the pole texels' 4x4 parts, the cube
# did not converge (cube 128: 22 -> 5.2 -> 5.2/255 beyond 3 px at SSAA 1, 2, 4, and 7.5 ->
# 10.6 -> 12.6/255 at the pole) and the direct lookup went 32 -> 10 -> 1.8/255; before the
# direct lookup's pole parts (latlong.glsl env_eval_parts) it kept 1.6/255 at the pole.
# The cube keeps more at the pole: its texel there holds the ring's mean, and bilinear
# filtering spreads it over the texels around, whose own values differ along the ring
# (15.5 -> 5.9 -> 3.9/255 at SSAA 1, 2, 4); `auto` takes the direct lookup there.
POLE_BOUND = {"cube": (2.5 / 255, 6.0 / 255), "direct": (1.0 / 255, 1.0 / 255)}
# reference samples per pixel side: at 8 x 8 the reference itself is off by 2.1/255
# within 3 px of the pole (against 32 x 32), at 16 x 16 by 0.13/255
POLE_SS = 16


@pytest.fixture(scope="module")
def pole_refs():
    from tests.support.sphere import FLAT, camera, ref_sphere
    from tsuya.bench.workloads import ellipse_texture

    cam = camera(0.0, 0.0, w=POLE_RES)
    out = {}
    for v in (0.0, 1.0):
        layer = dict(
            hl=ellipse_texture(),
            bg=np.zeros(4, np.float32),
            footprint=(1.0, 0.3),
            position=(0.37, v),
        )
        out[v] = (layer, cam, ref_sphere([layer], cam, POLE_SS, cel=FLAT))
    return out


def _pixels_from_pole(ref, cam, v) -> np.ndarray:
    """Each pixel's angular distance from the pole its lookup nears, in pixels."""
    from tsuya.method.normals import reflect

    n = cam.width
    ys, xs = np.mgrid[0:n, 0:n] + 0.5
    _, d = cam.rays(xs.ravel(), ys.ravel())
    R = reflect((d @ cam.rot).reshape(n, n, 3), ref["Nb"])
    ang = np.arccos(np.clip((-1.0 if v == 1.0 else 1.0) * R[..., 1], -1, 1))
    gy, gx = np.gradient(ang)
    return ang / np.median(np.hypot(gx, gy)[ang < 0.3])


@pytest.mark.parametrize("mode", ["cube", "direct"])
@pytest.mark.parametrize("v", [0.0, 1.0], ids=["north", "south"])
def test_poles_converge_with_supersampling(engine, pole_refs, failure_dir, mode, v):
    from tests.support.sphere import FLAT, gl_render, icosphere, interior

    layer, cam, ref = pole_refs[v]
    dist = _pixels_from_pole(ref, cam, v)
    mask = interior(ref["coverage"])
    near, far = mask & (dist < 3), mask & (dist >= 3)
    assert near.sum() > 5 and far.sum() > 1000  # the pole is on screen, in the interior
    errs = []
    for k in (1, 2, 4):
        aa = "ssaa" if k > 1 else "none"
        got = gl_render(
            engine, [layer], cam, mode, POLE_RES * k, aa, cel=FLAT, mesh=icosphere(6), samples=k
        )["beauty"]
        d = np.abs(got - ref["beauty"]).max(axis=-1)
        errs.append((float(d[far].max()), float(d[near].max())))
        print(
            f"pole v={v} {mode} ssaa {k}: beyond 3 px {errs[-1][0] * 255:.2f}/255, "
            f"within {errs[-1][1] * 255:.2f}/255"
        )
    far_b, near_b = POLE_BOUND[mode]
    try:
        assert errs[2][0] < errs[0][0] and errs[2][1] < errs[0][1]  # it converges ...
        assert errs[2][0] <= far_b and errs[2][1] <= near_b  # ... to the reference
    except AssertionError:
        failure_dir.save_diff(f"pole_{v}", ref["beauty"] * mask[..., None], got * mask[..., None])
        raise


@pytest.mark.parametrize("env", ENVS, ids=ENV_IDS)
def test_seam_straddle_while_orbiting_through_180(engine, tmp_path, env):
    # Keys: u = 0.5 + Δry/720 (see bench.workloads.keys), so at Δry = ±180 the highlight sits
    # on u = 0.25 / 0.75 ... place it instead on the seam with keys that follow Δry one to
    # one: u = 0.5 + Δry/360 puts it at u = 0/1 exactly when Δry passes ±180.
    spec = sphere_spec(tmp_path, env=env, frames=9)
    keys = [
        {"view": {"rx": 0, "ry": 0}, "light": {"rx": 0, "ry": d}, "u": 0.5 + d / 360.0, "v": 0.5}
        for d in (-180.0, -90.0, 0.0, 90.0)
    ]
    spec["highlights"][0]["keys"] = {"interpolation": "linear", "keys": keys}
    spec["highlights"][0]["footprint"] = [0.35, 0.35]
    # light at ry 80: Δry = 80 - ry_V passes -180 at ry_V = 260; orbit 252..268 in 2° steps
    spec["sequence"] = {"kind": "turntable", "frames": 9, "start": 252.0, "degrees": 18.0}
    r, e = render_and_measure(engine, tmp_path, spec)
    m = r["manifest"]
    assert all_finite(tmp_path, m)
    drys = [rec["relative"][1] for rec in m["frames"]]
    # the orbit passes through the wrap: Δry jumps from near +180 to near -180 (or back)
    assert max(drys) > 170 and min(drys) < -170, drys
    us = [rec["highlights"]["highlight"][0] for rec in m["frames"]]
    # u is continuous across the seam (taken modulo 1): no jump other than the wrap
    du = np.diff(np.unwrap(np.array(us) * 2 * np.pi)) / (2 * np.pi)
    assert np.all(np.abs(du) < 0.02), us
    # frame 0 is at Δry = -172 (the footprint straddles u = 0/1): bounded error
    assert abs(abs(drys[0]) - 180) < 10
    rmse, p = SEAM_BOUND[env["mode"]]
    print(
        f"seam {env['mode']}: rmse {e['rmse_int']:.5f} p99.9 {e['p999_int']:.4f} max {e['max_int']:.4f}"
    )
    assert e["rmse_int"] <= rmse and e["p999_int"] <= p, e


@pytest.mark.parametrize("rx", [90.0, -90.0])
def test_camera_at_the_poles_as_a_vector_is_bounded(engine, tmp_path, rx):
    # tests/test_hard_cases.py checks that the vector and the angles give the same picture;
    # here the picture is measured against the reference.
    spec = sphere_spec(tmp_path)
    spec["camera"].pop("rx"), spec["camera"].pop("ry")
    spec["camera"]["vector"] = [0.0, -1.0 if rx > 0 else 1.0, 0.0]
    spec["sequence"] = {"kind": "still"}
    r, e = render_and_measure(engine, tmp_path, spec)
    assert r["manifest"]["frames"][0]["view"][0] == rx
    assert e["finite"] and e["interior_px"] > 2000
    print(f"camera rx={rx}: rmse {e['rmse_int']:.5f} p99.9 {e['p999_int']:.4f}")
    assert e["rmse_int"] <= 0.008 and e["p999_int"] <= 0.10, e


@pytest.mark.parametrize("gamma", [0.0, 1.0])
def test_gamma_0_and_1_bounded_against_the_reference(engine, tmp_path, gamma):
    # O off centre, so gamma 1 (pure pseudo normal) and 0 (pure model normal) differ
    spec = sphere_spec(tmp_path, gamma=gamma)
    spec["highlights"][0]["center"] = [0.2, -0.1, 0.3]
    _r, e = render_and_measure(engine, tmp_path, spec)
    assert e["finite"]
    print(f"gamma {gamma}: rmse {e['rmse_int']:.5f} p99.9 {e['p999_int']:.4f}")
    assert e["rmse_int"] <= 0.008 and e["p999_int"] <= 0.10, e


@pytest.mark.parametrize("env", ENVS, ids=ENV_IDS)
@pytest.mark.parametrize(
    "fp", [(0.004, 0.004), (1.0, 1.0), (1.0, 0.01)], ids=["tiny", "whole", "thin_band"]
)
def test_extreme_footprints_bounded(engine, tmp_path, env, fp):
    spec = fixed_position(sphere_spec(tmp_path, env=env), (0.45, 0.5), footprint=fp)
    _r, e = render_and_measure(engine, tmp_path, spec)
    assert e["finite"]
    print(f"footprint {fp} {env['mode']}: rmse {e['rmse_int']:.5f} p99.9 {e['p999_int']:.4f}")
    # measured worst: the thin band (1.0 x 0.01) in direct mode, RMSE 0.0137 / p99.9 0.176
    # (point-sampled at aa none, a band one texel high aliases on screen)
    assert e["rmse_int"] <= 0.02 and e["p999_int"] <= 0.25, e

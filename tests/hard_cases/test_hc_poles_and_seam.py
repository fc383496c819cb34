"""Reflection vectors straight up and down (the lat-long poles), and a footprint that
straddles u = 0/1 while the camera orbits through Δry = ±180: finite output, and the
error against the float64 reference bounded (interior pixels, linear RGBA).

Measured on llvmpipe (Mesa 22.3.6), 96², reference 3x3 samples per pixel: see the
bounds below; each is the measurement with a margin of about 1.5x.
"""

from __future__ import annotations

import numpy as np
import pytest

from ._util import all_finite, fixed_position, render_and_measure, sphere_spec

ENVS = [{"mode": "cube", "face_size": 256}, {"mode": "direct"}]
ENV_IDS = ["cube256", "direct"]

# (RMSE, p99.9) bounds, interior pixels.
# Poles, measured (RMSE / p99.9): north cube 0.0052 / 0.087, direct 0.0032 / 0.052; south
# cube 0.040 / 0.32, direct 0.040 / 0.33. The south case is a real limit, not a bug: at
# the pole the highlight's whole width (footprint 1.0) converges into one pixel, and the
# top half of the texture (t < 0.5, read around the south pole) has its coloured notch:
# GL's isotropic mip level (from the lat-long derivatives, which blow up at the pole; the
# cube faces are built with the same lookup) averages the notch in, the reference's 3x3
# samples per pixel point-sample it. Both are finite and bounded; neither converges there.
POLE_BOUND = {"cube": (0.06, 0.45), "direct": (0.06, 0.45)}
SEAM_BOUND = {"cube": (0.010, 0.10), "direct": (0.010, 0.10)}


@pytest.mark.parametrize("env", ENVS, ids=ENV_IDS)
@pytest.mark.parametrize("v", [0.0, 1.0], ids=["north", "south"])
def test_highlight_on_a_pole(renderer, tmp_path, env, v):
    # A wide band centred on the pole: every direction near straight up (or down) reads
    # it. The sphere seen from the front reflects straight up at the normal halfway between
    # V and +Y, so the pole is on screen, with u' taking every value around it.
    spec = fixed_position(sphere_spec(tmp_path, env=env), (0.37, v), footprint=(1.0, 0.3))
    spec["camera"]["rx"] = 0.0
    r, e = render_and_measure(renderer, tmp_path, spec)
    assert all_finite(tmp_path, r["manifest"])
    assert e["finite"]
    rmse, p = POLE_BOUND[env["mode"]]
    print(
        f"pole v={v} {env['mode']}: rmse {e['rmse_int']:.5f} p99.9 {e['p999_int']:.4f} max {e['max_int']:.4f}"
    )
    assert e["rmse_int"] <= rmse and e["p999_int"] <= p, e


@pytest.mark.parametrize("env", ENVS, ids=ENV_IDS)
def test_seam_straddle_while_orbiting_through_180(renderer, tmp_path, env):
    # Keys: u = 0.5 + Δry/720 (see bench.scenes.keys), so at Δry = ±180 the highlight sits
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
    r, e = render_and_measure(renderer, tmp_path, spec)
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
def test_camera_at_the_poles_as_a_vector_is_bounded(renderer, tmp_path, rx):
    # tests/test_hard_cases.py checks that the vector and the angles give the same picture;
    # here the picture is measured against the reference.
    spec = sphere_spec(tmp_path)
    spec["camera"].pop("rx"), spec["camera"].pop("ry")
    spec["camera"]["vector"] = [0.0, -1.0 if rx > 0 else 1.0, 0.0]
    spec["sequence"] = {"kind": "still"}
    r, e = render_and_measure(renderer, tmp_path, spec)
    assert r["manifest"]["frames"][0]["view"][0] == rx
    assert e["finite"] and e["interior_px"] > 2000
    print(f"camera rx={rx}: rmse {e['rmse_int']:.5f} p99.9 {e['p999_int']:.4f}")
    assert e["rmse_int"] <= 0.008 and e["p999_int"] <= 0.10, e


@pytest.mark.parametrize("gamma", [0.0, 1.0])
def test_gamma_0_and_1_bounded_against_the_reference(renderer, tmp_path, gamma):
    # O off centre, so gamma 1 (pure pseudo normal) and 0 (pure model normal) differ
    spec = sphere_spec(tmp_path, gamma=gamma)
    spec["highlights"][0]["center"] = [0.2, -0.1, 0.3]
    _r, e = render_and_measure(renderer, tmp_path, spec)
    assert e["finite"]
    print(f"gamma {gamma}: rmse {e['rmse_int']:.5f} p99.9 {e['p999_int']:.4f}")
    assert e["rmse_int"] <= 0.008 and e["p999_int"] <= 0.10, e


@pytest.mark.parametrize("env", ENVS, ids=ENV_IDS)
@pytest.mark.parametrize(
    "fp", [(0.004, 0.004), (1.0, 1.0), (1.0, 0.01)], ids=["tiny", "whole", "thin_band"]
)
def test_extreme_footprints_bounded(renderer, tmp_path, env, fp):
    spec = fixed_position(sphere_spec(tmp_path, env=env), (0.45, 0.5), footprint=fp)
    _r, e = render_and_measure(renderer, tmp_path, spec)
    assert e["finite"]
    print(f"footprint {fp} {env['mode']}: rmse {e['rmse_int']:.5f} p99.9 {e['p999_int']:.4f}")
    # measured worst: the thin band (1.0 x 0.01) in direct mode, RMSE 0.0137 / p99.9 0.176
    # (point-sampled at aa none, a band one texel high aliases on screen)
    assert e["rmse_int"] <= 0.02 and e["p999_int"] <= 0.25, e

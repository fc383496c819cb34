"""Cubes shared and turned (gl/envmap.py): layers with the same environment share one cube,
and a layer with a constant background reads a cube drawn at CUBE_U, opacity 1, turned
and faded at lookup. Sharing must not change a pixel; a turned cube must give the frame a
redrawn cube gives, within the cube's own resampling, and be no further from the float64
reference than the redrawn one."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from tsuya.demo import band_texture, sparkle_texture
from tsuya.io.images import write_exr
from tsuya.rendering.frame import frame_inputs
from tsuya.rendering.gpu import upload
from tsuya.scene import build_scene
from tsuya.sequence import frames as job_frames
from tsuya.spec import parse_spec

RES = 96
# Interior pixels of the highlight AOV, RGBA linear premultiplied, cube 64, AA none. Both
# cubes hold the same Env, on texel grids (and mip pyramids) turned against each other, so
# their lookups differ where Env is sharp, the more the more the lookup minifies (at 96²
# it reads coarse levels). Measured (llvmpipe, Mesa 22.3.6), frames 1-3, 1/255:
# |turned - redrawn| RMSE 0.85-1.84 (p99.9 up to 23); against direct mode (Env per pixel)
# both cubes are off by RMSE 4.6-10 and p99.9 41-87 at AA none (a mip level's box against
# the pixel's footprint), the turned one's RMSE at most 0.29 and its p99.9 at most 3.9
# above the redrawn one's (and as often below).
TURNED_RMSE = 2.5 / 255.0
TURNED_EXTRA_RMSE = 0.6 / 255.0
TURNED_EXTRA_P999 = 8.0 / 255.0


def _keys(u0, u1, v0, v1, opacity=1.0, rotation=0.0):
    return {
        "interpolation": "linear",
        "keys": [
            {"view": {"rx": 0, "ry": ry}, "light": {"rx": -30, "ry": 30}, "u": u, "v": v}
            | ({"opacity": opacity, "rotation": rotation} if ry else {})
            for ry, u, v in ((0.0, u0, v0), (90.0, u1, v1))
        ],
    }


@pytest.fixture
def folder(tmp_path):
    trimesh.creation.icosphere(subdivisions=4).export(tmp_path / "ball.obj")
    write_exr(tmp_path / "sparkle.exr", sparkle_texture(), list("RGBA"), ["float"] * 4)
    write_exr(tmp_path / "band.exr", band_texture(), list("RGBA"), ["float"] * 4)
    return tmp_path


def _moving_keys(u0, u1, v):
    """Keys that move u, rotation, scale and opacity between them (v follows drx, which a
    turntable holds: `V_STEP` moves it)."""
    shape = (
        {"rotation": -20, "scale": [1.0, 1.0], "opacity": 1.0},
        {"rotation": 45, "scale": [1.4, 0.8], "opacity": 0.3},
    )
    return {
        "interpolation": "linear",
        "keys": [
            {"view": {"rx": 0, "ry": ry}, "light": {"rx": -30, "ry": 30}, "u": u, "v": v} | sh
            for (ry, u), sh in zip(((0.0, u0), (90.0, u1)), shape)
        ],
    }


V_STEP = 0.03  # a `moving` job's v, added per frame to its keyed placements


def job(folder, face_size=64, mode="cube", moving=False):
    """Three layers on a ball (two alike, as a pair of eyes is, one a band over a
    coloured background); a turntable whose keys move, turn and fade them, across the u
    seam. `moving`: the keys also move rotation, scale and opacity, and `_frames` moves v
    by V_STEP a frame (the cubes are redrawn)."""
    hl = [
        {
            "name": "eye_l",
            "texture": "sparkle.exr",
            "footprint": [0.26, 0.32],
            "gamma": 0.0,
            "keys": _keys(0.64, 0.30, 0.55, 0.55, rotation=30),
        },
        {
            "name": "eye_r",
            "texture": "sparkle.exr",
            "footprint": [0.26, 0.32],
            "gamma": 0.0,
            "keys": _keys(0.30, 0.98, 0.55, 0.55, opacity=0.4, rotation=30),
        },
        {
            "name": "band",
            "texture": "band.exr",
            "footprint": [0.5, 0.12],
            "gamma": 0.85,
            "intensity": 0.9,
            "background": {"color": [0.1, 0.2, 0.3, 1.0], "intensity": 0.5},
            "keys": _keys(0.5, 0.05, 0.3, 0.3),
        },
    ]
    if moving:
        for layer, (u0, u1, v) in zip(
            hl, ((0.64, 0.30, 0.45), (0.30, 0.98, 0.6), (0.5, 0.05, 0.3))
        ):
            layer["keys"] = _moving_keys(u0, u1, v)
    return parse_spec(
        {
            "mesh": {"path": "ball.obj"},
            "resolution": [RES, RES],
            "camera": {"rx": -10, "fov": 30},
            "light": {"rx": -30, "ry": 30},
            "highlights": hl,
            "sequence": {"kind": "turntable", "frames": 4, "degrees": 90},
            "env": {"mode": mode, "face_size": face_size} if mode == "cube" else {"mode": mode},
            "aa": {"mode": "none"},
            "outputs": {"dir": "out", "exr": {"aovs": ["highlight"]}, "png": None},
        },
        folder,
    )


def _frames(engine, j, v_step=0.0, **switches):
    """Each frame's highlight AOV and beauty alpha (H, W, 5) float64 and its cube
    rebuilds, under the switches; frame k's placements moved by k v_step along v. (The
    highlight AOV: on the ball's lit side the beauty is white, highlight or not.)"""
    scene = build_scene(j)
    fr = upload(scene, engine)
    for k, v in switches.items():
        setattr(fr, k, v)
    out, got = fr.new_arrays(), []
    try:
        with engine.current():
            for f in job_frames(j.spec):
                x = frame_inputs(j, scene, f)
                pl = [replace(p, v=p.v + v_step * f.index) for p in x.placements]
                tm = fr.render(x.camera, x.light, pl, out)
                hl, beauty = out.exr["highlight"], out.exr["beauty"]
                px = np.concatenate([hl, beauty[..., 3:]], -1).astype(np.float64)
                got.append((px, tm.cube_rebuilds))
    finally:
        with engine.current():
            fr.release()
    return got


def _rebuild(engine, j, v_step=0.0, **switches):
    """As _frames, with the switches set before the layers upload (share_envs)."""
    from tsuya.gl.shade import FrameRenderer

    saved = {k: getattr(FrameRenderer, k) for k in switches}
    try:
        for k, v in switches.items():
            setattr(FrameRenderer, k, v)
        return _frames(engine, j, v_step)
    finally:
        for k, v in saved.items():
            setattr(FrameRenderer, k, v)


def test_shared_cubes_give_the_pixels_of_unshared_ones(engine, folder, failure_dir):
    j = job(folder)
    shared = _rebuild(engine, j)
    alone = _rebuild(engine, j, share_envs=False)
    # without turning the eyes (at different u) share their textures, not a cube
    kept = _rebuild(engine, j, turn_cubes=False)
    kept_alone = _rebuild(engine, j, share_envs=False, turn_cubes=False)
    for k, ((a, _), (b, _), (c, _), (d, _)) in enumerate(zip(shared, alone, kept, kept_alone)):
        if not np.array_equal(a, b):
            failure_dir.save_diff(f"shared_{k}", a[..., :4], b[..., :4])
        np.testing.assert_array_equal(a, b, err_msg=f"frame {k}")
        np.testing.assert_array_equal(c, d, err_msg=f"frame {k}, not turned")
    assert (shared[0][0][..., 0] > 0.3).sum() > 20
    # the eyes share one cube: two cubes drawn for three layers at the first frame
    assert shared[0][1] == 2 and alone[0][1] == 3 and kept[0][1] == 3


@pytest.mark.parametrize("moving", [False, True], ids=["along_u", "every_channel"])
def test_a_turned_cube_matches_a_redrawn_one(engine, folder, failure_dir, moving):
    """Judged by direct mode (Env evaluated exactly per pixel, itself held to the float64
    reference in tests/test_accuracy.py, whose masked mesh layer also reads a turned cube):
    the turned cube is as close to it as the redrawn cube (RMSE and p99.9), and close to
    the redrawn cube (see TURNED_RMSE).
    `every_channel`: keys that move v, rotation, scale and opacity too, so each frame
    redraws the cubes (a rotation turns the footprint about its own centre, which the
    turn about the lat-long's axis carries along: the two commute)."""
    j, dv = job(folder, moving=moving), V_STEP if moving else 0.0
    turned = _rebuild(engine, j, dv)
    redrawn = _rebuild(engine, j, dv, turn_cubes=False)
    direct = _rebuild(engine, job(folder, mode="direct", moving=moving), dv)
    for k, ((a, na), (b, nb), (c, _)) in enumerate(zip(turned, redrawn, direct)):
        inside = (a[..., 4] > 0.999) & (b[..., 4] > 0.999) & (c[..., 4] > 0.999)
        a, b, c = a[..., :4], b[..., :4], c[..., :4]
        ea, eb = np.abs(a - c)[inside], np.abs(b - c)[inside]
        rmse_a, rmse_b = np.sqrt(np.mean(ea**2)), np.sqrt(np.mean(eb**2))
        d = np.abs(a - b)[inside]
        print(
            f"frame {k}: turned-redrawn rmse {np.sqrt(np.mean(d**2)) * 255:.3f}/255; "
            f"to direct: turned {rmse_a * 255:.3f} / {np.percentile(ea, 99.9) * 255:.1f}, "
            f"redrawn {rmse_b * 255:.3f} / {np.percentile(eb, 99.9) * 255:.1f} "
            "(rmse / p99.9, 1/255)"
        )
        if np.sqrt(np.mean(d**2)) > TURNED_RMSE or rmse_a > rmse_b + TURNED_EXTRA_RMSE:
            failure_dir.save_diff(f"turned_{k}", a, b)
        assert np.sqrt(np.mean(d**2)) <= TURNED_RMSE
        assert rmse_a <= rmse_b + TURNED_EXTRA_RMSE
        assert np.percentile(ea, 99.9) <= np.percentile(eb, 99.9) + TURNED_EXTRA_P999
        if k and moving:  # v, rotation and scale moved: every cube is redrawn
            assert na == nb == 3
        elif k:  # the keys moved every layer along u only: the turned cubes stay
            assert nb >= 2 and na == 0


def test_a_hidden_layer_draws_no_cube(engine, folder):
    """A turnable layer at opacity 0 (a pin out of sight) shows its background alone: it
    reads the cube it had, undrawn, and the frame is the frame without it (intensity 0)."""
    spec = job(folder).spec.model_dump(mode="json")
    for k in spec["highlights"][1]["keys"]["keys"]:
        k["opacity"] = 0.0
    hidden = _rebuild(engine, parse_spec(spec, folder))
    spec["highlights"][1]["intensity"] = 0.0
    without = _rebuild(engine, parse_spec(spec, folder))
    for k, ((a, na), (b, _)) in enumerate(zip(hidden, without)):
        np.testing.assert_array_equal(a, b, err_msg=f"frame {k}")
        assert na == (2 if k == 0 else 0)  # eye_l and the band, once

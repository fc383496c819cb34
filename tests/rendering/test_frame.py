"""The frame step (rendering.frame): the camera from the job over the scene's framing, the
light from the frame's angles, each layer's placement from its keys at the relative
rotation (or an override's position with the keyed shape), and the error model's sample
of frames through the same step. No GL."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from tsuya.camera import make_camera
from tsuya.io.images import write_png
from tsuya.method.angles import direction, relative
from tsuya.quality.inputs import MAX_FRAMES
from tsuya.rendering.frame import frame_inputs, model_frames
from tsuya.scene import build_scene
from tsuya.sequence import FrameAngles
from tsuya.sequence import frames as job_frames
from tsuya.spec import parse_spec

KEYS = {
    "interpolation": "linear",
    "keys": [
        {"view": {"rx": 0, "ry": 0}, "light": {"rx": 0, "ry": -40}, "u": 0.4, "v": 0.5},
        {
            "view": {"rx": 0, "ry": 0},
            "light": {"rx": 0, "ry": 40},
            "u": 0.6,
            "v": 0.5,
            "rotation": 40,
            "scale": [2.0, 1.0],
        },
    ],
}


@pytest.fixture
def folder(tmp_path):
    trimesh.creation.icosphere(subdivisions=2).export(tmp_path / "ball.obj")
    write_png(tmp_path / "dot.png", np.full((8, 8, 4), 255, np.uint8))
    return tmp_path


def job(folder, frames=3, **camera):
    return parse_spec(
        {
            "mesh": {"path": "ball.obj"},
            "resolution": [64, 48],
            "camera": {"rx": -10, **camera},
            "light": {"rx": -30, "ry": 30},
            "highlights": [{"texture": "dot.png", "keys": KEYS}],
            "sequence": {"kind": "turntable", "frames": frames, "degrees": 60},
        },
        folder,
    )


def test_the_frame_is_the_keys_at_the_relative_rotation(folder):
    j = job(folder)
    scene = build_scene(j)
    for f in job_frames(j.spec):
        x = frame_inputs(j, scene, f)
        drx, dry = relative(f.view, f.light)
        assert x.relative == (drx, dry)
        assert x.placements == [j.paths[0].placement(drx, dry)]
        np.testing.assert_array_equal(x.light, direction(*f.light))
        assert (x.camera.rx, x.camera.ry) == f.view
    # the keys turn the highlight between the frames (the test sees a moving placement)
    us = [frame_inputs(j, scene, f).placements[0].u for f in job_frames(j.spec)]
    assert len(set(us)) == 3


def test_the_camera_is_the_jobs_over_the_scenes_framing(folder):
    """A scene built for one job draws another that differs only per frame (the live
    renderer's case): its camera spec counts, the framing is the scene's."""
    scene = build_scene(job(folder))
    near = job(folder, distance=2.5, fov=50)
    f = FrameAngles(0, (-10.0, 20.0), (-30.0, 30.0))
    x = frame_inputs(near, scene, f)
    assert x.camera.distance == 2.5 and x.camera.fov == 50
    np.testing.assert_array_equal(x.camera.target, scene.fit.target)
    # the framing is the scene's, not the job's own: move the scene's and the camera follows
    moved = replace(scene, fit=replace(scene.fit, target=scene.fit.target + [1.0, 0.0, 0.0]))
    np.testing.assert_array_equal(
        frame_inputs(near, moved, f).camera.target, scene.fit.target + [1.0, 0.0, 0.0]
    )
    assert frame_inputs(near, moved, f).camera.near == make_camera(near, f, moved.fit).near


def test_an_override_moves_the_highlight_and_keeps_the_keyed_shape(folder):
    j = job(folder)
    scene = build_scene(j)
    f = FrameAngles(0, (0.0, 0.0), (0.0, 30.0))
    keyed = frame_inputs(j, scene, f).placements[0]
    assert keyed.rotation != 0.0 and keyed.scale[0] > 1.0
    (moved,) = frame_inputs(j, scene, f, [(0.9, 0.2)]).placements
    assert moved.position == (0.9, 0.2)
    assert (moved.scale, moved.rotation, moved.opacity) == (
        keyed.scale,
        keyed.rotation,
        keyed.opacity,
    )
    assert frame_inputs(j, scene, f, [None]).placements == [keyed]


def test_the_model_looks_at_a_sample_of_the_frames_through_the_step(folder):
    j = job(folder, frames=100)
    scene = build_scene(j)
    sample = model_frames(j, scene)
    every = job_frames(j.spec)
    assert len(sample) == MAX_FRAMES
    first = frame_inputs(j, scene, every[0])
    assert sample[0].placements == first.placements and sample[0].relative == first.relative
    assert sample[-1].camera.ry == every[-1].view[1]  # first and last kept
    assert len(model_frames(job(folder, frames=3), scene)) == 3

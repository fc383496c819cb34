"""Live frames (rendering.live): a warm frame is the batch's frame of the same angles; the
scene is built once for what the build depends on and kept across angles, camera
distance and keys; overrides move a highlight; any thread may ask for a frame."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import trimesh

from tsuya.io.images import read_pixels_raw, write_png
from tsuya.rendering.batch import render_job
from tsuya.rendering.engine import shared
from tsuya.rendering.live import LiveRenderer
from tsuya.sequence import frames as job_frames
from tsuya.spec import parse_spec


@pytest.fixture
def folder(tmp_path):
    trimesh.creation.icosphere(subdivisions=3).export(tmp_path / "ball.obj")
    yy, xx = np.mgrid[0:16, 0:16]
    disc = np.zeros((16, 16, 4), np.uint8)
    disc[np.hypot(xx - 7.5, yy - 7.5) < 6] = 255
    write_png(tmp_path / "disc.png", disc)
    return tmp_path


def job(folder, **over):
    d = {
        "mesh": {"path": "ball.obj"},
        "resolution": [48, 48],
        "highlights": [{"texture": "disc.png", "footprint": [0.3, 0.3]}],
        "sequence": {"kind": "turntable", "frames": 3, "degrees": 90},
        "env": {"mode": "cube", "face_size": 64},
        "aa": {"mode": "none"},
        "outputs": {"dir": "out", "exr": None, "png": {"bits": 8}},
    }
    d.update(over)
    return parse_spec(d, folder)


def test_a_warm_frame_is_the_batch_frame(folder):
    j = job(folder)
    m = render_job(j, frames=[2])
    batch, _ = read_pixels_raw(folder / "out" / m["frames"][0]["files"]["png"])
    live = LiveRenderer()
    try:
        live.frame(j, job_frames(j.spec)[0])  # the build, on another frame
        png, info = live.frame(j, job_frames(j.spec)[1])
    finally:
        live.release()
    assert not info["rebuilt"] and info["relative"] == m["frames"][0]["relative"]
    np.testing.assert_array_equal(png, np.round(batch * 255).astype(np.uint8))


def test_a_preview_at_auto_is_a_draft_and_says_so(folder):
    """A job leaving env and aa to `auto` previews as a draft (docs/accuracy.md): no
    supersampling, the cube, `settings.draft`; the batch at those settings is the same
    frame. Fixed settings preview as given, no draft."""
    auto = job(folder, env={"mode": "auto"}, aa={"mode": "auto"})
    f = job_frames(auto.spec)[1]
    live = LiveRenderer()
    try:
        png, info = live.frame(auto, f)
        _, fixed = live.frame(job(folder), f)
    finally:
        live.release()
    st = info["settings"]
    assert st["draft"] and st["aa"] == {"mode": "none", "samples": 1}
    assert st["env"]["mode"] == "cube" and st["env"]["face_size"] >= 32
    assert fixed["settings"] == {
        "env": {"mode": "cube", "face_size": 64},
        "aa": {"mode": "none", "samples": 1},
        "draft": False,
    }
    at = job(folder, env={"mode": "cube", "face_size": st["env"]["face_size"]}, aa={"mode": "none"})
    m = render_job(at, frames=[2])
    batch, _ = read_pixels_raw(folder / "out" / m["frames"][0]["files"]["png"])
    np.testing.assert_array_equal(png, np.round(batch * 255).astype(np.uint8))


def test_the_build_is_kept_for_what_is_per_frame(folder):
    live = LiveRenderer()
    f = job_frames(job(folder).spec)[0]
    try:
        assert live.frame(job(folder), f)[1]["rebuilt"]
        near = job(folder, camera={"distance": 3.0, "fov": 40})
        _, info = live.frame(near, f)  # a camera distance and fov: per frame
        assert not info["rebuilt"] and info["camera"]["distance"] == 3.0
        keyed = {"texture": "disc.png", "footprint": [0.3, 0.3], "position": [0.2, 0.6]}
        _, info = live.frame(job(folder, highlights=[keyed]), f)  # a position: per frame
        assert not info["rebuilt"] and info["positions"] == [[0.2, 0.6]]
        _, info = live.frame(job(folder, resolution=[32, 32]), f)  # targets: a build
        assert info["rebuilt"]
    finally:
        live.release()


def test_an_override_moves_the_highlight(folder):
    j = job(folder)
    f = job_frames(j.spec)[0]
    live = LiveRenderer()
    try:
        a, ia = live.frame(j, f)
        b, ib = live.frame(j, f, [(0.1, 0.7)])
    finally:
        live.release()
    assert ib["positions"] == [[0.1, 0.7]] and ia["positions"] != ib["positions"]
    assert np.abs(a.astype(int) - b.astype(int)).max() > 50  # the highlight is elsewhere


def test_frames_from_several_threads(folder):
    """Each thread gets its own frame (the engine's turns keep them apart)."""
    j = job(folder)
    frames = job_frames(j.spec)
    live = LiveRenderer(shared())
    try:
        one = [live.frame(j, f)[0] for f in frames]
        with ThreadPoolExecutor(3) as pool:
            many = list(pool.map(lambda k: live.frame(j, frames[k % 3])[0], range(9)))
    finally:
        live.release()
    for k, png in enumerate(many):
        np.testing.assert_array_equal(png, one[k % 3])
    assert not np.array_equal(one[0], one[1])  # the frames differ: the test can tell them apart

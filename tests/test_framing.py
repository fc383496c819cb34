"""camera.frame (framing.py): from the bones for a humanoid, the bounds otherwise; the
near and far planes hold the whole mesh."""

from __future__ import annotations

import numpy as np
import pytest

from tests.support.avatars import demo_folder, godette
from tsuya.framing import fit
from tsuya.io.meshes import load_mesh


@pytest.fixture(scope="module")
def avatar(tmp_path_factory):
    return load_mesh(demo_folder(tmp_path_factory) / "avatar_vrm1.vrm")


def test_humanoid_frames(avatar):
    full, bust, head, auto = (fit(avatar, f) for f in ("full", "bust", "head", "auto"))
    assert auto.frame == "bust" and auto.source == "bones"
    assert full.radius > bust.radius > head.radius
    hb = avatar.bones["head"]
    # the head frame holds the head and hair (top of the buns) and not the shoulders
    assert head.target[1] > avatar.bones["neck"][1]
    top = avatar.bounds()[1][1]
    assert head.target[1] + head.radius > top
    assert head.target[1] - head.radius > avatar.bones["chest"][1] - 0.1
    assert abs(bust.target[0] - hb[0]) < 1e-9
    # the bust's extent holds the whole mesh for the near and far planes
    lo, hi = avatar.bounds()
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    assert np.linalg.norm(corners - bust.target, axis=1).max() <= bust.bound + 1e-9


def test_bounds_frames_without_bones(tmp_path):
    import trimesh

    tall = trimesh.creation.icosphere(subdivisions=3)
    tall.vertices *= [0.5, 1.0, 0.5]  # 2 units tall, from y = -1 to 1
    tall.export(tmp_path / "b.obj")
    m = load_mesh(tmp_path / "b.obj")
    assert fit(m, "auto").frame == "full"
    head, bust = fit(m, "head"), fit(m, "bust")
    assert head.source == bust.source == "bounds"
    # the top 15 % (30 %) of the height: a cap from y = 0.7 (0.4) to the top
    assert head.target[1] == pytest.approx(0.85, abs=0.01)
    assert bust.target[1] == pytest.approx(0.7, abs=0.01)
    assert head.radius < bust.radius < fit(m, "full").radius


def test_godette_auto_frame_is_her_bust():
    m = load_mesh(godette())
    f = fit(m, "auto")
    assert f.frame == "bust" and 1.0 < f.target[1] < 1.25
    assert f.radius < 0.6 * fit(m, "full").radius


def test_godette_head_frame_is_her_head_close():
    """`head` frames the head and hair close (the box of what is above the neck, not its
    bounding sphere, which framed her hardly closer than her bust): the radius holds the
    head's half width and height and is well under the bust's."""
    from tsuya.framing import framed_points

    m = load_mesh(godette())
    head, bust = fit(m, "head"), fit(m, "bust")
    half = (framed_points(m, "head").max(axis=0) - framed_points(m, "head").min(axis=0)) / 2
    assert half[:2].max() <= head.radius <= 1.2 * half.max()
    assert head.radius < 0.7 * bust.radius, (head.radius, bust.radius)

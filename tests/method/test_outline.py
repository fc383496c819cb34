"""method/outline.py: the hull for each width rule, against what the rules say."""

from __future__ import annotations

import numpy as np

from tsuya.method.frame import Camera
from tsuya.method.material import Outline
from tsuya.method.outline import hull


def cam(w=200, h=100):
    return Camera(0.0, 0.0, np.zeros(3), 3.0, w, h, fov=30.0)


def test_world_rule_pushes_by_the_width():
    p = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    n = np.array([[0.0, 2.0, 0.0], [1.0, 0.0, 0.0]])  # any length: normalised
    h = hull(p, n, Outline("world", "world", 0.01, (0, 0, 0)), cam())
    np.testing.assert_allclose(h - p, [[0, 0.01, 0], [0.01, 0, 0]])


def test_v1_screen_rule_scales_with_depth():
    c = cam()
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -3.0]])  # view depth 3 and 6
    n = np.array([[1.0, 0, 0], [1.0, 0, 0]])
    h = hull(p, n, Outline("screen", "1.0", 0.02, (0, 0, 0)), c)
    p11 = 1.0 / np.tan(np.radians(15.0))
    np.testing.assert_allclose(h[:, 0] - p[:, 0], 0.02 * np.array([3.0, 6.0]) / p11)


def test_v0_screen_rule_is_a_constant_pixel_offset():
    """UniVRM's 0.x screen outline: NDC y moves by width (x by width * h / w): a normal
    across the view moves the point by width * height / 2 pixels, whatever the depth."""
    c = cam()
    for depth in (3.0, 5.0):
        p = np.array([[0.0, 0.0, 3.0 - depth]])
        for n, axis in ((np.array([[0.0, 1.0, 0.0]]), 1), (np.array([[1.0, 0.0, 0.0]]), 0)):
            h = hull(p, n, Outline("screen", "0.x", 0.01, (0, 0, 0), max_distance=100.0), c)

            # project both to pixels
            def px(q):
                v = c.view_matrix(np.zeros(3)) @ np.append(q[0], 1.0)
                clip = c.projection_matrix() @ v
                ndc = clip[:2] / clip[3]
                return np.array([ndc[0] * c.width / 2, ndc[1] * c.height / 2])

            moved = px(h) - px(p)
            assert abs(moved[axis] - 0.01 * c.height / 2) < 1e-9
            assert abs(moved[1 - axis]) < 1e-9
    # past the max distance the push shrinks with it
    far = hull(
        np.array([[0.0, 0.0, -7.0]]),
        np.array([[0.0, 1.0, 0.0]]),
        Outline("screen", "0.x", 0.01, (0, 0, 0), max_distance=5.0),
        c,
    )
    assert far[0, 1] > 0

"""Normalised humanoid rotations, the presets, VRM 0.x conversion and the lookAt maps
(tsuya.method.humanoid), against the VRM specifications' formulas."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from tsuya.method import humanoid as hu
from tsuya.method.rotation import fixed_xyz, matrix_quat, yaw_pitch


def _rand(rng):
    return Rotation.random(random_state=rng).as_matrix()


def test_raw_local_gives_the_bone_the_normalised_world_turn():
    """how_to_transform_human_pose.md: with P the parent's rest world rotation and L the
    bone's rest local one, the new local L' makes the bone's world rotation N . W (W = P
    . L): it turns by N in world axes, whatever the file's rest rotations are."""
    rng = np.random.default_rng(1)
    for _ in range(10):
        p, loc, n = _rand(rng), _rand(rng), _rand(rng)
        new = hu.raw_local(n, p, loc)
        np.testing.assert_allclose(p @ new, n @ p @ loc, atol=1e-13)
        # the spec's form L . W^-1 . N . W
        w = p @ loc
        np.testing.assert_allclose(new, loc @ w.T @ n @ w, atol=1e-13)


def test_a_missing_bone_passes_its_rotation_to_its_children_first():
    """An avatar without upperChest: the neck and both shoulders turn by upperChest's
    rotation, then their own (N_uc . N_neck), as the spec recommends."""
    n_uc, n_neck = fixed_xyz(x=20), fixed_xyz(z=35)
    present = ["hips", "spine", "chest", "neck", "head", "leftShoulder", "rightShoulder"]
    out, lost = hu.carried({"upperChest": n_uc, "neck": n_neck}, present)
    assert lost == []
    np.testing.assert_allclose(out["neck"], n_uc @ n_neck, atol=1e-15)
    np.testing.assert_allclose(out["leftShoulder"], n_uc, atol=1e-15)
    assert "upperChest" not in out
    out, lost = hu.carried({"jaw": n_uc, "tail": n_uc}, present)
    assert sorted(lost) == ["jaw", "tail"] and out == {}


def test_vrm0_conversion_negates_the_quaternions_x_and_z():
    """three-vrm createVRMAnimationClip, metaVersion '0': (x, y, z, w) -> (-x, y, -z, w)."""
    rng = np.random.default_rng(2)
    for _ in range(10):
        r = _rand(rng)
        q = matrix_quat(r)
        q0 = matrix_quat(hu.to_file(r, "0.x"))
        want = q * [-1, 1, -1, 1]
        assert min(np.abs(q0 - want).max(), np.abs(q0 + want).max()) < 1e-12
        np.testing.assert_array_equal(hu.to_file(r, "1.0"), r)
    np.testing.assert_array_equal(hu.to_file_point(np.array([1.0, 2.0, 3.0]), "0.x"), [-1, 2, -3])


def test_the_a_pose_lowers_both_arms_60_degrees():
    a = hu.PRESETS["a"]
    left = a["leftUpperArm"] @ [1.0, 0.0, 0.0]  # the left arm points +X at rest
    right = a["rightUpperArm"] @ [-1.0, 0.0, 0.0]
    for arm, side in ((left, 1), (right, -1)):
        assert np.isclose(np.degrees(np.arctan2(-arm[1], side * arm[0])), hu.A_POSE_ARMS)
        assert abs(arm[2]) < 1e-15
    assert hu.PRESETS["rest"] == {}
    fore = hu.PRESETS["relaxed"]["leftLowerArm"] @ [1.0, 0.0, 0.0]
    assert fore[2] > 0  # the elbow bends forward (+Z, where the avatar faces)


def test_yaw_and_pitch_of_a_direction_follow_lookat_md():
    assert np.allclose(hu.yaw_pitch_toward([0, 0, 1]), (0, 0))
    assert np.allclose(hu.yaw_pitch_toward([1, 0, 1]), (45, 0))  # +X: left, yaw > 0
    assert np.allclose(hu.yaw_pitch_toward([0, -1, 1]), (0, 45))  # down: pitch > 0


def test_eye_range_maps_follow_the_specification_table():
    """lookAt.md: yaw > 0 (left): left eye outer, right eye inner; pitch > 0 (down): the
    down map; negative angles the inner / up maps; |angle| clamped at inputMaxValue."""
    maps = hu.LookAtMaps(
        hu.RangeMap(90, 8), hu.RangeMap(90, 12), hu.RangeMap(60, 10), hu.RangeMap(30, 6)
    )
    e = hu.eye_rotations(45.0, 30.0, maps)
    np.testing.assert_allclose(e["leftEye"], yaw_pitch(6.0, 5.0), atol=1e-15)  # 12/2, 10/2
    np.testing.assert_allclose(e["rightEye"], yaw_pitch(4.0, 5.0), atol=1e-15)  # 8/2
    e = hu.eye_rotations(-45.0, -60.0, maps)  # up past the up map's 30 degrees: clamped
    np.testing.assert_allclose(e["leftEye"], yaw_pitch(-4.0, -6.0), atol=1e-15)
    np.testing.assert_allclose(e["rightEye"], yaw_pitch(-6.0, -6.0), atol=1e-15)
    w = hu.look_expressions(45.0, -15.0, hu.LookAtMaps(*(hu.RangeMap(90, 1.0),) * 4))
    assert w == {"lookLeft": 0.5, "lookRight": 0.0, "lookDown": 0.0, "lookUp": 1 / 6}
    assert hu.RangeMap(0.0, 1.0)(0.0) == 0.0 and hu.RangeMap(0.0, 1.0)(5.0) == 1.0

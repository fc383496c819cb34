"""Linear blend skinning (tsuya.method.skinning) against an independent float64 LBS.

The reference here is written the long way: node world matrices by recursion, rotations
from scipy, every vertex and influence in a Python loop, normals by numpy's matrix
inverse. The pipeline must agree with it to float64 rounding."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from tsuya.method.rotation import fixed_xyz, matrix_quat, quat_matrix, yaw_pitch, yaw_pitch_of
from tsuya.method.skinning import (
    blend,
    joint_matrices,
    morph,
    normalized_weights,
    transform_normals,
    trs,
    world_matrices,
)


def _skeleton(rng, n=7):
    parent = np.array([-1] + [int(rng.integers(0, i)) for i in range(1, n)])
    t = rng.normal(size=(n, 3))
    q = rng.normal(size=(n, 4))
    s = rng.uniform(0.5, 1.5, size=(n, 3))
    return parent, t, q, s


def _reference_world(parent, t, q, s):
    def local(i):
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(q[i]).as_matrix() @ np.diag(s[i])
        m[:3, 3] = t[i]
        return m

    def world(i):
        return local(i) if parent[i] < 0 else world(parent[i]) @ local(i)

    return [world(i) for i in range(len(parent))]


def _reference_lbs(p, n, joints, weights, mats):
    out_p, out_n = [], []
    for v in range(len(p)):
        total = sum(weights[v])
        a = np.zeros((4, 4))
        for j, w in zip(joints[v], weights[v]):
            a += (w / total) * mats[j]
        out_p.append(a[:3, :3] @ p[v] + a[:3, 3])
        nn = np.linalg.inv(a[:3, :3]).T @ n[v]
        out_n.append(nn / np.linalg.norm(nn))
    return np.array(out_p), np.array(out_n)


def test_skinning_matches_an_independent_float64_lbs():
    rng = np.random.default_rng(7)
    parent, t, q, s = _skeleton(rng)
    rest = _reference_world(parent, t, q, s)
    ibm = np.array([np.linalg.inv(m) for m in rest])
    # the posed skeleton: every node turned a little more
    q2 = np.array(
        [
            (Rotation.from_quat(x) * Rotation.from_rotvec(rng.normal(size=3) * 0.4)).as_quat()
            for x in q
        ]
    )
    posed_ref = _reference_world(parent, t, q2, s)
    local = np.array([trs(t[i], quat_matrix(q2[i]), s[i]) for i in range(len(t))])
    world = world_matrices(local, parent)
    np.testing.assert_allclose(world, np.array(posed_ref), rtol=0, atol=1e-12)

    k = 200
    p = rng.normal(size=(k, 3))
    nrm = rng.normal(size=(k, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    joints = rng.integers(0, len(t), size=(k, 4))
    weights = rng.uniform(0, 1, size=(k, 4)) * (rng.uniform(size=(k, 4)) > 0.3)
    weights[:, 0] += 0.05  # no vertex without a weight
    weights = np.round(weights * 255) / 255  # quantised, as UNSIGNED_BYTE weights are
    mats = joint_matrices(world, np.arange(len(t)), ibm)
    wn, empty = normalized_weights(weights)
    assert not empty.any()
    np.testing.assert_allclose(wn.sum(axis=1), 1.0, rtol=0, atol=1e-15)
    got_p, got_n = blend(p, nrm, joints, wn, mats)
    ref_mats = [posed_ref[j] @ ibm[j] for j in range(len(t))]
    ref_p, ref_n = _reference_lbs(p, nrm, joints, weights, ref_mats)
    np.testing.assert_allclose(got_p, ref_p, rtol=0, atol=1e-11)
    np.testing.assert_allclose(got_n, ref_n, rtol=0, atol=1e-11)


def test_the_rest_pose_leaves_every_vertex_where_it_is():
    rng = np.random.default_rng(3)
    parent, t, q, s = _skeleton(rng)
    local = np.array([trs(t[i], quat_matrix(q[i]), s[i]) for i in range(len(t))])
    world = world_matrices(local, parent)
    ibm = np.linalg.inv(world)
    p = rng.normal(size=(50, 3))
    joints = rng.integers(0, len(t), size=(50, 4))
    wn, _ = normalized_weights(rng.uniform(0.1, 1, size=(50, 4)))
    got, _ = blend(p, None, joints, wn, joint_matrices(world, np.arange(len(t)), ibm))
    np.testing.assert_allclose(got, p, rtol=0, atol=1e-12)


def test_normals_stay_perpendicular_under_a_sheared_blend():
    """The inverse transpose: a face's normal stays perpendicular to its edges through a
    non-uniform, sheared map (a plain matrix-times-normal would not)."""
    rng = np.random.default_rng(5)
    a = np.tile(np.array([[2.0, 0.7, 0.0], [0.0, 0.5, 0.3], [0.1, 0.0, 1.5]]), (20, 1, 1))
    e1, e2 = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    n = np.cross(e1, e2)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    got = transform_normals(a, n)
    for edge in (e1, e2):
        moved = np.einsum("nab,nb->na", a, edge)
        assert np.abs(np.einsum("na,na->n", got, moved)).max() < 1e-12
    naive = np.einsum("nab,nb->na", a, n)
    assert np.abs(np.einsum("na,na->n", naive, np.einsum("nab,nb->na", a, e1))).max() > 1e-2
    # a mirroring map keeps the normal on the side the winding gives (det < 0)
    m = np.tile(np.diag([-1.0, 1.0, 1.0]), (20, 1, 1))
    np.testing.assert_allclose(transform_normals(m, n), n * [-1, 1, 1], atol=1e-15)


def test_weights_summing_to_zero_are_reported_not_divided():
    w, empty = normalized_weights(np.array([[0.0, 0.0], [1.0, 3.0]]))
    assert empty.tolist() == [True, False]
    np.testing.assert_array_equal(w, [[0.0, 0.0], [0.25, 0.75]])


def test_morph_targets_add_weighted_deltas():
    base = np.zeros((2, 3))
    deltas = np.array([[[1.0, 0, 0], [0, 1, 0]], [[0, 0, 2.0], [0, 0, 0]]])
    np.testing.assert_array_equal(morph(base, deltas, [0.5, 0.25]), [[0.5, 0, 0.5], [0, 0.5, 0]])
    np.testing.assert_array_equal(morph(base, np.zeros((0, 2, 3)), []), base)


def test_rotation_helpers_agree_with_scipy():
    rng = np.random.default_rng(11)
    for q in rng.normal(size=(20, 4)):
        m = quat_matrix(q)
        np.testing.assert_allclose(m, Rotation.from_quat(q).as_matrix(), atol=1e-14)
        back = matrix_quat(m)
        assert abs(abs(np.dot(back, q / np.linalg.norm(q))) - 1) < 1e-12
    x, y, z = 20.0, -35.0, 50.0
    np.testing.assert_allclose(
        fixed_xyz(x, y, z),
        Rotation.from_euler("xyz", [x, y, z], degrees=True).as_matrix(),
        atol=1e-14,
    )
    # yaw-pitch is three.js's Euler 'YXZ' (intrinsic Y, X, Z = scipy's "YXZ")
    np.testing.assert_allclose(
        yaw_pitch(30.0, -12.0),
        Rotation.from_euler("YXZ", [30.0, -12.0, 0.0], degrees=True).as_matrix(),
        atol=1e-14,
    )
    assert np.allclose(yaw_pitch_of(yaw_pitch(30.0, -12.0)), (30.0, -12.0), atol=1e-12)

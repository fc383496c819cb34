"""VRM Animation (.vrma) read as three-vrm's VRMAnimationLoaderPlugin reads it
(tsuya.io.vrma): normalised rotations `parentWorld . q . boneWorld^-1`, expression weights
from a node's translation x, the lookAt node's Euler 'YXZ' yaw and pitch."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.support.paths import SHARED_ASSETS
from tests.support.vrma import write_vrma
from tsuya.errors import MeshError, SpecError
from tsuya.io.gltf import read_document
from tsuya.io.vrma import read_vrma

TEST_VRMA = SHARED_ASSETS / "vrma" / "test.vrma"


def _shared_vrma():
    if not TEST_VRMA.is_file():
        pytest.skip(f"shared asset missing: {TEST_VRMA} (no ../shared beside the checkout)")
    return TEST_VRMA


def _world_rotation(nodes, i, parent) -> Rotation:
    r = Rotation.from_quat(nodes[i].get("rotation", [0, 0, 0, 1]))
    return r if parent[i] < 0 else _world_rotation(nodes, parent[i], parent) * r


def test_the_shared_vrma_arm_rotation_is_read_as_three_vrm_reads_it():
    path = _shared_vrma()
    doc = read_document(path, "glb")
    nodes = doc.json["nodes"]
    parent = dict.fromkeys(range(len(nodes)), -1)
    for i, n in enumerate(nodes):
        for c in n.get("children", []):
            parent[c] = i
    arm = doc.json["extensions"]["VRMC_vrm_animation"]["humanoid"]["humanBones"]
    b, p = arm["rightUpperArm"]["node"], arm["rightShoulder"]["node"]
    bw, pw = _world_rotation(nodes, b, parent), _world_rotation(nodes, p, parent)
    for t, angle in ((0.5, 90.0), (0.25, 45.0), (1.0, 0.0)):
        q = Rotation.from_rotvec([np.radians(angle), 0, 0])  # the channel: about local X
        want = (pw * q * bw.inv()).as_matrix()
        got = read_vrma(path, t).rotations["rightUpperArm"]
        np.testing.assert_allclose(got, want, atol=1e-6)  # float32 keys
    # what it means: at 0.5 s the right arm (along -X at rest) hangs straight down
    down = read_vrma(path, 0.5).rotations["rightUpperArm"] @ [-1.0, 0.0, 0.0]
    np.testing.assert_allclose(down, [0.0, -1.0, 0.0], atol=1e-6)


def test_the_shared_vrma_expression_and_gaze():
    path = _shared_vrma()
    assert read_vrma(path, 1.5).expressions == {"happy": 1.0}
    assert read_vrma(path, 1.25).expressions["happy"] == pytest.approx(0.5)
    yaw, pitch = read_vrma(path, 2.5).look_at
    assert yaw == pytest.approx(90.0, abs=1e-4) and pitch == pytest.approx(0.0, abs=1e-6)
    assert read_vrma(path, 2.25).look_at[0] == pytest.approx(45.0, abs=1e-4)
    assert read_vrma(path, 0.0).duration == 3.0
    with pytest.raises(SpecError) as e:
        read_vrma(path, 3.5)
    assert e.value.field == "pose.time" and "past the end" in e.value.reason


def test_rest_rotations_of_the_animation_are_taken_out(tmp_path):
    """A bone animated by Δ in its own rest frame turns by B . Δ . B^-1 in world axes,
    whatever the rest rotations of the file's hierarchy (three-vrm's conversion)."""
    rng = np.random.default_rng(4)
    rest = {b: Rotation.random(random_state=rng) for b in ("hips", "spine")}
    delta = Rotation.from_euler("xyz", [30, -20, 10], degrees=True)
    bones = {
        "hips": (None, (0.0, 0.9, 0.0), rest["hips"].as_quat()),
        "spine": ("hips", (0.0, 0.1, 0.0), rest["spine"].as_quat()),
    }
    spine_local = rest["spine"] * delta
    path = write_vrma(
        tmp_path / "t.vrma",
        bones,
        rotations={"spine": ([0.0, 1.0], [rest["spine"].as_quat(), spine_local.as_quat()])},
        expressions={"blink": ([0.0, 1.0], [0.0, 2.0])},
    )
    v = read_vrma(path, 1.0)
    world = rest["hips"] * rest["spine"]
    np.testing.assert_allclose(
        v.rotations["spine"], (world * delta * world.inv()).as_matrix(), atol=1e-6
    )
    assert v.expressions == {"blink": 1.0}  # clamped to [0, 1]
    assert v.rest_hips_y == pytest.approx(0.9)
    np.testing.assert_allclose(read_vrma(path, 0.0).rotations["spine"], np.eye(3), atol=1e-6)


def test_a_file_that_is_not_a_vrm_animation_names_the_field(tmp_path):
    from tsuya.demo.avatar import build_avatar

    p = tmp_path / "avatar.vrma"
    p.write_bytes(build_avatar("1.0"))
    with pytest.raises(SpecError) as e:
        read_vrma(p, 0.0)
    assert e.value.field == "pose.vrma" and "not a VRM Animation" in e.value.reason
    (tmp_path / "junk.vrma").write_bytes(b"nope")
    with pytest.raises(MeshError) as e:
        read_vrma(tmp_path / "junk.vrma", 0.0)
    assert e.value.field == "pose.vrma"

"""VRM files: version, the turn that shows the face at ry = 0, humanoid bones (rest pose as
stored) and meta, on the demo avatar (0.x and 1.0) and Godette; broken humanoids are
errors that name the JSON path."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.support.avatars import demo_folder, godette
from tsuya.demo.avatar import build_avatar
from tsuya.demo.proportions import BONES
from tsuya.errors import MeshError
from tsuya.io.gltf import join_glb, split_glb
from tsuya.io.meshes import load_mesh


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demo_folder(tmp_path_factory)


@pytest.mark.parametrize("version", ["0", "1"])
def test_demo_turn_bones_meta(demo, version):
    m = load_mesh(demo / f"avatar_vrm{version}.vrm")
    assert m.vrm.version == ("0.x" if version == "0" else "1.0")
    assert m.turn == (180.0 if version == "0" else 0.0)
    # after the turn both files agree with the model: face toward +Z, left hand at +X
    for bone, (_, p) in BONES.items():
        np.testing.assert_allclose(m.bones[bone], p, atol=1e-6)
    faces = m.faces[m.groups["EyeL"]].ravel()
    assert m.positions[faces][:, 2].mean() > 0.05  # the eyes are on the +Z side
    meta = m.vrm.meta
    assert meta["title"] == "Tsuya demo avatar" and meta["authors"] == ["Tsuya"]
    assert meta["commercial_use"] == ("allowed" if version == "0" else "corporation")
    assert meta["redistribution"] is True


def test_versions_load_to_the_same_mesh(demo):
    a = load_mesh(demo / "avatar_vrm0.vrm")
    b = load_mesh(demo / "avatar_vrm1.vrm")
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-6)
    np.testing.assert_allclose(a.normals, b.normals, atol=1e-5)
    np.testing.assert_array_equal(a.faces, b.faces)


def test_turn_override(demo):
    m = load_mesh(demo / "avatar_vrm0.vrm", turn=0.0)
    faces = m.faces[m.groups["EyeL"]].ravel()
    assert m.turn == 0.0 and m.positions[faces][:, 2].mean() < -0.05  # as stored: -Z


def test_godette(tmp_path):
    m = load_mesh(godette())
    assert m.vrm.version == "0.x" and m.turn == 180.0
    meta = m.vrm.meta
    assert meta["title"] == "Low-Poly Godette" and meta["authors"] == ["SirRichard94"]
    assert meta["license"] == "CC_BY" and meta["credit"] == "required"
    assert m.vrm.raw_meta["reference"] == "Adapted to VRM by Lyuma"
    # her face (the eyes, FaceMesh) looks along +Z after the turn; the head is above the neck
    assert m.bones["head"][1] > m.bones["neck"][1] > m.bones["chest"][1] > m.bones["hips"][1]
    assert m.bones["leftHand"][0] > 0.3 > -0.3 > m.bones["rightHand"][0]
    face = m.positions[m.faces[m.groups["FaceMesh"]].ravel()]
    assert np.median(face[:, 2]) > 0.0
    assert len(m.bones) == 45


def _patched(tmp_path, version: str, edit) -> object:
    doc, bin_chunk = split_glb(build_avatar(version), "x", "f")
    edit(doc)
    p = tmp_path / f"broken{version}.vrm"
    p.write_bytes(join_glb(doc, bin_chunk))
    return p


@pytest.mark.parametrize(
    ("version", "edit", "says"),
    [
        ("1.0", lambda d: d["extensions"]["VRMC_vrm"]["humanoid"]["humanBones"]["head"].update(node=999),
         "humanBones.head.node: bone 'head' names node 999"),
        ("1.0", lambda d: d["extensions"]["VRMC_vrm"]["humanoid"]["humanBones"].pop("hips"),
         "lacks required bones: hips"),
        ("1.0", lambda d: d["extensions"]["VRMC_vrm"]["humanoid"]["humanBones"].update(tail={"node": 1}),
         "'tail' is not a humanoid bone name"),
        ("0.x", lambda d: d["extensions"]["VRM"]["humanoid"]["humanBones"][3].update(node=1),
         "humanBones[3]: node 1 is both 'hips' and"),
        ("0.x", lambda d: d["extensions"]["VRM"].pop("humanoid"),
         "extensions.VRM.humanoid is missing"),
    ],
)  # fmt: skip
def test_broken_humanoid_names_the_json_path(tmp_path, version, edit, says):
    with pytest.raises(MeshError) as e:
        load_mesh(_patched(tmp_path, version, edit), field="mesh.path")
    assert e.value.field == "mesh.path"
    assert says in e.value.reason, e.value.reason


def test_alpha_cutoff_outside_unit_range(tmp_path):
    def edit(d):
        m = next(m for m in d["materials"] if m["name"] == "HairCards")
        m["alphaCutoff"] = 1.5

    with pytest.raises(MeshError) as e:
        load_mesh(_patched(tmp_path, "1.0", edit))
    assert "alphaCutoff 1.5 is outside [0, 1]" in e.value.reason
    assert "materials[" in e.value.reason


def test_demo_loads_through_trimesh(demo):
    import trimesh

    for v in ("0", "1"):
        s = trimesh.load(str(demo / f"avatar_vrm{v}.vrm"), file_type="glb", force="scene")
        n = sum(len(g.faces) for g in s.geometry.values())
        assert 2000 < n < 6000
    json.dumps(load_mesh(demo / "avatar_vrm1.vrm").vrm.meta)

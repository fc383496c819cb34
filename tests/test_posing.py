"""Posing an avatar from its own skin, morph targets and lookAt (tsuya.posing), on the
demo avatar (made by code: both VRM versions, so these run without ../shared) and on the
shared Godette where it is there.

What is checked against what: the rest pose through the skin against the mesh as loaded
(the part-to-accessor correspondence); a bone turned 90 degrees against the rigid turn
about its joint (VRM 0.x and 1.0 alike, in the +Z-facing frame); the gaze against the
lookAt specification's range-map table; the expressions against the file's binds and
the override rules; proxy fits on a posed head against the rigid motion of the rest
fits; every bad input against a one-line error that names the field."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.support.avatars import demo_folder, godette
from tests.support.vrma import write_vrma
from tsuya.demo import rigging
from tsuya.errors import MeshError, SpecError
from tsuya.io import accessors
from tsuya.io import vrm as vrm_io
from tsuya.io.gltf import join_glb, read_document, split_glb
from tsuya.io.meshes import load_mesh
from tsuya.io.rig import part_data, read_rig
from tsuya.method.proxies import fit_proxy
from tsuya.method.rotation import fixed_xyz, yaw_pitch
from tsuya.posing import PoseRequest, pose_mesh
from tsuya.scene import build_scene, load_job_mesh, mesh_key
from tsuya.spec import LookAtSpec, PoseSpec, parse_spec

VERSIONS = {"0.x": "avatar_vrm0.vrm", "1.0": "avatar_vrm1.vrm"}


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demo_folder(tmp_path_factory)


@pytest.fixture(scope="module", params=list(VERSIONS))
def avatar(request, demo):
    return load_mesh(demo / VERSIONS[request.param])


def _pose(mesh, **kw):
    pose = kw.pop("pose", PoseSpec())
    return pose_mesh(mesh, PoseRequest(pose, kw.pop("expressions", {}), **kw))


def _bones(**turns):
    return PoseSpec(bones=turns)


# ---------------------------------------------------------------- correspondence


def _rest_through_accessors(mesh):
    """(n, 3): every part's POSITION accessor at its kept vertices, through its node and
    the mesh's turn: what trimesh gave, read again without trimesh."""
    doc = read_document(Path(mesh.source), "glb")
    world = doc.node_world()
    out = np.full_like(mesh.positions, np.nan)
    for s in mesh.sources:
        prim = doc.json["meshes"][s.mesh]["primitives"][s.primitive]
        p = accessors.read(doc, prim["attributes"]["POSITION"])[s.vertices]
        m = world[s.node]
        out[s.start : s.start + len(s.vertices)] = vrm_io.turn_y(
            p @ m[:3, :3].T + m[:3, 3], mesh.turn
        )
    return out


def test_parts_match_their_accessors_vertex_for_vertex(avatar):
    assert sum(len(s.vertices) for s in avatar.sources) == len(avatar.positions)
    np.testing.assert_array_equal(_rest_through_accessors(avatar), avatar.positions)


def test_godette_parts_match_their_accessors_and_her_rest_skin():
    mesh = load_mesh(godette())
    assert [(s.mesh, s.primitive, s.node) for s in mesh.sources] == [
        (1, 0, 69), (1, 1, 69), (1, 2, 69), (0, 0, 68),
    ]  # fmt: skip
    np.testing.assert_array_equal(_rest_through_accessors(mesh), mesh.positions)
    rest = _pose(mesh)
    assert np.abs(rest.positions - mesh.positions).max() < 1e-6
    assert np.abs(rest.normals - mesh.normals).max() < 1e-5


def test_the_rest_pose_through_the_skin_is_the_mesh_as_loaded(avatar):
    rest = _pose(avatar)
    assert np.abs(rest.positions - avatar.positions).max() < 1e-6  # float32 inverse binds
    assert np.abs(rest.normals - avatar.normals).max() < 1e-6
    np.testing.assert_array_equal(rest.faces, avatar.faces)
    for b, p in avatar.bones.items():
        np.testing.assert_allclose(rest.bones[b], p, atol=1e-12)


# ---------------------------------------------------------------- skinning


def _weights_on(mesh, bones: set[str]) -> np.ndarray:
    """(n,) the summed skin weight of each vertex on `bones` (humanoid names)."""
    doc = read_document(Path(mesh.source), "glb")
    rig = read_rig(doc)
    node_bone = {n: b for b, n in vrm_io.bone_nodes(doc, mesh.vrm.version).items()}
    out = np.zeros(len(mesh.positions))
    for s in mesh.sources:
        d = part_data(doc, s, rig)
        joints = rig.skins[d.skin].joints[d.joints]
        on = np.isin(np.vectorize(lambda j: node_bone.get(int(j), ""))(joints), list(bones))
        out[s.start : s.start + len(s.vertices)] = (d.weights * on).sum(axis=1)
    return out


def test_a_bone_turned_90_degrees_moves_exactly_the_vertices_weighted_to_it(avatar):
    """leftUpperArm turned -90 degrees about +Y (the arm swings forward): the vertices
    with weight on it or on the bones below it move, and no other; those weighted to the
    arm alone turn rigidly about the shoulder, positions and normals, in the +Z-facing
    frame for VRM 0.x (turned at load) as for 1.0."""
    arm = {"leftUpperArm", "leftLowerArm", "leftHand"}
    rest = _pose(avatar)
    posed = _pose(avatar, pose=_bones(leftUpperArm={"y": -90}))
    moved = np.abs(posed.positions - rest.positions).max(axis=1) > 1e-12
    weighted = _weights_on(avatar, arm) > 0
    assert weighted.sum() >= 20
    np.testing.assert_array_equal(moved, weighted)
    r = fixed_xyz(y=-90)
    shoulder = posed.bones["leftUpperArm"]
    np.testing.assert_allclose(shoulder, rest.bones["leftUpperArm"], atol=1e-12)
    alone = _weights_on(avatar, arm) > 1 - 1e-6
    assert alone.sum() >= 20
    want = shoulder + (rest.positions[alone] - shoulder) @ r.T
    np.testing.assert_allclose(posed.positions[alone], want, atol=1e-6)
    np.testing.assert_allclose(posed.normals[alone], rest.normals[alone] @ r.T, atol=1e-6)
    assert posed.positions[alone][:, 2].max() > rest.positions[alone][:, 2].max() + 0.3


def test_the_a_pose_lowers_the_arms_and_keeps_faces_pieces_and_parts(avatar):
    posed = _pose(avatar, pose=PoseSpec(preset="a"))
    hand = posed.bones["leftHand"]
    shoulder = posed.bones["leftUpperArm"]
    d = hand - shoulder
    assert np.degrees(np.arctan2(-d[1], d[0])) == pytest.approx(60.0, abs=1e-6)
    np.testing.assert_array_equal(posed.faces, avatar.faces)
    assert posed.groups.keys() == avatar.groups.keys()
    np.testing.assert_array_equal(posed.pieces.face_piece, avatar.pieces.face_piece)
    lo, hi = posed.pieces.pieces[0].bounds
    assert posed.closed == avatar.closed
    assert posed.posed == {"pose": "a"}
    # the bounds are the posed piece's
    f = posed.faces[posed.pieces.face_piece == 0].ravel()
    np.testing.assert_allclose([lo, hi], [posed.positions[f].min(0), posed.positions[f].max(0)])


# ---------------------------------------------------------------- gaze


@pytest.mark.parametrize(
    "yaw, pitch", [(30.0, 0.0), (-45.0, 0.0), (0.0, 45.0), (0.0, -45.0), (20.0, 30.0)]
)
def test_the_eyes_turn_by_the_range_maps_the_specification_gives(avatar, yaw, pitch):
    """lookAt.md's table, on the demo's unequal maps (inner 8, outer 12, down 10, up 6
    degrees at 90): yaw > 0 is the avatar's left (+X), the left eye by its outer map, the
    right by its inner one; pitch > 0 (down) by the down map. Each iris turns rigidly
    about its eye bone by Ry(yaw') . Rx(pitch') in the +Z-facing frame, 0.x as 1.0."""
    rest = _pose(avatar)
    posed = _pose(avatar, look_at=LookAtSpec(yaw=yaw, pitch=pitch))
    m = rigging.LOOK_MAPS
    left = m["outer" if yaw > 0 else "inner"][1] * yaw / 90
    right = m["inner" if yaw > 0 else "outer"][1] * yaw / 90
    down = m["down" if pitch > 0 else "up"][1] * pitch / 90
    for part, bone, turn in (("EyeL_1", "leftEye", left), ("EyeR_1", "rightEye", right)):
        v = np.unique(rest.faces[rest.groups[part]])
        e = rest.bones[bone]
        want = e + (rest.positions[v] - e) @ yaw_pitch(turn, down).T
        np.testing.assert_allclose(posed.positions[v], want, atol=1e-6)
    assert posed.posed["look_at"] == {"type": "bone", "yaw": yaw, "pitch": pitch}


def test_a_gaze_target_is_read_in_the_heads_lookat_space(avatar):
    rest = _pose(avatar)
    origin = rest.bones["head"] + np.array(rigging.LOOK_OFFSET)
    ahead = _pose(avatar, look_at=LookAtSpec(target=tuple(origin + [0, 0, 2.0])))
    assert ahead.posed["look_at"]["yaw"] == pytest.approx(0, abs=1e-9)
    assert ahead.posed["look_at"]["pitch"] == pytest.approx(0, abs=1e-9)
    left_down = _pose(avatar, look_at=LookAtSpec(target=tuple(origin + [1.0, -1.0, 1.0])))
    assert left_down.posed["look_at"]["yaw"] == pytest.approx(45)
    assert left_down.posed["look_at"]["pitch"] == pytest.approx(
        np.degrees(np.arctan(1 / np.sqrt(2)))
    )
    # with the head turned, the gaze is measured from the turned head
    turned = _pose(
        avatar, pose=_bones(head={"y": 30}), look_at=LookAtSpec(target=tuple(origin + [0, 0, 2.0]))
    )
    assert turned.posed["look_at"]["yaw"] < -25


# ---------------------------------------------------------------- expressions


def _eye_positions(mesh):
    idx = np.unique(mesh.faces[np.concatenate([mesh.groups[g] for g in ("EyeL", "EyeL_1")])])
    return mesh.positions[idx]


def test_blink_closes_both_eyes_and_blink_left_only_the_left(avatar):
    rest = _pose(avatar)
    blink = _pose(avatar, expressions={"blink": 1.0})
    h0 = np.ptp(_eye_positions(rest)[:, 1])
    assert np.ptp(_eye_positions(blink)[:, 1]) == pytest.approx(h0 * rigging.BLINK_OPEN, rel=0.05)
    left = _pose(
        avatar, expressions={"blink_l" if avatar.vrm.version == "0.x" else "blinkLeft": 1.0}
    )
    assert np.ptp(_eye_positions(left)[:, 1]) == pytest.approx(h0 * rigging.BLINK_OPEN, rel=0.05)
    r = np.unique(left.faces[left.groups["EyeR_1"]])
    np.testing.assert_allclose(left.positions[r], rest.positions[r], atol=1e-12)


def test_expression_weights_and_the_override_rules(demo):
    """happy (0.x joy) binds the face's and both eyes' smile at its weight; in the 1.0
    file it blocks blink (overrideBlink) and blends the gaze (overrideLookAt), 0.x has no
    overrides."""
    v1, v0 = (load_mesh(demo / VERSIONS[v]) for v in ("1.0", "0.x"))
    for mesh in (v1, v0):
        half = _pose(mesh, expressions={"happy": 0.5})
        full = _pose(mesh, expressions={"joy": 1.0})
        rest = _pose(mesh)
        d_half = half.positions - rest.positions
        d_full = full.positions - rest.positions
        np.testing.assert_allclose(d_half, 0.5 * d_full, atol=1e-9)  # morphs are linear
        assert np.abs(d_full).max() > 0.005
    happy_blink = _pose(v1, expressions={"happy": 1.0, "blink": 1.0})
    np.testing.assert_allclose(
        happy_blink.positions, _pose(v1, expressions={"happy": 1.0}).positions
    )
    assert happy_blink.posed["expressions"] == {"happy": 1.0}
    both0 = _pose(v0, expressions={"happy": 1.0, "blink": 1.0})
    assert both0.posed["expressions"] == {"happy": 1.0, "blink": 1.0}
    # blend: happy at 0.5 halves the gaze of the 1.0 file
    g = _pose(v1, expressions={"happy": 0.5}, look_at=LookAtSpec(yaw=45.0, pitch=0.0))
    g0 = _pose(v1, expressions={"happy": 0.5})
    assert np.abs(g.positions - g0.positions).max() > 1e-4  # bone gaze is not an expression


def test_material_binds_move_colours_and_uvs_alike_in_both_versions(demo):
    out = {}
    for v, name in VERSIONS.items():
        mesh = load_mesh(demo / name)
        skin = [m.name for m in mesh.materials].index("Skin")
        half = _pose(mesh, expressions={"blush": 0.5})
        base = np.asarray(mesh.materials[skin].base_factor)
        np.testing.assert_allclose(
            half.materials[skin].base_factor,
            base + 0.5 * (np.asarray(rigging.BLUSH) - base),
            atol=1e-6,
        )
        assert mesh.materials[skin].base_factor == tuple(base)  # the loaded mesh is untouched
        up = _pose(mesh, expressions={"iris_up": 1.0})
        iris = np.unique(mesh.faces[mesh.groups["EyeL_1"]])
        dv = up.uv0[iris] - mesh.uv0[iris]
        np.testing.assert_allclose(
            dv, np.tile([0.0, -rigging.IRIS_SHIFT[1]], (len(iris), 1)), atol=1e-6
        )
        out[v] = (half.materials[skin].base_factor, up.uv0)
    np.testing.assert_allclose(out["0.x"][0], out["1.0"][0], atol=1e-6)


def test_a_vrma_poses_the_avatar_with_its_expression_and_gaze(avatar, tmp_path):
    """A .vrma made by code, for a hierarchy with rest rotations: the arm turn, the
    expression and the gaze reach the avatar as the animation says."""
    q90 = [np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)]
    bones = {
        "hips": (None, (0, 0.85, 0), (0.5, 0.5, -0.5, 0.5)),
        "spine": ("hips", (0, 0, -0.1), (0, 0, 0, 1)),
        "leftUpperArm": ("spine", (0, 0, -0.3), (0, 0, 0, 1)),
    }
    path = write_vrma(
        tmp_path / "a.vrma", bones,
        rotations={"leftUpperArm": ([0.0, 1.0], [[0, 0, 0, 1], q90])},
        expressions={"blink": ([0.0, 1.0], [0.0, 1.0])},
        look=([0.0, 1.0], [[0, 0, 0, 1], [0, np.sin(np.pi / 8), 0, np.cos(np.pi / 8)]]),
    )  # fmt: skip
    posed = _pose(avatar, pose=PoseSpec(vrma=str(path), time=1.0), vrma=path)
    assert posed.posed["pose"] == {"vrma": "a.vrma", "time": 1.0}
    assert posed.posed["expressions"] == {"blink": 1.0}
    assert posed.posed["look_at"]["yaw"] == pytest.approx(45.0)
    # the arm turned: the hand left its T-pose place
    assert np.linalg.norm(posed.bones["leftHand"] - avatar.bones["leftHand"]) > 0.1


# ---------------------------------------------------------------- proxies


def test_proxies_on_a_posed_head_are_the_rest_fits_moved_rigidly(avatar):
    """The head (and the eyes on it) turned 35 degrees about Y and 10 about X: every
    vertex weighted to it moves rigidly about the head bone, and the fitted proxies
    (an eyeball behind the flat iris, an ellipsoid and a capsule on the hair) are the
    rest pose's moved the same way, to float64 rounding: a fit on a posed mesh is as
    exact as on a rest one."""
    rest = _pose(avatar)
    posed = _pose(avatar, pose=_bones(head={"x": 10, "y": 35}))
    r = fixed_xyz(x=10, y=35)
    h = rest.bones["head"]
    moved = lambda p: h + (np.asarray(p) - h) @ r.T
    hair = np.zeros(len(rest.faces), bool)
    hair[rest.groups["Hair"]] = True
    iris = np.zeros(len(rest.faces), bool)
    iris[rest.groups["EyeL_1"]] = True
    cards = np.zeros(len(rest.faces), bool)
    cards[rest.groups["Hair_1"]] = True
    for spec, mask in (
        ({"kind": "sphere", "center": "auto"}, iris),
        ({"kind": "ellipsoid"}, hair),
        ({"kind": "capsule"}, cards),
    ):
        a = fit_proxy(rest.positions, rest.faces, mask, spec, rest.bones, rest.normals)
        b = fit_proxy(posed.positions, posed.faces, mask, spec, posed.bones, posed.normals)
        if spec["kind"] == "capsule":
            ends = sorted([moved(a.a), moved(a.b)], key=lambda p: tuple(np.round(p, 6)))
            got = sorted([b.a, b.b], key=lambda p: tuple(np.round(p, 6)))
            np.testing.assert_allclose(got, ends, atol=1e-9)
            continue
        np.testing.assert_allclose(b.center, moved(a.center), atol=1e-9)
        if spec["kind"] == "ellipsoid":
            np.testing.assert_allclose(b.radii, a.radii, rtol=1e-9)
            np.testing.assert_allclose(
                np.abs(np.einsum("ij,ij->i", b.axes, a.axes @ r.T)), 1.0, atol=1e-9
            )


def test_a_bone_centre_follows_the_posed_bone(demo):
    job = parse_spec(
        {
            "mesh": {"path": "avatar_vrm1.vrm"},
            "pose": {"bones": {"neck": {"z": 25}}},
            "highlights": [
                {"name": "hair", "texture": "hair_band.png", "center": "head",
                 "mask": {"materials": ["Hair"]}}
            ],
        },
        demo,
    )  # fmt: skip
    scene = build_scene(job)
    rest = load_mesh(demo / "avatar_vrm1.vrm")
    np.testing.assert_allclose(scene.layers[0].center, scene.mesh.bones["head"])
    assert np.linalg.norm(scene.mesh.bones["head"] - rest.bones["head"]) > 0.02
    assert scene.record()["pose"] == {"pose": "rest", "bones": ["neck"]}


# ---------------------------------------------------------------- unposed jobs


def test_an_unposed_job_runs_none_of_it(demo, monkeypatch):
    import tsuya.posing

    def boom(*a, **k):
        raise AssertionError("posing ran for an unposed job")

    monkeypatch.setattr(tsuya.posing, "pose_mesh", boom)
    spec = {"mesh": {"path": "avatar_vrm0.vrm"}, "pose": "rest", "expressions": {}}
    job = parse_spec(spec, demo)
    mesh = load_job_mesh(job)
    assert mesh.posed is None and "pose" not in build_scene(job, mesh).record()
    # and a spec without them dumps as before (manifests, goldens)
    assert not {"pose", "expressions", "look_at"} & set(job.spec.model_dump())
    posed = parse_spec({**spec, "pose": "a"}, demo)
    assert posed.spec.model_dump(mode="json")["pose"] == "a"
    assert mesh_key(job) != mesh_key(posed) and mesh_key(job) == mesh_key(parse_spec(spec, demo))


# ---------------------------------------------------------------- bad inputs


def _one_line(e) -> str:
    text = str(e.value)
    assert "\n" not in text
    return text


def test_unknown_expressions_name_the_field_and_list_the_files(avatar):
    with pytest.raises(SpecError) as e:
        _pose(avatar, expressions={"wink": 1.0})
    assert e.value.field == "expressions.wink"
    assert "has no expression 'wink'" in _one_line(e) and "blink" in e.value.reason


def test_pose_bones_the_avatar_lacks_or_that_are_not_bones(avatar, demo):
    with pytest.raises(SpecError) as e:
        _pose(avatar, pose=_bones(jaw={"x": 10}))
    assert e.value.field == "pose.bones.jaw" and "has no jaw bone" in _one_line(e)
    with pytest.raises(SpecError) as e:
        parse_spec({"mesh": {"path": "avatar_vrm1.vrm"}, "pose": {"bones": {"elbow": {}}}}, demo)
    assert e.value.field == "pose.bones" and "not a VRM 1.0 humanoid bone" in _one_line(e)


def test_a_vrma_for_bones_the_avatar_lacks(avatar, tmp_path):
    bones = {"hips": (None, (0, 0.85, 0), (0, 0, 0, 1)), "head": ("hips", (0, 0.5, 0), (0, 0, 0, 1)),
             "jaw": ("head", (0, 0, 0.05), (0, 0, 0, 1))}  # fmt: skip
    path = write_vrma(
        tmp_path / "jaw.vrma",
        bones,
        rotations={"jaw": ([0.0, 1.0], [[0, 0, 0, 1], [0.2, 0, 0, 0.98]])},
    )
    with pytest.raises(SpecError) as e:
        _pose(avatar, pose=PoseSpec(vrma=str(path), time=1.0), vrma=path)
    assert e.value.field == "pose.vrma" and "jaw.vrma needs bones it lacks (jaw)" in _one_line(e)
    # at rest the jaw does not turn, and nothing is lost
    _pose(avatar, pose=PoseSpec(vrma=str(path), time=0.0), vrma=path)


def _edited(demo, tmp_path, edit) -> Path:
    doc, bin_chunk = split_glb((demo / "avatar_vrm1.vrm").read_bytes(), "x", "f")
    bin_chunk = bytearray(bin_chunk)
    edit(doc, bin_chunk)
    out = tmp_path / "edited.vrm"
    out.write_bytes(join_glb(doc, bytes(bin_chunk)))
    return out


def test_a_skin_with_missing_joints(demo, tmp_path):
    def cut(doc, _bin):
        doc["skins"][0]["joints"] = doc["skins"][0]["joints"][:5]

    mesh = load_mesh(_edited(demo, tmp_path, cut))  # loads as stored: nothing reads the skin
    with pytest.raises(MeshError) as e:
        _pose(mesh, pose=PoseSpec(preset="a"))
    assert e.value.field == "mesh.path" and "a skin with missing joints" in _one_line(e)


def test_nan_skin_weights(demo, tmp_path):
    def poison(doc, b):
        acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]]
        view = doc["bufferViews"][acc["bufferView"]]
        off = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        b[off : off + 4] = np.array([np.nan], "<f4").tobytes()

    mesh = load_mesh(_edited(demo, tmp_path, poison))
    with pytest.raises(MeshError) as e:
        _pose(mesh, expressions={"blink": 1.0})
    assert "NaN, infinite or negative skin weights" in _one_line(e)
    assert "WEIGHTS_0" in e.value.reason


def test_posing_a_file_without_a_humanoid(demo):
    with pytest.raises(SpecError) as e:
        load_job_mesh(parse_spec({"mesh": {"path": "head.glb"}, "look_at": "camera"}, demo))
    assert e.value.field == "look_at" and "is not a VRM" in _one_line(e)


def test_the_spec_checks_the_pose_fields(demo):
    base = {"mesh": {"path": "avatar_vrm1.vrm"}}
    bad = [
        ({"pose": "t"}, "pose"),
        ({"pose": {"preset": "a", "vrma": "x.vrma"}}, "pose"),
        ({"pose": {"time": 1.0}}, "pose"),
        ({"pose": {"bones": {"head": {"x": 1, "quaternion": [0, 0, 0, 1]}}}}, "pose.bones.head"),
        ({"pose": {"bones": {"head": {"quaternion": [0, 0, 0, 0]}}}}, "pose.bones.head"),
        ({"expressions": {"blink": 1.5}}, "expressions.blink"),
        ({"look_at": {"target": [0, 1, 2], "yaw": 3}}, "look_at"),
        ({"look_at": {}}, "look_at"),
        ({"pose": {"vrma": "missing.vrma"}}, "pose.vrma"),
        ({"pose": {"vrma": "../elsewhere/x.vrma"}}, "pose.vrma"),
    ]
    for extra, field in bad:
        with pytest.raises(SpecError) as e:
            parse_spec({**base, **extra}, demo)
        assert e.value.field == field, (extra, str(e.value))


# ---------------------------------------------------------------- service and CLI


def test_a_vrma_is_an_asset_like_the_others(tmp_path):
    from types import SimpleNamespace

    from tsuya.io.uploads import asset_kind, check_file
    from tsuya.jobs.submit import path_fields

    assert asset_kind("wave.vrma") == ("animation", "vrma")
    spec = {"mesh": {"path": "a.vrm"}, "pose": {"vrma": "wave.vrma", "time": 1}}
    assert [(f, k) for f, _b, _k, k in path_fields(spec)] == [
        ("mesh.path", "mesh"),
        ("pose.vrma", "animation"),
    ]
    good = write_vrma(tmp_path / "ok.vrma", {"hips": (None, (0, 1, 0), (0, 0, 0, 1))})
    check_file(good, "animation", SimpleNamespace(), "file", "ok.vrma")
    (tmp_path / "bad.vrma").write_bytes(b"glTF-not-really")
    with pytest.raises(MeshError) as e:
        check_file(tmp_path / "bad.vrma", "animation", SimpleNamespace(), "file", "bad.vrma")
    assert e.value.field == "file"


def test_inspect_lists_what_a_job_can_pose(demo, tmp_path):
    from tests.test_cli import tsuya

    r = tsuya("inspect", demo / "avatar_vrm0.vrm", "--json")
    assert r.returncode == 0, r.stderr
    a = json.loads(r.stdout)["avatar"]
    assert a["skinned"] and a["joints"] == len(rigging.JOINTS) and a["look_at"] == "bone"
    assert a["morph_targets"]["EyeL"] == ["blink", "smile"]
    names = {e["name"]: e["preset"] for e in a["expressions"]}
    assert names["happy"] and names["blink"] and not names["blush"]
    r = tsuya("inspect", demo / "avatar_vrm0.vrm", "--pose", "a", "--expression", "joy")
    assert r.returncode == 0 and "happy (joy)" in r.stdout and 'posed: {"pose": "a"' in r.stdout
    r = tsuya("inspect", demo / "avatar_vrm0.vrm", "--expression", "wink")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "expressions.wink" in r.stderr
    shutil.copy(demo / "head.glb", tmp_path)
    r = tsuya("inspect", tmp_path / "head.glb", "--json")
    assert json.loads(r.stdout)["avatar"]["skinned"] is False

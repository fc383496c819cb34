"""The resolved scene (scene.py): masks of every kind with exclude and their errors, the
centre by bone, the cel source, paths outside the job folder (CLI) and the service's
sandbox, and picking the piece under a pixel."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.support.avatars import demo_folder, godette
from tsuya.errors import SpecError
from tsuya.scene import build_scene
from tsuya.spec import load_job, parse_spec


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demo_folder(tmp_path_factory)


def spec(mask=None, mesh="avatar_vrm1.vrm", **layer):
    lay = {"texture": "hair_band.png", **layer}
    if mask is not None:
        lay["mask"] = mask
    return {"mesh": {"path": mesh}, "resolution": [64, 64], "highlights": [lay]}


def faces_of(scene) -> np.ndarray:
    return scene.layers[0].face_mask


def test_mask_kinds_and_their_union(demo):
    base = build_scene(parse_spec(spec(), demo))
    m = base.mesh
    mats, fm = m.material_table()
    names = [x.name for x in mats]
    by_mat = build_scene(parse_spec(spec({"materials": ["HairCards"]}), demo))
    np.testing.assert_array_equal(faces_of(by_mat), fm == names.index("HairCards"))
    by_part = build_scene(parse_spec(spec({"parts": ["Hair"]}), demo))
    np.testing.assert_array_equal(np.flatnonzero(faces_of(by_part)), m.groups["Hair"])
    cards = [p.id for p in m.pieces.pieces if p.material == "HairCards"]
    by_piece = build_scene(parse_spec(spec({"pieces": cards[:2]}), demo))
    assert faces_of(by_piece).sum() == sum(m.pieces.pieces[i].faces for i in cards[:2])
    union = build_scene(
        parse_spec(spec({"materials": ["HairCards"], "parts": ["Hair"], "ranges": [[0, 10]]}), demo)
    )
    want = faces_of(by_mat) | faces_of(by_part)
    want[:10] = True
    np.testing.assert_array_equal(faces_of(union), want)
    ex = build_scene(
        parse_spec(spec({"parts": ["Hair", "Hair_1"], "exclude": {"pieces": cards[:1]}}), demo)
    )
    want = np.isin(np.arange(len(m.faces)), np.concatenate([m.groups["Hair"], m.groups["Hair_1"]]))
    want &= m.pieces.face_piece != cards[0]
    np.testing.assert_array_equal(faces_of(ex), want)
    only_ex = build_scene(parse_spec(spec({"exclude": {"materials": ["Skin"]}}), demo))
    np.testing.assert_array_equal(faces_of(only_ex), fm != names.index("Skin"))
    # the layer's auto centre is the centre of ITS faces
    c = by_mat.layers[0].center
    p = m.positions[np.unique(m.faces[faces_of(by_mat)])]
    np.testing.assert_allclose(c, (p.min(0) + p.max(0)) / 2)


def test_texture_mask_with_faces(demo):
    from tsuya.io.images import write_png

    write_png(demo / "mask.png", np.full((4, 4, 4), 255, np.uint8))
    sc = build_scene(parse_spec(spec({"texture": "mask.png", "materials": ["Hair"]}), demo))
    assert sc.layers[0].mask_image.shape == (4, 4, 1) and faces_of(sc).any()
    only_tex = build_scene(parse_spec(spec({"texture": "mask.png"}), demo))
    assert faces_of(only_tex) is None


@pytest.mark.parametrize(
    ("mask", "field", "says"),
    [
        ({"materials": ["Fur"]}, "highlights[0].mask.materials[0]", "no material 'Fur' in the mesh; it has: Cloth, EyeWhite"),
        ({"parts": ["Tail"]}, "highlights[0].mask.parts[0]", "no part 'Tail' in the mesh; it has: Body"),
        ({"pieces": [999]}, "highlights[0].mask.pieces[0]", "no piece 999: the mesh has pieces 0..20"),
        ({"exclude": {"parts": ["Nope"]}, "parts": ["Hair"]}, "highlights[0].mask.exclude.parts[0]", "no part 'Nope'"),
        ({"parts": ["Hair"], "exclude": {"parts": ["Hair"]}}, "highlights[0].mask", "the mask selects no faces"),
        ({"ranges": [[5, 999999]]}, "highlights[0].mask.ranges[0]", "is not a range"),
    ],
)  # fmt: skip
def test_mask_errors_name_the_field_and_the_valid_names(demo, mask, field, says):
    with pytest.raises(SpecError) as e:
        build_scene(parse_spec(spec(mask), demo))
    assert e.value.field == field
    assert says in e.value.reason, e.value.reason


def test_empty_mask_is_a_spec_error(demo):
    with pytest.raises(SpecError) as e:
        parse_spec(spec({}), demo)
    assert e.value.field == "highlights[0].mask" and "selects nothing" in e.value.reason


def test_center_by_bone(demo):
    sc = build_scene(parse_spec(spec(center="head"), demo))
    np.testing.assert_allclose(sc.layers[0].center, sc.bones["head"])
    assert sc.layers[0].center_from == "bone:head"
    with pytest.raises(SpecError) as e:
        build_scene(parse_spec(spec(center="tail"), demo))
    assert e.value.field == "highlights[0].center" and "leftEye" in e.value.reason
    import trimesh

    trimesh.creation.box().export(demo / "box.obj")
    with pytest.raises(SpecError, match="not a humanoid"):
        build_scene(parse_spec(spec(mesh="box.obj", center="head"), demo))


def test_cel_source_defaults(demo):
    import trimesh

    assert build_scene(parse_spec(spec(), demo)).cel_source == "material"
    trimesh.creation.box().export(demo / "plain.glb")
    assert build_scene(parse_spec(spec(mesh="plain.glb"), demo)).cel_source == "job"
    d = spec()
    d["cel"] = {"source": "job"}
    assert build_scene(parse_spec(d, demo)).cel_source == "job"


def test_cli_jobs_may_name_files_anywhere_the_service_may_not(demo):
    job_dir = demo.parent / "elsewhere"
    job_dir.mkdir(exist_ok=True)
    hl = {"texture": str(demo / "hair_band.png")}
    for mesh in (str(demo / "avatar_vrm1.vrm"), f"../{demo.name}/avatar_vrm1.vrm"):
        d = {"mesh": {"path": mesh}, "highlights": [hl], "outputs": {"dir": "../renders"}}
        (job_dir / "j.json").write_text(json.dumps(d))
        job = load_job(job_dir / "j.json")  # absolute, or relative with ..
        assert job.mesh_path == demo / "avatar_vrm1.vrm"
        assert job.out_dir() == demo.parent / "renders"
        with pytest.raises(SpecError) as e:
            parse_spec(d, job_dir)  # the service's door keeps its sandbox
        assert e.value.field == "mesh.path" and "escapes the job folder" in e.value.reason


def test_piece_at_a_pixel(demo, engine):
    from tsuya.rendering.frame import frame_inputs
    from tsuya.rendering.live import LiveRenderer
    from tsuya.sequence import FrameAngles

    d = spec()
    d["camera"] = {"frame": "head"}
    d["resolution"] = [96, 96]
    d["aa"] = {"mode": "none"}  # pixel centres, as the editor previews (auto may supersample)
    d["outputs"] = {"png": {"bits": 8}, "exr": None}
    job = parse_spec(d, demo)
    live = LiveRenderer(engine)
    try:
        f = FrameAngles(0, (0.0, 0.0), (-30.0, 30.0))
        png, _ = live.frame(job, f)
        mesh = live._built[next(iter(live._built))].fr.scene.mesh
        names = {p.id: p for p in mesh.pieces.pieces}
        centre = live.piece_at(job, f, 48.5, 48.5)  # the middle of the face: the head
        assert names[centre].part == "Face"
        assert live.piece_at(job, f, 0.5, 0.5) == -1  # a corner: nothing
        # every pixel the PNG covers has a piece, and none it leaves clear
        sc = live._built[next(iter(live._built))].fr.scene
        cam = frame_inputs(job, sc, f).camera
        ys, xs = np.mgrid[0:96, 0:96] + 0.5
        ids = sc.piece_at(cam, xs, ys)
        covered = png[..., 3] > 0
        assert ((ids >= 0) == covered).mean() > 0.98
    finally:
        live.release()


def test_godette_scene_record():
    path = godette()
    sc = build_scene(parse_spec({"mesh": {"path": path.name}}, path.parent))
    rec = sc.record()
    assert rec["turn"] == {"degrees": 180.0, "axis": "+Y", "why": "VRM 0.x faces -Z"}
    assert rec["vrm"]["meta"]["license"] == "CC_BY" and rec["framing"]["frame"] == "bust"
    assert rec["cel_source"] == "material" and rec["outlines"] == ["Body", "Face"]

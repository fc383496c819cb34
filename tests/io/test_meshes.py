"""Tests for tsuya.io.meshes: shared sample assets (used in place) and generated files."""

from __future__ import annotations

import base64
import json
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from tests.support.paths import SHARED_ASSETS
from tsuya.errors import MeshError
from tsuya.io.color import srgb_decode
from tsuya.io.meshes import MeshData, load_mesh
from tsuya.method.material import base_and_alpha
from tsuya.scene import material_shading
from tsuya.spec import CelSpec

ASSETS = SHARED_ASSETS


def asset(rel: str) -> Path:
    p = ASSETS / rel
    if not p.is_file():
        pytest.skip(f"shared asset missing: {p}")
    return p


GODETTE = "godette_vrm/Godette_vrm_v4.vrm"
SPOT = "spot/spot.obj"
SUZANNE = "suzanne/suzanne.obj"
TEAPOT = "teapot/teapot.obj"
BOXVC = "boxvertexcolors/BoxVertexColors.gltf"
BADNORMALS = "gltf_hard/BoxBadNormals.glb"

# (vertices, faces) observed with trimesh 5.2.5 (unreferenced vertices dropped)
EXPECTED = {
    GODETTE: (3109, 3439),
    SPOT: (3225, 5856),
    SUZANNE: (507, 968),
    TEAPOT: (3644, 6320),
    BOXVC: (24, 12),
    BADNORMALS: (24, 12),
}


def _image_to_linear_premul(image) -> np.ndarray:
    """The reference of a file's texture: a PIL image (sRGB) as (H, W, 4) float32
    linear, premultiplied alpha, row 0 = top."""
    arr = np.asarray(image.convert("RGBA"), np.float64) / 255.0
    out = np.concatenate([srgb_decode(arr[..., :3]) * arr[..., 3:4], arr[..., 3:4]], -1)
    return out.astype(np.float32)


def _material(m: MeshData, part: str):
    """The material of a part's first face."""
    return m.materials[m.face_material[m.groups[part][0]]]


def check_common(m: MeshData):
    n, f = len(m.positions), len(m.faces)
    assert m.positions.dtype == np.float64 and m.positions.shape == (n, 3)
    assert m.normals.dtype == np.float32 and m.normals.shape == (n, 3)
    assert m.faces.dtype == np.uint32 and m.faces.shape == (f, 3)
    assert np.isfinite(m.normals).all()
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-5)
    assert m.faces.max() < n
    covered = np.concatenate(list(m.groups.values()))
    np.testing.assert_array_equal(np.sort(covered), np.arange(f))  # groups partition the faces
    for arr, width in ((m.colors, 4), (m.uv0, 2)):
        if arr is not None:
            assert arr.dtype == np.float32 and arr.shape == (n, width)
    if m.face_material is not None:
        assert m.face_material.shape == (f,) and m.face_material.max() < len(m.materials)
    for t in m.textures:
        assert t.pixels.dtype == np.float32 and t.pixels.shape[2] == 4


def face_unit_normals(m: MeshData) -> np.ndarray:
    p = m.positions[m.faces.astype(np.int64)]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return fn / np.linalg.norm(fn, axis=1, keepdims=True)


@pytest.mark.parametrize("rel", list(EXPECTED))
def test_shared_assets_load(rel):
    path = asset(rel)
    load_mesh(path)  # warm up (imports)
    t = time.perf_counter()
    m = load_mesh(path)
    dt = time.perf_counter() - t
    print(
        f"{rel}: {len(m.positions)} vertices, {len(m.faces)} faces, "
        f"groups { {k: len(v) for k, v in m.groups.items()} }, {dt * 1000:.1f} ms"
    )
    check_common(m)
    assert (len(m.positions), len(m.faces)) == EXPECTED[rel]
    assert m.source == str(path)
    b = m.bounds()
    assert b.shape == (2, 3) and (b[1] > b[0]).all()


def sample(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Nearest lookup with REPEAT, OpenGL UVs, row 0 = top."""
    h, w = img.shape[:2]
    u = uv[:, 0] - np.floor(uv[:, 0])
    v = uv[:, 1] - np.floor(uv[:, 1])
    return img[np.clip(((1 - v) * h).astype(int), 0, h - 1), np.clip((u * w).astype(int), 0, w - 1)]


def test_godette_groups_and_per_material_textures():
    """Her parts use several textures: no single base texture (the frame pass draws each
    material with its own, sampled with `uv0`), and a point inside every face samples the
    colour of that part's original texture there."""
    path = asset(GODETTE)
    m = load_mesh(path)
    assert {k: len(v) for k, v in m.groups.items()} == {
        "BodyMesh": 2327,
        "BodyMesh_1": 2,
        "BodyMesh_2": 368,
        "FaceMesh": 742,
    }
    assert m.uv0 is not None and len(m.textures) == 3
    assert {mt.base_factor for mt in m.materials} == {(1.0, 1.0, 1.0, 1.0)}
    assert m.colors is None
    # independent check: points inside every face sample the same colour from their
    # material's texture through uv0 as from the part's texture through trimesh's UVs
    # (BodyMesh_2 uses repeating UVs in [-1, 2.1])
    scene = trimesh.load(str(path), file_type="glb", force="scene", process=False)
    rng = np.random.default_rng(1)
    for node in scene.graph.nodes_geometry:
        name = scene.graph[node][1]
        g = scene.geometry[name]
        ref = _image_to_linear_premul(g.visual.material.baseColorTexture)
        fi = m.groups[name]
        tex = m.textures[m.materials[m.face_material[fi[0]]].base_texture].pixels
        premul = np.concatenate([tex[..., :3] * tex[..., 3:4], tex[..., 3:4]], -1)
        bary = rng.dirichlet([1, 1, 1], len(fi))[:, :, None]
        uv_orig = (np.asarray(g.visual.uv)[g.faces] * bary).sum(1)
        uv_new = (m.uv0[m.faces[fi]].astype(np.float64) * bary).sum(1)
        diff = np.abs(sample(ref, uv_orig) - sample(premul, uv_new)).max(axis=1)
        assert (diff > 0.02).mean() < 0.01, name


def test_godette_normals_with_inconsistent_winding():
    path = asset(GODETTE)
    auto = load_mesh(path)
    rec = load_mesh(path, normals="recompute")
    check_common(rec)
    dots = (auto.normals * rec.normals).sum(axis=1)
    # computed normals agree with the authored ones nearly everywhere
    assert dots.mean() > 0.8
    assert (dots < 0).mean() < 0.02
    np.testing.assert_array_equal(auto.faces, rec.faces)


def test_spot_uvs_without_material():
    # spot.obj has no `mtllib` line: trimesh invents a 2x2 grey placeholder material,
    # which is not a texture. UVs are kept. (spot_texture.png is only beside it.)
    m = load_mesh(asset(SPOT))
    assert m.uv0 is not None and m.uv0.shape == (3225, 2)
    assert not m.textures and all(mt.base_texture is None for mt in m.materials)


def test_spot_with_texture_via_obj_mtl(tmp_path):
    src = load_mesh(asset(SPOT))
    img = Image.open(asset("spot/spot_texture.png"))
    tm = trimesh.Trimesh(
        src.positions,
        src.faces,
        process=False,
        visual=trimesh.visual.TextureVisuals(uv=src.uv0, image=img),
    )
    out = tmp_path / "spot_tex.obj"
    tm.export(out)
    assert any(p.suffix == ".mtl" for p in tmp_path.iterdir())
    m = load_mesh(out)
    assert m.uv0 is not None and len(m.textures) == 1
    mt = m.materials[m.face_material[0]]
    pixels = m.textures[mt.base_texture].pixels
    expected = _image_to_linear_premul(img)  # opaque: straight and premultiplied agree
    assert pixels.shape == expected.shape
    np.testing.assert_allclose(pixels, expected, atol=1e-6)
    # exact sRGB EOTF on a texel
    raw = np.asarray(img.convert("RGBA"))[10, 20, :3] / 255.0
    np.testing.assert_allclose(pixels[10, 20, :3], srgb_decode(raw), atol=1e-6)
    assert mt.base_factor == (1.0, 1.0, 1.0, 1.0)  # Kd is ignored when a map is present


def test_box_vertex_colors_linear():
    path = asset(BOXVC)
    m = load_mesh(path)
    doc = json.loads(path.read_text())
    prim = doc["meshes"][0]["primitives"][0]
    acc = doc["accessors"][prim["attributes"]["COLOR_0"]]
    view = doc["bufferViews"][acc["bufferView"]]
    buf = base64.b64decode(doc["buffers"][view["buffer"]]["uri"].split(",", 1)[1])
    assert acc["componentType"] == 5126 and acc["type"] == "VEC3"
    stride = view.get("byteStride", 12)
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    expected = np.array(
        [np.frombuffer(buf, "<f4", 3, start + i * stride) for i in range(acc["count"])]
    )
    assert m.colors is not None
    assert m.colors.min() >= 0.0 and m.colors.max() <= 1.0
    np.testing.assert_allclose(m.colors[:, :3], expected, atol=1 / 255)
    np.testing.assert_allclose(m.colors[:, 3], 1.0)


def test_teapot_computed_normals():
    path = asset(TEAPOT)
    m = load_mesh(path)
    rec = load_mesh(path, normals="recompute")
    np.testing.assert_allclose(m.normals, rec.normals, atol=1e-6)  # no normals in file
    # smooth normals agree with the faces they touch
    fn = face_unit_normals(m)
    d = np.einsum("fij,fj->fi", m.normals[m.faces.astype(np.int64)], fn)
    assert (d > 0).mean() > 0.97


def test_suzanne_keeps_file_normals():
    path = asset(SUZANNE)
    m = load_mesh(path)
    # the file writes `f i//i ...` so vertex i uses `vn` line i
    stored = np.array(
        [line.split()[1:4] for line in path.read_text().splitlines() if line.startswith("vn ")],
        float,
    )
    stored = stored / np.linalg.norm(stored, axis=1, keepdims=True)
    np.testing.assert_allclose(m.normals, stored, atol=1e-5)


def test_box_bad_normals_repaired():
    path = asset(BADNORMALS)
    m = load_mesh(path)  # file stores 4 zero-length and 4 length-0.1 normals
    fn = face_unit_normals(m)
    d = np.einsum("fij,fj->fi", m.normals[m.faces.astype(np.int64)], fn)
    np.testing.assert_allclose(d, 1.0, atol=1e-5)
    np.testing.assert_allclose(
        m.materials[m.face_material[0]].base_factor, [0.8, 0, 0, 1], atol=1 / 255
    )
    # the node transform (a rotation) is applied: box is still a unit cube at the origin
    np.testing.assert_allclose(m.bounds(), [[-0.5] * 3, [0.5] * 3], atol=1e-6)


# ------------------------------------------------------------------ generated files


def sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=2)


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "off", "glb"])
def test_round_trip_positions(tmp_path, ext):
    src = sphere()
    out = tmp_path / f"s.{ext}"
    src.export(out)
    m = load_mesh(out)
    check_common(m)
    assert len(m.faces) == len(src.faces)
    np.testing.assert_allclose(
        m.positions[m.faces.astype(np.int64)], src.vertices[src.faces], atol=1e-6
    )
    # computed/stored normals point outward on a sphere
    assert (np.einsum("ij,ij->i", m.normals, m.positions) > 0.9).all()


@pytest.mark.parametrize("ext", ["obj", "off"])
def test_far_from_origin_float64(tmp_path, ext):
    src = sphere()
    src.apply_translation([1e6, -2e6, 3e6])
    out = tmp_path / f"far.{ext}"
    src.export(out)
    m = load_mesh(out)
    assert m.positions.dtype == np.float64
    got = m.positions[m.faces.astype(np.int64)]
    want = src.vertices[src.faces]
    assert (np.abs(got - want) <= 1e-9 * np.abs(want)).all()
    assert (np.einsum("ij,ij->i", m.normals, m.positions - src.centroid) > 0.9).all()


def test_nan_vertex(tmp_path):
    src = sphere()
    v = src.vertices.copy()
    v[3] = np.nan
    v[7, 1] = np.inf
    out = tmp_path / "nan.ply"
    trimesh.Trimesh(v, src.faces, process=False).export(out)
    with pytest.raises(MeshError) as ei:
        load_mesh(out, field="job.mesh")
    assert ei.value.field == "job.mesh"
    assert "2 of 162 vertices" in ei.value.reason and "non-finite" in ei.value.reason


def test_point_cloud_ply(tmp_path):
    out = tmp_path / "points.ply"
    trimesh.PointCloud(np.random.default_rng(0).random((10, 3))).export(out)
    with pytest.raises(MeshError, match="no triangles"):
        load_mesh(out)


def test_empty_obj(tmp_path):
    out = tmp_path / "empty.obj"
    out.write_text("# nothing\n")
    with pytest.raises(MeshError, match="no triangles"):
        load_mesh(out)


def test_unsupported_extension(tmp_path):
    out = tmp_path / "cloud.xyz"
    out.write_text("0 0 0\n")
    with pytest.raises(MeshError) as ei:
        load_mesh(out)
    assert ".xyz" in ei.value.reason
    for fmt in ("obj", "ply", "stl", "off", "gltf", "glb", "vrm"):
        assert fmt in ei.value.reason


def test_missing_file(tmp_path):
    with pytest.raises(MeshError, match="not found") as ei:
        load_mesh(tmp_path / "nope.obj", field="a.b")
    assert ei.value.field == "a.b"


def test_unreadable_file(tmp_path):
    out = tmp_path / "bad.glb"
    out.write_bytes(b"this is not a glb file")
    with pytest.raises(MeshError, match=r"cannot read bad\.glb"):
        load_mesh(out)


def test_face_index_out_of_range(tmp_path):
    out = tmp_path / "bad.ply"
    out.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
        "property float y\nproperty float z\nelement face 2\n"
        "property list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 99\n"
    )
    with pytest.raises(MeshError, match="out of range"):
        load_mesh(out)


def test_degenerate_and_duplicated_vertices(tmp_path):
    v = np.array(
        [
            [0, 0, 0],
            [1, 0, 0],
            [0, 1, 0],
            [0, 0, 1],  # tetrahedron
            [0, 0, 0],
            [1, 0, 0],
            [0.5, 0, 0],  # duplicates + collinear point
            [2, 2, 2],
            [2, 2, 2],
            [2, 2, 2],
        ],
        float,
    )  # all three the same point
    f = np.array(
        [
            [0, 2, 1],
            [0, 1, 3],
            [0, 3, 2],
            [1, 2, 3],
            [4, 5, 6],  # zero area, isolated duplicates
            [0, 1, 6],  # zero area, shares vertices with good faces
            [7, 8, 9],
        ]
    )  # zero area, a single point
    out = tmp_path / "degen.ply"
    trimesh.Trimesh(v, f, process=False).export(out)
    for mode in ("auto", "recompute"):
        m = load_mesh(out, normals=mode)
        check_common(m)
        assert len(m.faces) == 7 and len(m.positions) == 10


def test_max_triangles(tmp_path):
    out = tmp_path / "s.obj"
    sphere().export(out)
    assert len(load_mesh(out, max_triangles=320).faces) == 320
    with pytest.raises(MeshError, match="320 triangles"):
        load_mesh(out, max_triangles=319)


def test_bad_normals_mode(tmp_path):
    out = tmp_path / "s.obj"
    sphere().export(out)
    with pytest.raises(MeshError):
        load_mesh(out, normals="flat")


def test_file_type_override(tmp_path):
    out = tmp_path / "model.bin"
    sphere().export(out, file_type="glb")
    assert len(load_mesh(out, file_type="glb").faces) == 320
    with pytest.raises(MeshError, match="unsupported"):
        load_mesh(out)


def test_mixed_textured_and_coloured_parts_are_their_materials(tmp_path):
    """A textured and a coloured part: no single base texture; each part's material holds
    its own (the red factor; the texture, sampled through uv0 as through the file's UVs)."""
    rng = np.random.default_rng(3)
    tex = Image.fromarray(rng.integers(0, 256, (16, 32, 3), dtype=np.uint8))
    a = trimesh.creation.box()
    uv = rng.random((len(a.vertices), 2))
    a.visual = trimesh.visual.TextureVisuals(
        uv=uv, material=trimesh.visual.material.PBRMaterial(baseColorTexture=tex)
    )
    b = trimesh.creation.box()
    b.apply_translation([3, 0, 0])
    b.visual = trimesh.visual.TextureVisuals(
        material=trimesh.visual.material.PBRMaterial(baseColorFactor=[255, 0, 0, 255])
    )
    scene = trimesh.Scene()
    scene.add_geometry(a, geom_name="textured", node_name="textured")
    scene.add_geometry(b, geom_name="red", node_name="red")
    out = tmp_path / "mixed.glb"
    scene.export(out)
    m = load_mesh(out)
    check_common(m)
    assert set(m.groups) == {"textured", "red"}
    mat = lambda part: m.materials[m.face_material[m.groups[part][0]]]
    red = mat("red")
    assert red.base_texture is None
    np.testing.assert_allclose(red.base_factor, [1, 0, 0, 1], atol=1e-6)
    # the textured part: its material's texture through uv0 is the file's texture
    ref = _image_to_linear_premul(tex)
    pixels = m.textures[mat("textured").base_texture].pixels
    back = trimesh.load(str(out), force="scene", process=False).geometry["textured"]
    fi = m.groups["textured"]
    bary = rng.dirichlet([1, 1, 1], len(fi))[:, :, None]
    got = sample(pixels, (m.uv0[m.faces[fi]].astype(np.float64) * bary).sum(1))
    want = sample(ref, (np.asarray(back.visual.uv)[back.faces] * bary).sum(1))
    assert (np.abs(got - want).max(axis=1) > 0.02).mean() < 0.05


def test_untextured_parts_take_their_factor_once(tmp_path):
    """Two untextured OBJ parts of different Kd: each part's material holds its factor
    (sRGB Kd decoded), nothing is baked into vertex colours, so a part's base colour is
    its factor, not the factor times itself."""
    (tmp_path / "two.mtl").write_text("newmtl grey\nKd 0.5 0.5 0.5\nnewmtl white\nKd 1 1 1\n")
    (tmp_path / "two.obj").write_text(
        "mtllib two.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nv 3 0 0\nv 2 1 0\n"
        "usemtl grey\nf 1 2 3\nusemtl white\nf 4 5 6\n"
    )
    m = load_mesh(tmp_path / "two.obj")
    check_common(m)
    assert m.colors is None
    grey = srgb_decode(np.array(128 / 255))  # trimesh keeps Kd as 8-bit, round(0.5 * 255)
    by_x = {float(m.positions[m.faces[f, 0], 0]): m.face_material[f] for f in range(2)}
    for x, want in ((0.0, grey), (2.0, 1.0)):
        mt = m.materials[by_x[x]]
        base, _ = base_and_alpha(
            material_shading(mt, m, CelSpec(), "auto", "job", "none"), None, m.colors
        )
        np.testing.assert_allclose(base[0], [want] * 3, rtol=1e-6)

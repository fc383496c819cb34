"""Materials per primitive (io/materials.py, io/mtoon.py): glTF core terms, the texture
transform applied to the UVs, unlit, and MToon 0.x / 1.0 read to the same parameters."""

from __future__ import annotations

import numpy as np
import pytest

from tests.support.avatars import demo_folder, godette
from tsuya.demo import avatar
from tsuya.demo.glb import GlbBuilder
from tsuya.io.materials import apply_texture_transform
from tsuya.io.meshes import load_mesh


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demo_folder(tmp_path_factory)


def by_name(m):
    return {x.name: x for x in m.materials}


@pytest.mark.parametrize("version", ["0", "1"])
def test_demo_materials(demo, version):
    m = load_mesh(demo / f"avatar_vrm{version}.vrm")
    mats = by_name(m)
    assert set(mats) == set(avatar.MTOON)
    assert mats["HairCards"].alpha_mode == "MASK" and mats["HairCards"].alpha_cutoff == 0.5
    assert mats["Lashes"].alpha_mode == "BLEND" and not mats["Lashes"].z_write
    assert mats["Skin"].alpha_mode == "OPAQUE" and not mats["Skin"].double_sided
    assert mats["HairCards"].double_sided and mats["Hair"].double_sided
    for name, (shade, shift, toony) in avatar.MTOON.items():
        mt = mats[name].mtoon
        assert mt.version == ("0.x" if version == "0" else "1.0")
        # the 1.0 ramp, linearstep(-1 + toony, 1 - toony, N.L + shift), in N.L terms
        np.testing.assert_allclose(mt.ramp, (-1 + toony - shift, 1 - toony - shift), atol=1e-9)
        np.testing.assert_allclose(mt.shade_color, shade, atol=1e-6)  # 0.x: sRGB decoded
        assert not mats[name].unlit  # MToon wins over the 0.x file's unlit fallback
        outlined = name in ("Skin", "Cloth", "Hair")
        assert (mt.outline_mode == "world") == outlined
        if outlined:
            assert mt.outline_width == pytest.approx(avatar.OUTLINE_WIDTH)
    # textures decoded once per glTF texture, the shade texture the atlas itself
    assert mats["Skin"].mtoon.shade_texture == mats["Skin"].base_texture
    assert len(m.textures) == 4


def test_godette_materials():
    m = load_mesh(godette())
    mats = by_name(m)
    assert mats["GodotLogo"].alpha_mode == "BLEND" and mats["GodotLogo"].unlit
    assert mats["Body"].mtoon.outline_mode == "screen" and mats["Body"].mtoon.outline_rule == "0.x"
    assert mats["Body"].mtoon.outline_width == pytest.approx(0.005)  # _OutlineWidth 0.5 x 0.01
    assert mats["Backpack"].mtoon is None and not mats["Backpack"].unlit
    tex = {t.name: t for t in m.textures}
    assert tex["512-icon"].nearest and not tex["BasePaletteTexture"].nearest  # samplers


def test_texture_transform_on_the_uvs(tmp_path):
    """uv0 is TEXCOORD_0 through KHR_texture_transform (T * R * S in glTF's v-down UVs,
    R = [[cos, sin], [-sin, cos]] as the Khronos sample viewer applies it)."""
    tt = {"offset": [0.25, 0.5], "rotation": np.pi / 2, "scale": [2.0, 0.5]}
    g = GlbBuilder()
    t = g.texture(np.full((4, 4, 4), 255, np.uint8), "white")
    mat = g.material(
        {
            "name": "m",
            "pbrMetallicRoughness": {
                "baseColorTexture": {"index": t, "extensions": {"KHR_texture_transform": tt}}
            },
        }
    )
    uv_gl = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])  # glTF (0,0), (1,0), (1,1)
    pos = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], float)
    g.node(
        "q",
        mesh=g.mesh("q", [g.primitive(pos, np.tile([0, 0, 1.0], (3, 1)), [[0, 1, 2]], mat, uv_gl)]),
    )
    g.uses("KHR_texture_transform")
    g.write(tmp_path / "tt.glb")
    m = load_mesh(tmp_path / "tt.glb")
    # by hand, in glTF UVs (u, v down): u' = cos*sx*u + sin*sy*v + ox, v' = -sin*sx*u + cos*sy*v + oy
    want_gltf = [[0.25, 0.5], [0.25, -1.5], [0.75, -1.5]]
    got_gltf = np.stack([m.uv0[:, 0], 1.0 - m.uv0[:, 1]], 1)
    np.testing.assert_allclose(got_gltf, want_gltf, atol=1e-6)
    assert m.materials[0].texture_transform["rotation"] == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(apply_texture_transform(uv_gl, None), uv_gl)


def test_obj_parts_get_two_sided_materials(tmp_path):
    import trimesh

    trimesh.creation.box().export(tmp_path / "b.obj")
    m = load_mesh(tmp_path / "b.obj")
    assert len(m.materials) == 1 and m.materials[0].double_sided
    assert (m.face_material == 0).all() and m.vrm is None and m.turn == 0.0

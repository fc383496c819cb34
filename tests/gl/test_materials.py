"""The frame pass's materials measured against the float64 reference (method/reference.py
with a `Surface`): MToon cel per material, MASK cut-outs, BLEND with the highlight over it,
outlines (world and both screen rules), doubleSided, KHR_texture_transform and unlit, on
the demo avatar (VRM 0.x and 1.0) and on Godette.

GL renders without anti-aliasing, so each pixel is its centre's sample, and the reference
is traced with one sample per pixel (ss = 1) through the same centre: a pixel differs only
where float32 and float64 fall on either side of an edge (an alpha cut, a silhouette, the
cel terminator). Bounds: the share of pixels off by more than 0.05 in some RGBA channel,
and the RMSE of all the other pixels (half-float targets and textures), measured on
llvmpipe (Mesa 22.3.6):
  demo avatar (both versions), head / bangs / lashes / side, outlines:  off <= 0.41 %,
  rest RMSE <= 0.0003; Godette bust 128^2 (0.x screen outlines, BLEND logo): off 0.62 %,
  rest RMSE 0.0005. The bounds are 1.2 % and 0.006.
Textures are sampled at level 0 in both (the reference has no mipmaps; see
tests/support/avatars.py).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.support.avatars import demo_folder, gl_and_reference, godette
from tsuya.spec import parse_spec

OFF_MAX, RMSE_REST = 0.012, 0.006  # see the module docstring


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demo_folder(tmp_path_factory)


def check(gl, ref, failure_dir, name, off_max=OFF_MAX, rmse_max=RMSE_REST):
    """The share of pixels off by more than 0.05 (edges that float32 and float64 put on
    different sides) and the RMSE of all the others (the steady error: half floats)."""
    g, r = gl["beauty"], ref["beauty"]
    d = np.abs(g - r)
    bad = d.max(axis=-1) > 0.05
    off = float(bad.mean())
    rmse = float(np.sqrt(np.mean(d[~bad] ** 2)))
    print(f"{name}: off {100 * off:.2f} %, rmse of the rest {rmse:.4f}")
    if rmse > rmse_max or off > off_max:
        failure_dir.save_diff(name, r, g)
    assert rmse <= rmse_max and off <= off_max, (name, rmse, off)
    return rmse, off


def job(mesh, base, camera=None, **top):
    d = {
        "mesh": {"path": str(mesh)},
        "resolution": [128, 128],
        "camera": camera or {"frame": "head"},
        "light": {"rx": -20, "ry": 40},
        # one sample per pixel, as the reference takes (`aa: auto` would supersample the
        # avatars' cel steps)
        "aa": {"mode": "none"},
        "outputs": {"exr": {"aovs": ["diffuse", "highlight", "N"]}, "png": None},
    }
    d.update(top)
    return parse_spec(d, base, sandbox=False)


# close-ups of the demo avatar: the bangs (hair cards, MASK), the lashes (BLEND), the side
VIEWS = {
    "head": {"frame": "head"},
    "bangs": {"target": [0.0, 1.49, 0.1], "distance": 0.35, "fov": 20},
    "lashes": {"target": [0.04, 1.46, 0.1], "distance": 0.3, "fov": 12},
    "side": {"frame": "head", "ry": 70, "rx": -15},
}


@pytest.mark.parametrize("view", list(VIEWS))
@pytest.mark.parametrize("version", ["0", "1"])
def test_demo_avatar_against_reference(engine, demo, failure_dir, version, view):
    mesh = demo / f"avatar_vrm{version}.vrm"
    gl, ref, scene = gl_and_reference(engine, job(mesh, demo, VIEWS[view]))
    assert scene.cel_source == "material" and scene.has_outlines
    check(gl, ref, failure_dir, f"demo{version}_{view}")
    # the view shows what it is meant to: real coverage, alpha 0/1 or a BLEND's alpha
    assert 0.05 < float((gl["beauty"][..., 3] > 0.5).mean()) <= 1.0


def test_hair_cards_cut_and_show_what_is_behind(engine, demo, failure_dir):
    mesh = demo / "avatar_vrm1.vrm"
    gl, ref, scene = gl_and_reference(engine, job(mesh, demo, VIEWS["bangs"]))
    mats, fm = scene.mesh.material_table()
    names = np.array([m.name for m in mats])
    fid = ref["face_id"]
    shown = np.where(fid >= 0, names[fm[np.maximum(fid, 0)]], "")
    # the close-up shows cards AND, through their cut gaps, the hair cap or the forehead
    assert (shown == "HairCards").mean() > 0.1
    assert np.isin(shown, ["Hair", "Skin"]).mean() > 0.05
    check(gl, ref, failure_dir, "cards")


def test_lashes_blend_with_their_alpha(engine, demo, failure_dir):
    mesh = demo / "avatar_vrm1.vrm"
    gl, ref, scene = gl_and_reference(engine, job(mesh, demo, VIEWS["lashes"]))
    mats, fm = scene.mesh.material_table()
    lash = [m.name for m in mats].index("Lashes")
    # the lashes' alpha fades out: dark where it is high, the skin and eye white behind
    # showing through where it is low; the pixel's opaque surface is behind the lash
    rgb = gl["beauty"][..., :3].sum(-1)
    assert (rgb < 0.3).mean() > 0.01
    fid = ref["face_id"]
    behind = fm[np.maximum(fid, 0)] != lash
    assert behind[fid >= 0].all()  # a blended surface is never the data AOVs' surface
    check(gl, ref, failure_dir, "lashes")


def test_highlight_over_a_blended_material_takes_its_alpha(engine, demo, failure_dir):
    band = {
        "texture": "hair_band.png",
        "footprint": [1.0, 1.0],
        "background": {"color": [1.0, 1.0, 1.0, 1.0]},
        "gamma": 0.0,
        "mask": {"materials": ["Lashes"]},
    }
    j = job(demo / "avatar_vrm1.vrm", demo, VIEWS["lashes"], highlights=[band])
    gl, ref, _ = gl_and_reference(engine, j)
    hl = gl["highlight"]
    # the white layer covers the lashes only, at their alpha (so never fully opaque there)
    a = hl[..., 3]
    assert a.max() > 0.3 and a.max() < 1.0
    assert (np.abs(hl[..., 3] - ref["highlight"][..., 3]) > 0.05).mean() < 0.01
    check(gl, ref, failure_dir, "lash_highlight")


def test_outlines_ring_the_silhouette(engine, demo, failure_dir):
    mesh = demo / "avatar_vrm1.vrm"
    with_ol, ref, _ = gl_and_reference(engine, job(mesh, demo))
    without, _, scene = gl_and_reference(engine, job(mesh, demo, outline="none"))
    assert not scene.has_outlines
    grew = (with_ol["beauty"][..., 3] > 0.5) & (without["beauty"][..., 3] < 0.5)
    assert grew.sum() > 30  # the hull adds a rim outside the silhouette
    from scipy.ndimage import binary_dilation

    near = binary_dilation(without["beauty"][..., 3] > 0.5, iterations=3)
    assert (grew & ~near).sum() == 0  # and nothing far from it
    check(gl=with_ol, ref=ref, failure_dir=failure_dir, name="outline")


@pytest.mark.parametrize("mode", ["screen", "world"])
def test_job_outline_against_reference(engine, demo, failure_dir, mode):
    width = 0.01 if mode == "screen" else 0.004
    ol = {"width": width, "mode": mode, "color": [0.9, 0.1, 0.1], "lighting_mix": 0.5}
    gl, ref, scene = gl_and_reference(engine, job(demo / "avatar_vrm0.vrm", demo, outline=ol))
    assert all(
        s.outline is not None
        for s, m in zip(scene.shading, scene.materials)
        if m.alpha_mode != "BLEND"
    )
    red = (
        (gl["beauty"][..., 0] > 0.3) & (gl["beauty"][..., 1] < 0.15) & (gl["beauty"][..., 3] > 0.5)
    )
    assert red.sum() > 50
    check(gl, ref, failure_dir, f"job_outline_{mode}")


def test_cel_source_job_uses_the_jobs_cel(engine, demo, failure_dir):
    mesh = demo / "avatar_vrm1.vrm"
    cel = {
        "source": "job",
        "threshold": 0.0,
        "softness": 0.0,
        "lit": [1, 1, 1],
        "shade": [0.2, 0.2, 0.2],
    }
    gl, ref, scene = gl_and_reference(engine, job(mesh, demo, cel=cel, outline="none"))
    assert scene.cel_source == "job"
    assert all(s.cel.ramp == "smooth" and s.cel.shade == (0.2, 0.2, 0.2) for s in scene.shading)
    mat, _, _ = gl_and_reference(engine, job(mesh, demo, outline="none"))
    assert float(np.abs(mat["diffuse"] - gl["diffuse"]).max()) > 0.1  # not MToon's shading
    check(gl, ref, failure_dir, "cel_job")


def test_godette_against_reference(engine, failure_dir):
    path = godette()
    gl, ref, scene = gl_and_reference(engine, job(path, path.parent, {"frame": "auto"}))
    assert scene.fit.frame == "bust" and scene.mesh.turn == 180.0
    check(gl, ref, failure_dir, "godette")


# --------------------------------------------------------------- small synthetic files


def _quad_file(path, material: dict, texture=None, uv_span=1.0):
    """A 1 x 1 quad in the z = 0 plane facing +Z, UVs [0, uv_span]^2."""
    from tsuya.demo.glb import GlbBuilder

    g = GlbBuilder()
    if texture is not None:
        t = g.texture(texture, "tex")
        material.setdefault("pbrMetallicRoughness", {})["baseColorTexture"] = {
            "index": t,
            **material.pop("_texinfo", {}),
        }
    mi = g.material(material)
    pos = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]], float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float) * uv_span
    prim = g.primitive(pos, np.tile([0, 0, 1.0], (4, 1)), [[0, 1, 2], [0, 2, 3]], mi, uv)
    g.node("quad", mesh=g.mesh("quad", [prim]))
    if any("KHR" in k for k in (material.get("extensions") or {})):
        g.uses(*material["extensions"])
    g.write(path)
    return path


def _quadrants(n=16) -> np.ndarray:
    img = np.zeros((n, n, 4), np.uint8)
    h = n // 2
    img[:h, :h], img[:h, h:] = (255, 0, 0, 255), (0, 255, 0, 255)  # top: red | green
    img[h:, :h], img[h:, h:] = (0, 0, 255, 255), (255, 255, 255, 255)  # bottom: blue | white
    return img


def _quad_job(path, ry=0.0, **top):
    d = {
        "mesh": {"path": path.name},
        "resolution": [64, 64],
        "camera": {"ry": ry, "projection": "orthographic", "ortho_height": 1.0},
        "light": {"rx": 0, "ry": 0},
        "cel": {"lit": [1, 1, 1], "shade": [1, 1, 1]},
        "outputs": {"exr": {"aovs": ["diffuse"]}, "png": None},
    }
    d.update(top)
    return parse_spec(d, path.parent)


@pytest.mark.parametrize("double_sided", [False, True])
def test_double_sided(engine, tmp_path, failure_dir, double_sided):
    q = _quad_file(tmp_path / "q.glb", {"name": "m", "doubleSided": double_sided})
    gl, ref, _ = gl_and_reference(engine, _quad_job(q, ry=180.0))  # seen from behind
    cover = float((gl["beauty"][..., 3] > 0.5).mean())
    assert cover > 0.9 if double_sided else cover == 0.0
    check(gl, ref, failure_dir, f"double_sided_{double_sided}")


def test_texture_transform_places_the_texture(engine, tmp_path, failure_dir):
    # offset by half a texture in u: the left half of the quad shows the texture's right
    # half (green over white), rotated by 90 degrees as KHR_texture_transform turns it
    info = {
        "extensions": {
            "KHR_texture_transform": {"offset": [0.5, 0.0], "rotation": 0.0, "scale": [1.0, 1.0]}
        }
    }
    mat = {"name": "m", "_texinfo": info}
    q = _quad_file(tmp_path / "t.glb", mat, texture=_quadrants())
    gl, ref, _ = gl_and_reference(engine, _quad_job(q))
    px = gl["diffuse"]
    np.testing.assert_allclose(px[16, 16, :3], [0, 1, 0], atol=1e-3)  # top left: green
    np.testing.assert_allclose(px[48, 48, :3], [0, 0, 1], atol=1e-3)  # bottom right: blue
    check(gl, ref, failure_dir, "texture_transform")


def test_unlit_is_the_base_colour(engine, tmp_path):
    mat = {
        "name": "flat",
        "pbrMetallicRoughness": {"baseColorFactor": [0.2, 0.4, 0.6, 1.0]},
        "extensions": {"KHR_materials_unlit": {}},
    }
    q = _quad_file(tmp_path / "u.glb", mat)
    for light in ({"rx": 0, "ry": 0}, {"rx": 0, "ry": 180}):  # lit from the front, behind
        j = _quad_job(q, light=light, cel={"lit": [1, 1, 1], "shade": [0.1, 0.1, 0.1]})
        gl, _, _ = gl_and_reference(engine, j)
        np.testing.assert_allclose(gl["diffuse"][32, 32, :3], [0.2, 0.4, 0.6], atol=2e-3)
    lit = dict(mat, extensions={})
    q2 = _quad_file(tmp_path / "l.glb", lit)
    j = _quad_job(q2, light={"rx": 0, "ry": 180}, cel={"lit": [1, 1, 1], "shade": [0.1, 0.1, 0.1]})
    gl, _, _ = gl_and_reference(engine, j)
    np.testing.assert_allclose(gl["diffuse"][32, 32, :3], [0.02, 0.04, 0.06], atol=2e-3)


def test_no_nan_anywhere(engine, demo):
    j = job(demo / "avatar_vrm0.vrm", demo, {"frame": "full", "rx": 89.9})
    gl, _, _ = gl_and_reference(engine, j)
    for v in gl.values():
        assert np.isfinite(v).all()
    json.dumps({})

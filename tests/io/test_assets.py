"""The real meshes of ../shared/assets through the whole pipeline at 128 x 128.

The assets are used in place (never copied): the job folder is the assets folder itself,
the highlight texture is one of its images (suzanne/suzanne_preview.png, 256 x 160 RGBA)
and the output goes to tmp_path through `out_dir`.
"""

from __future__ import annotations

import colorsys
from pathlib import Path

import numpy as np
import pytest

from tests.support.paths import SHARED_ASSETS
from tsuya.io.images import read_pixels_raw
from tsuya.io.meshes import load_mesh
from tsuya.rendering.batch import render_job
from tsuya.spec import parse_spec

ASSETS = SHARED_ASSETS
TEXTURE = "suzanne/suzanne_preview.png"

GODETTE = "godette_vrm/Godette_vrm_v4.vrm"
BOXVC = "boxvertexcolors/BoxVertexColors.gltf"
BADNORMALS = "gltf_hard/BoxBadNormals.glb"

# alpha > 0.5 fraction at 128 x 128 with the auto-fit camera, measured on llvmpipe at
# (rx, ry) = (0, 0) and (20, 45); the ranges hold both with about 30 % to spare.
COVERAGE = {
    GODETTE: (0.07, 0.15),  # measured 0.110, 0.105
    "spot/spot.obj": (0.08, 0.22),  # 0.124, 0.166
    "suzanne/suzanne.obj": (0.10, 0.20),  # 0.147, 0.143
    "teapot/teapot.obj": (0.09, 0.17),  # 0.128, 0.131
    BADNORMALS: (0.28, 0.52),  # 0.353, 0.434
    BOXVC: (0.28, 0.52),  # 0.353, 0.434
}


def asset(rel: str) -> str:
    if not (ASSETS / rel).is_file() or not (ASSETS / TEXTURE).is_file():
        pytest.skip(f"shared asset missing: {ASSETS / rel}")
    return rel


def render(engine, tmp_path: Path, d: dict):
    job = parse_spec(d, ASSETS)
    m = render_job(job, out_dir=tmp_path, engine=engine)
    px, info = read_pixels_raw(tmp_path / m["frames"][0]["files"]["exr"])
    assert int(np.count_nonzero(~np.isfinite(px))) == 0
    return m, {c: px[..., i] for i, c in enumerate(info["channels"])}


def job(rel: str, camera=(0.0, 0.0), layer=None, **top) -> dict:
    lay = {"texture": TEXTURE, "footprint": [0.3, 0.3], "gamma": 0.8}
    lay.update(layer or {})
    d = {
        "mesh": {"path": rel},
        "resolution": [128, 128],
        "camera": {"rx": camera[0], "ry": camera[1], "frame": "full"},
        "highlights": [lay],
        "outputs": {"exr": {"aovs": ["highlight", "N"]}, "png": None},
    }
    d.update(top)
    return d


@pytest.mark.parametrize("camera", [(0.0, 0.0), (20.0, 45.0)], ids=["front", "above_right"])
@pytest.mark.parametrize("rel", list(COVERAGE))
def test_asset_renders(engine, tmp_path, rel, camera):
    m, ch = render(engine, tmp_path, job(asset(rel), camera))
    cover = ch["A"] > 0.5
    lo, hi = COVERAGE[rel]
    assert lo <= float(cover.mean()) <= hi
    # model normals are unit vectors wherever the mesh is (bad stored normals repaired)
    n = np.stack([ch["N.X"], ch["N.Y"], ch["N.Z"]], -1)[ch["A"] == 1.0]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=2e-3)
    # the beauty is the highlight over an opaque diffuse: alpha is 0 or 1 off the edges
    assert float(ch["A"].max()) == 1.0
    assert m["mesh"]["faces"] == len(load_mesh(ASSETS / rel).faces)


def test_bad_normals_box_faces_the_camera(engine, tmp_path):
    _, ch = render(engine, tmp_path, job(asset(BADNORMALS)))
    # seen head-on, the box's front face fills the middle: N = +Z there (view space)
    n = np.stack([ch["N.X"], ch["N.Y"], ch["N.Z"]], -1)[54:74, 54:74]
    np.testing.assert_allclose(
        n.reshape(-1, 3), np.broadcast_to([0.0, 0.0, 1.0], (400, 3)), atol=1e-3
    )


def test_godette_highlight_masked_to_face_mesh(engine, tmp_path):
    rel = asset(GODETTE)
    mesh = load_mesh(ASSETS / rel)
    face = mesh.groups["FaceMesh"]
    assert len(face) == 742
    # an opaque white background: wherever the mask lets the layer through, highlight.A = 1
    # (no outlines: the outline hull carries no highlight)
    layer = {"footprint": [1.0, 1.0], "background": {"color": [1.0, 1.0, 1.0, 1.0]}}
    # one setting for all three (at `auto` each mask may measure its own)
    at = {"outline": "none", "env": {"mode": "direct"}, "aa": {"mode": "ssaa", "samples": 2}}
    _, masked = render(
        engine,
        tmp_path / "face",
        job(rel, layer={**layer, "mask": {"groups": ["FaceMesh"]}}, **at),
    )
    _, whole = render(engine, tmp_path / "all", job(rel, layer=layer, **at))
    _, ranged = render(
        engine,
        tmp_path / "range",
        job(
            rel,
            layer={**layer, "mask": {"ranges": [[int(face.min()), int(face.max()) + 1]]}},
            **at,
        ),
    )
    body = whole["A"] > 0.5
    hl = masked["highlight.A"] > 0.5
    assert 0.14 < float(hl.sum() / body.sum()) < 0.25  # measured 0.190
    assert float(whole["highlight.A"][whole["A"] == 1.0].min()) > 0.99  # no mask: everywhere
    assert not (hl & ~body).any()
    # FaceMesh is the head (face and hair): the top of the figure
    rows = np.flatnonzero(body.any(axis=1))
    hrows = np.flatnonzero(hl.any(axis=1))
    top, height = rows.min(), rows.max() - rows.min()
    assert hrows.min() - top <= 2
    assert hrows.max() - top < 0.45 * height
    # the same faces as a face range give the same picture
    np.testing.assert_array_equal(masked["highlight.A"], ranged["highlight.A"])


def test_godette_unknown_group_names_the_field(engine, tmp_path):
    from tsuya.errors import SpecError

    d = job(asset(GODETTE), layer={"mask": {"groups": ["Hair"]}})
    with pytest.raises(SpecError) as e:
        render_job(parse_spec(d, ASSETS), out_dir=tmp_path, engine=engine)
    assert e.value.field == "highlights[0].mask.groups"
    assert "no part 'Hair'" in e.value.reason and "FaceMesh" in e.value.reason


def hue(rgb) -> float:
    return 360.0 * colorsys.rgb_to_hsv(*[float(c) for c in rgb])[0]


def test_box_vertex_colours(engine, tmp_path):
    rel = asset(BOXVC)
    # flat white light and shade: the diffuse is the vertex colour itself
    d = job(
        rel,
        layer={"footprint": [0.01, 0.01]},
        cel={"base": "vertex", "lit": [1, 1, 1], "shade": [1, 1, 1]},
        outputs={"exr": {"aovs": ["diffuse"]}, "png": None},
    )
    _, ch = render(engine, tmp_path, d)
    diffuse = np.stack([ch["diffuse.R"], ch["diffuse.G"], ch["diffuse.B"]], -1)
    cover = ch["A"] == 1.0
    ys, xs = np.nonzero(cover)
    y0, y1, x0, x1 = ys.min() + 3, ys.max() - 3, xs.min() + 3, xs.max() - 3
    # the front face (z = 1) seen head-on: x right, y up; its corner colours are
    # (0,1,1) cyan top left, (0,0,1) blue bottom left, (1,0,1) magenta bottom right,
    # (1,1,1) white top right (COLOR_0, linear)
    assert hue(diffuse[y1, x0]) == pytest.approx(240.0, abs=8.0)  # blue
    assert hue(diffuse[y0, x0]) == pytest.approx(180.0, abs=8.0)  # cyan
    assert hue(diffuse[y1, x1]) == pytest.approx(300.0, abs=8.0)  # magenta
    assert float(diffuse[y0, x1].min()) > 0.85  # white
    np.testing.assert_allclose(diffuse[y1, x0], [0.0, 0.0, 1.0], atol=0.1)


def test_box_vertex_base_on_a_mesh_without_colours(engine, tmp_path):
    from tsuya.errors import SpecError

    d = job(asset("suzanne/suzanne.obj"), cel={"base": "vertex"})
    with pytest.raises(SpecError) as e:
        render_job(parse_spec(d, ASSETS), out_dir=tmp_path, engine=engine)
    assert e.value.field == "cel.base"
    assert "no vertex colours" in e.value.reason

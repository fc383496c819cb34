"""Hard cases through the whole pipeline (spec -> mesh -> GL -> files).

Every failure must be a tsuya error naming the field with a key phrase of the reason;
every success must leave no NaN/Inf in any channel of the files read back with
OpenImageIO.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tsuya.errors import ImageError, MeshError, SpecError
from tsuya.io.images import HALF_MAX, read_pixels_raw, write_exr, write_png
from tsuya.rendering.batch import render_job
from tsuya.spec import parse_spec

# ------------------------------------------------------------------ helpers


def write_obj(path: Path, v: np.ndarray, f: np.ndarray, vn: np.ndarray | None = None) -> Path:
    """OBJ with exact float64 positions (repr round-trips), 0-based faces in."""
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(v, dtype=np.float64).tolist()]
    if vn is not None:
        lines += [f"vn {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vn, dtype=np.float64).tolist()]
        lines += [
            f"f {a + 1}//{a + 1} {b + 1}//{b + 1} {c + 1}//{c + 1}"
            for a, b, c in np.asarray(f).tolist()
        ]
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(f).tolist()]
    path.write_text("\n".join(lines) + "\n")
    return path


def sphere(sub: int = 3):
    m = trimesh.creation.icosphere(subdivisions=sub, radius=1.0)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces)


def grid_plane():
    """3x3 vertices in z = 0 over [-1, 1]^2 (centre vertex at the origin), 8 triangles."""
    xs = np.array([-1.0, 0.0, 1.0])
    v = np.array([(x, y, 0.0) for y in xs for x in xs])
    f = []
    for j in range(2):
        for i in range(2):
            a = 3 * j + i
            f += [(a, a + 1, a + 4), (a, a + 4, a + 3)]
    return v, np.array(f)


def square_png(path: Path, n: int = 8, value: int = 255) -> Path:
    write_png(path, np.full((n, n, 4), value, np.uint8))
    return path


def spec(mesh: str = "m.obj", texture: str = "h.png", res=(64, 64), layer=None, **top) -> dict:
    lay = {"texture": texture}
    lay.update(layer or {})
    d = {
        "mesh": {"path": mesh},
        "resolution": list(res),
        "highlights": [lay],
        # dark cel colours, so the highlight stands out of the diffuse
        "cel": {"lit": [0.2, 0.2, 0.2], "shade": [0.1, 0.1, 0.1]},
        "outputs": {"exr": {"aovs": []}, "png": {"bits": 8}},
    }
    d.update(top)
    return d


def all_outputs(out: Path, manifest: dict) -> dict[str, tuple[np.ndarray, dict]]:
    """Every file of every frame, read back with OIIO; asserts all finite."""
    read = {}
    for rec in manifest["frames"]:
        for _kind, name in rec["files"].items():
            px, info = read_pixels_raw(out / name)
            bad = int(np.count_nonzero(~np.isfinite(px)))
            assert (name, bad) == (name, 0)
            read[name] = (px, info)
    return read


def render(engine, tmp_path: Path, d: dict, out="out", frames=None):
    job = parse_spec(d, tmp_path)
    m = render_job(job, frames=frames, out_dir=tmp_path / out, engine=engine)
    return m, all_outputs(tmp_path / out, m)


def channel(px_info, name: str) -> np.ndarray:
    px, info = px_info
    return px[..., info["channels"].index(name)]


def rgba(px_info) -> np.ndarray:
    return np.stack([channel(px_info, c) for c in "RGBA"], axis=-1)


# ------------------------------------------------------------------ pseudo-normal centre

# Odd resolution: pixel (32, 32) of 65 has its centre exactly on the view axis, where the
# auto-fit camera (bbox centre target, +Z) sees the plane's centre vertex (0, 0, 0).
C = 32
RES = (65, 65)


def plane_job(tmp_path, gamma, center):
    write_obj(tmp_path / "m.obj", *grid_plane())
    # an opaque white highlight straight ahead of N (R = +Z at the centre), black around
    square_png(tmp_path / "h.png")
    return spec(
        res=RES,
        layer={"gamma": gamma, "center": center, "footprint": [0.1, 0.1]},
        light={"rx": 0.0, "ry": 0.0},
        outputs={"exr": {"aovs": ["N", "Nb"]}, "png": None},
        # pixel centres: the degenerate point is the centre pixel's own (aa auto's edge
        # filter, SSAA 2, would average four samples around it)
        aa={"mode": "none"},
    )


@pytest.mark.parametrize(
    "gamma, center",
    [
        (1.0, [0.0, 0.0, 0.0]),  # O on the surface: O equals the centre vertex
        (0.5, [0.0, 0.0, 1.0]),  # O in front: N* = -N at the centre, the blend vanishes
    ],
    ids=["O_on_vertex", "O_in_front_gamma_half"],
)
def test_degenerate_pseudo_normal_falls_back_to_N(engine, tmp_path, gamma, center):
    _m, files = render(engine, tmp_path, plane_job(tmp_path, gamma, center), out="deg")
    _, ref = render(engine, tmp_path, plane_job(tmp_path, 0.0, center), out="ref")
    px, ref_px = files["frame.0001.exr"], ref["frame.0001.exr"]
    nb = np.stack([channel(px, f"Nb.{c}") for c in "XYZ"], -1)
    n = np.stack([channel(px, f"N.{c}") for c in "XYZ"], -1)
    np.testing.assert_allclose(n[C, C], [0.0, 0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(nb[C, C], n[C, C], atol=1e-6)  # fell back to N
    np.testing.assert_allclose(rgba(px)[C, C], rgba(ref_px)[C, C], atol=2e-3)
    np.testing.assert_allclose(rgba(px)[C, C], [1.0, 1.0, 1.0, 1.0], atol=2e-3)  # the highlight
    # elsewhere the pseudo normal really bends Nb away from N (the case is not trivial)
    assert float(np.abs(nb[C, C + 8] - n[C, C + 8]).max()) > 0.3
    # Nb is a unit vector wherever the plane is
    cover = channel(px, "A") > 0.5
    np.testing.assert_allclose(np.linalg.norm(nb[cover], axis=1), 1.0, atol=1e-4)


# ------------------------------------------------------------------ far away, tiny, huge


def _beauty(engine, tmp_path, v, f, name):
    d = tmp_path / name
    d.mkdir()
    write_obj(d / "m.obj", v, f)
    square_png(d / "h.png")
    _, files = render(
        engine,
        d,
        spec(
            res=(96, 96),
            layer={"gamma": 0.8, "footprint": [0.3, 0.2]},
            outputs={"exr": {"aovs": []}, "png": None},
        ),
    )
    return rgba(files["frame.0001.exr"])


# Stated tolerance: max |difference| of any beauty channel <= 1e-3 (8 half-float steps at
# 0.2) and mean <= 1e-6. Measured on llvmpipe: bit-identical for +1e6 and x1e4; x1e-4
# differs in 3 pixel channels by one half step (1.2e-4), mean 1e-8.
@pytest.mark.parametrize("kind, value", [("translate", 1e6), ("scale", 1e-4), ("scale", 1e4)])
def test_translated_or_scaled_mesh_renders_the_same(engine, tmp_path, kind, value):
    v, f = sphere(3)
    v = v * [1.0, 0.8, 0.6]  # not a sphere, so a wrong fit or O would show
    ref = _beauty(engine, tmp_path, v, f, "ref")
    moved = v + value if kind == "translate" else v * value
    got = _beauty(engine, tmp_path, moved, f, "moved")
    assert 0.2 < float((ref[..., 3] > 0.5).mean()) < 0.3  # measured 0.2435
    diff = np.abs(got.astype(np.float64) - ref)
    assert float(diff.max()) <= 1e-3
    assert float(diff.mean()) <= 1e-6


# ------------------------------------------------------------------ bad / odd geometry


def test_degenerate_and_zero_area_triangles_render(engine, tmp_path):
    v, f = sphere(2)
    n = len(v)
    extra_v = np.array([[0.0, 0.0, 1.2], [0.5, 0.0, 1.2], [1.0, 0.0, 1.2]])  # collinear
    v = np.vstack([v, extra_v])
    f = np.vstack([f, [[n, n + 1, n + 2], [0, 0, 1], [5, 5, 5], [n, n, n + 2]]])
    write_obj(tmp_path / "m.obj", v, f)
    square_png(tmp_path / "h.png")
    m, files = render(
        engine, tmp_path, spec(outputs={"exr": {"aovs": ["N", "Nb", "Z"]}, "png": None})
    )
    assert m["mesh"]["faces"] == len(f)
    px = files["frame.0001.exr"]
    assert 0.1 < float((channel(px, "A") > 0.5).mean()) < 0.6


def test_obj_without_normals_gets_computed_normals(engine, tmp_path):
    v, f = sphere(3)
    write_obj(tmp_path / "m.obj", v, f)  # no vn lines, like the teapot
    assert "vn" not in (tmp_path / "m.obj").read_text()
    square_png(tmp_path / "h.png")
    _, files = render(
        engine, tmp_path, spec(res=(65, 65), outputs={"exr": {"aovs": ["N"]}, "png": None})
    )
    px = files["frame.0001.exr"]
    # the centre of a unit sphere seen from +Z has N = +Z (view space)
    n = np.array([channel(px, f"N.{c}")[32, 32] for c in "XYZ"])
    np.testing.assert_allclose(n, [0.0, 0.0, 1.0], atol=0.02)


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_positions_are_a_mesh_error(engine, tmp_path, bad):
    (tmp_path / "m.obj").write_text(f"v 0 0 0\nv 1 0 0\nv 0 {bad} 0\nf 1 2 3\n")
    square_png(tmp_path / "h.png")
    job = parse_spec(spec(), tmp_path)
    with pytest.raises(MeshError) as e:
        render_job(job, out_dir=tmp_path / "out", engine=engine)
    assert e.value.field == "mesh.path"
    assert "non-finite positions" in e.value.reason


@pytest.mark.parametrize(
    "body",
    ["v 0 0 0\nv 1 0 0\nv 0 1 0\n", "v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2 3\n"],
    ids=["points_only", "lines_only"],
)
def test_mesh_without_triangles_is_a_mesh_error(engine, tmp_path, body):
    (tmp_path / "m.obj").write_text(body)
    square_png(tmp_path / "h.png")
    with pytest.raises(MeshError) as e:
        render_job(parse_spec(spec(), tmp_path), out_dir=tmp_path / "out", engine=engine)
    assert e.value.field == "mesh.path"
    assert "no triangles" in e.value.reason
    assert not list((tmp_path / "out").glob("*.exr"))


# ------------------------------------------------------------------ keys


def key(view_ry, light_ry, u, v=0.5, view_rx=0.0, light_rx=0.0):
    return {
        "view": {"rx": view_rx, "ry": view_ry},
        "light": {"rx": light_rx, "ry": light_ry},
        "u": u,
        "v": v,
    }


def sphere_job(tmp_path, layer, **top):
    write_obj(tmp_path / "m.obj", *sphere(3))
    square_png(tmp_path / "h.png")
    return spec(layer=layer, **top)


def test_keys_at_minus_180_and_180_with_equal_values_merge(engine, tmp_path):
    keys = {
        "interpolation": "smooth",
        "keys": [key(0, -180, 0.3), key(0, 180, 0.3), key(0, 0, 0.6)],
    }
    d = sphere_job(tmp_path, {"keys": keys}, camera={"ry": 0.0}, light={"rx": 0.0, "ry": 90.0})
    job = parse_spec(d, tmp_path)
    assert job.paths[0].u_curve.x.tolist() == [-180.0, 0.0]  # two keys left, not three
    m, _ = render(engine, tmp_path, d)
    u, v = m["frames"][0]["highlights"]["highlight"]
    assert u == pytest.approx(0.45, abs=0.1)  # between the keys at dry 0 and 180
    assert 0.3 < u < 0.6
    assert v == pytest.approx(0.5)


def test_keys_at_minus_180_and_180_with_different_values_name_both(tmp_path):
    keys = {"keys": [key(0, -180, 0.3), key(0, 0, 0.6), key(0, 180, 0.4)]}
    with pytest.raises(SpecError) as e:
        parse_spec(sphere_job(tmp_path, {"keys": keys}), tmp_path)
    assert e.value.field == "highlights[0].keys"
    assert "keys[0]" in e.value.reason and "keys[2]" in e.value.reason
    assert "u=0.3" in e.value.reason and "u=0.4" in e.value.reason


def test_key_file_with_nan_is_a_spec_error(tmp_path):
    (tmp_path / "k.json").write_text(
        '{"version": 1, "keys": [{"view": {"rx": 0, "ry": 0}, '
        '"light": {"rx": 0, "ry": 0}, "u": NaN, "v": 0.5}]}'
    )
    with pytest.raises(SpecError) as e:
        parse_spec(sphere_job(tmp_path, {"keys": "k.json"}), tmp_path)
    assert e.value.field == "highlights[0].keys"
    assert "NaN is not allowed" in e.value.reason
    assert "Traceback" not in str(e.value)
    assert e.value.__cause__ is None and e.value.__suppress_context__


def test_inline_keys_with_inf_name_the_key_field(tmp_path):
    keys = {"keys": [key(0, 0, float("inf"))]}
    with pytest.raises(SpecError) as e:
        parse_spec(sphere_job(tmp_path, {"keys": keys}), tmp_path)
    assert e.value.field == "highlights[0].keys.keys[0].u"
    assert "finite" in e.value.reason


def test_keys_a_thousandth_of_a_degree_apart(engine, tmp_path):
    keys = {
        "interpolation": "smooth",
        "keys": [
            key(0, 10.0, 0.2, 0.3),
            key(0, 10.001, 0.8, 0.7, light_rx=0.001),
            key(0, 100, 0.5, 0.5, light_rx=40.0),
        ],
    }
    d = sphere_job(tmp_path, {"keys": keys}, light={"rx": 0.0005, "ry": 10.0005})
    job = parse_spec(d, tmp_path)
    assert len(job.paths[0].u_curve.x) == 3
    m, _ = render(engine, tmp_path, d)
    u, v = m["frames"][0]["highlights"]["highlight"]
    # monotone cubic between the two close keys: inside their values, no overshoot
    assert 0.2 <= u <= 0.8 and 0.3 <= v <= 0.7
    assert u == pytest.approx(0.5, abs=0.1) and v == pytest.approx(0.5, abs=0.1)


def test_ten_thousand_keys(engine, tmp_path):
    n = 10_000
    ry = np.linspace(-180.0, 180.0, n, endpoint=False)
    keys = {
        "interpolation": "linear",
        "keys": [key(0.0, float(a), float(0.5 + a / 720.0)) for a in ry],
    }
    (tmp_path / "k.json").write_text(json.dumps(keys))
    d = sphere_job(tmp_path, {"keys": "k.json"}, light={"rx": 0.0, "ry": 45.0})
    m, _ = render(engine, tmp_path, d)
    u, v = m["frames"][0]["highlights"]["highlight"]
    assert u == pytest.approx(0.5 + 45.0 / 720.0, abs=1e-9)
    assert v == pytest.approx(0.5)


# ------------------------------------------------------------------ textures


def test_one_by_one_highlight_texture(engine, tmp_path):
    d = sphere_job(
        tmp_path,
        {"footprint": [0.5, 0.5], "gamma": 1.0, "lookup": "normal"},
        light={"rx": 89.0, "ry": 0.0},
    )  # the light from below: the front is shade
    write_png(tmp_path / "h.png", np.array([[[255, 0, 0, 255]]], np.uint8))
    _, files = render(engine, tmp_path, d)
    px = rgba(files["frame.0001.exr"])
    # the centre of the sphere looks straight at the highlight centre: red
    # (bilinear over the 1-texel image and its transparent pad: a tent peaking at 1)
    assert px[32, 32, 0] > 0.95
    np.testing.assert_allclose(px[32, 32, 1:], [0.0, 0.0, 1.0], atol=0.03)


def test_8192x4096_background(engine, tmp_path):
    # mostly constant (cheap to compress); the left half (u' < 0.5) red, the right half blue
    bg = np.zeros((4096, 8192, 3), np.uint8)
    bg[:, :4096] = (255, 0, 0)
    bg[:, 4096:] = (0, 0, 255)
    write_png(tmp_path / "bg.png", bg)
    assert 8192 * 4096 <= 8192 * 8192  # under read_image's default max_pixels
    d = sphere_job(
        tmp_path,
        {
            "footprint": [0.01, 0.01],
            "gamma": 1.0,
            "lookup": "normal",
            "background": {"image": "bg.png"},
        },
        resolution=[64, 64],
    )
    _, files = render(engine, tmp_path, d)
    px = rgba(files["frame.0001.exr"])
    # lookup normal: the sphere's left half (N.x < 0) sees u' < 0.5
    np.testing.assert_allclose(px[32, 22], [1.0, 0.0, 0.0, 1.0], atol=0.01)
    np.testing.assert_allclose(px[32, 42], [0.0, 0.0, 1.0, 1.0], atol=0.01)


def test_background_over_max_pixels_is_an_image_error(engine, tmp_path):
    write_png(tmp_path / "bg.png", np.zeros((8193, 8192, 1), np.uint8))
    d = sphere_job(tmp_path, {"background": {"image": "bg.png"}})
    with pytest.raises(ImageError) as e:
        render_job(parse_spec(d, tmp_path), out_dir=tmp_path / "out", engine=engine)
    assert e.value.field == "highlights[0].background.image"
    assert "over the limit of 67108864 pixels" in e.value.reason


def test_sixteen_bit_png_highlight(engine, tmp_path):
    d = sphere_job(
        tmp_path, {"footprint": [0.5, 0.5], "lookup": "normal"}, light={"rx": 89.0, "ry": 0.0}
    )
    value = 30000  # sRGB-encoded 16-bit; no 8-bit value equals it
    write_png(tmp_path / "h.png", np.full((4, 4, 4), [value, value, value, 65535], np.uint16))
    _, files = render(engine, tmp_path, d)
    px = rgba(files["frame.0001.exr"])
    from tsuya.io.color import srgb_decode

    want = float(srgb_decode(value / 65535.0))
    np.testing.assert_allclose(px[32, 32, :3], want, rtol=2e-3)


def test_exr_highlight_above_half_max(engine, tmp_path):
    d = sphere_job(
        tmp_path,
        {"footprint": [1.0, 1.0], "lookup": "normal", "texture": "h.exr"},
        outputs={"exr": {"aovs": ["highlight"]}, "png": {"bits": 16}},
        aa={"mode": "ssaa", "samples": 2},
    )  # aa none + AOVs + PNG: see test_outputs
    write_exr(
        tmp_path / "h.exr",
        np.full((4, 4, 4), [1e6, 2e5, 7e4, 1.0], np.float32),
        ["R", "G", "B", "A"],
        ["float"] * 4,
    )
    _, files = render(engine, tmp_path, d)
    exr = files["frame.0001.exr"]
    assert exr[1]["formats"][exr[1]["channels"].index("R")] == "half"
    px = rgba(exr)
    centre = px[28:36, 28:36]
    np.testing.assert_array_equal(centre[..., :3], HALF_MAX)  # clamped, not Inf
    np.testing.assert_array_equal(channel(exr, "highlight.R")[28:36, 28:36], HALF_MAX)
    png = files["frame.0001.png"][0]
    np.testing.assert_array_equal(png[28:36, 28:36], 1.0)


# ------------------------------------------------------------------ extremes of the layer


@pytest.mark.parametrize("gamma", [0.0, 1.0])
def test_gamma_exactly_0_and_1(engine, tmp_path, gamma):
    write_obj(tmp_path / "m.obj", *sphere(3))
    square_png(tmp_path / "h.png")
    d = spec(
        res=(65, 65),
        layer={"gamma": gamma, "center": [0.0, 0.0, -0.5]},
        outputs={"exr": {"aovs": ["N", "Nb"]}, "png": None},
    )
    _, files = render(engine, tmp_path, d)
    px = files["frame.0001.exr"]
    nb = np.stack([channel(px, f"Nb.{c}") for c in "XYZ"], -1)
    n = np.stack([channel(px, f"N.{c}") for c in "XYZ"], -1)
    cover = channel(px, "A") > 0.5
    err = np.abs(nb - n).max(axis=-1)[cover]
    if gamma == 0.0:
        assert float(err.max()) <= 1e-6
    else:
        # O off centre: pure N* differs from N over most of the sphere
        assert float(np.median(err)) > 0.05
        # and at the centre pixel N* = normalize(p - O) = +Z exactly as N
        np.testing.assert_allclose(nb[32, 32], [0.0, 0.0, 1.0], atol=0.01)


@pytest.mark.parametrize("footprint", [[0.001, 0.001], [1.0, 1.0]], ids=["thin", "wide"])
def test_very_thin_and_very_wide_highlights(engine, tmp_path, footprint):
    d = sphere_job(
        tmp_path,
        {"footprint": footprint, "gamma": 1.0, "lookup": "normal"},
        env={"mode": "cube", "face_size": 64},
    )
    _, files = render(engine, tmp_path, d)
    hl = rgba(files["frame.0001.exr"])
    cover = hl[..., 3] > 0.5
    white = (hl[..., :3].min(axis=-1) > 0.98) & cover
    frac = float(white.sum() / cover.sum())
    if footprint[0] < 0.01:
        assert frac < 0.01  # at most a pixel or two
    else:
        assert frac > 0.5  # most of the visible hemisphere


def test_direct_mode_very_thin_and_wide(engine, tmp_path):
    for fp in ([0.001, 0.001], [1.0, 1.0]):
        sub = tmp_path / str(fp[0])
        sub.mkdir()
        d = sphere_job(
            sub, {"footprint": fp, "gamma": 1.0, "lookup": "normal"}, env={"mode": "direct"}
        )
        _, files = render(engine, sub, d)  # finite outputs are checked in render()
        hl = rgba(files["frame.0001.exr"])
        cover = hl[..., 3] > 0.5
        white = float(((hl[..., :3].min(axis=-1) > 0.98) & cover).sum() / cover.sum())
        if fp[0] < 0.01:
            assert white < 0.01  # at most a pixel or two
        else:
            assert white > 0.5  # most of the visible hemisphere


def test_camera_straight_down_and_up_as_vectors(engine, tmp_path):
    write_obj(tmp_path / "m.obj", *sphere(3))
    square_png(tmp_path / "h.png")
    frames = {
        "kind": "frames",
        "frames": [
            {"view": [0.0, 1.0, 0.0], "light": {"rx": -30.0, "ry": 30.0}},
            {"view": [0.0, -1.0, 0.0], "light": {"rx": -30.0, "ry": 30.0}},
            {"view": {"rx": -90.0, "ry": 0.0}, "light": {"rx": -30.0, "ry": 30.0}},
        ],
    }
    d = spec(sequence=frames, outputs={"exr": {"aovs": ["Z"]}, "png": None})
    m, files = render(engine, tmp_path, d)
    assert [r["view"] for r in m["frames"]] == [[-90.0, 0.0], [90.0, 0.0], [-90.0, 0.0]]
    for k in (1, 2, 3):
        px = files[f"frame.{k:04d}.exr"]
        assert 0.1 < float((channel(px, "A") > 0.5).mean()) < 0.6
    # the vector and the angles give the same picture
    np.testing.assert_array_equal(rgba(files["frame.0001.exr"]), rgba(files["frame.0003.exr"]))


# ------------------------------------------------------------------ paths


@pytest.mark.parametrize(
    "field, change",
    [
        ("mesh.path", {"mesh": {"path": "../m.obj"}}),
        ("highlights[0].texture", {"highlights": [{"texture": "../../etc/h.png"}]}),
        ("outputs.dir", {"outputs": {"dir": "../elsewhere"}}),
    ],
)
def test_path_escaping_the_job_folder(tmp_path, field, change):
    job_dir = tmp_path / "job"
    job_dir.mkdir()
    write_obj(job_dir / "m.obj", *sphere(1))
    write_obj(tmp_path / "m.obj", *sphere(1))
    square_png(job_dir / "h.png")
    d = spec()
    d.update(change)
    with pytest.raises(SpecError) as e:
        job = parse_spec(d, job_dir)
        job.out_dir()
    assert e.value.field == field
    assert "escapes the job folder" in e.value.reason


def test_absolute_path_outside_the_job_folder(tmp_path):
    job_dir = tmp_path / "job"
    job_dir.mkdir()
    write_obj(tmp_path / "m.obj", *sphere(1))
    with pytest.raises(SpecError) as e:
        parse_spec(spec(mesh=str(tmp_path / "m.obj")), job_dir)
    assert e.value.field == "mesh.path"
    assert "escapes the job folder" in e.value.reason

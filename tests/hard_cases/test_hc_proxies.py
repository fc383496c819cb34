"""Proxies, shape keys and layer AOVs through the whole pipeline (spec -> mesh -> GL ->
files -> manifest): what the manifest and the EXR record, the degenerate masks (one face,
one vertex), p on a capsule's axis, bone names without bones. Failures are tsuya errors
naming the field; successes leave no NaN/Inf in any file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tsuya.errors import SpecError
from tsuya.io.meshes import load_mesh
from tsuya.method.proxies import fit_proxy
from tsuya.spec import parse_spec

from .test_hc_inputs import (
    RES,
    C,
    channel,
    grid_plane,
    key,
    render,
    spec,
    sphere,
    sphere_job,
    square_png,
    write_obj,
)


def test_manifest_and_exr_record_proxies_shapes_and_layer_aovs(engine, tmp_path):
    keys = {
        "interpolation": "linear",
        "keys": [
            {**key(0, -40, 0.45), "scale": [1.5, 0.5], "rotation": 20.0, "opacity": 0.5},
            {**key(0, 40, 0.55), "rotation": -30.0},
        ],
    }
    d = sphere_job(
        tmp_path,
        {"name": "band", "proxy": {"kind": "capsule"}, "keys": keys, "footprint": [0.3, 0.2]},
        sequence={"kind": "light_sweep", "frames": 3, "axis": "ry", "start": -40, "degrees": 80,
                  "endpoint": True},
        outputs={"exr": {"aovs": ["band.u", "band.v", "band.mask", "N"]}, "png": None},
    )  # fmt: skip
    d["highlights"].append({"name": "eye", "texture": "h.png", "mask": {"ranges": [[5, 6]]}})
    m, files = render(engine, tmp_path, d)
    job = parse_spec(d, tmp_path)
    # the resolved proxies, as fitted
    mesh = load_mesh(job.mesh_path)
    band = fit_proxy(mesh.positions, mesh.faces, None, {"kind": "capsule"}, None, mesh.normals)
    assert m["proxies"]["band"] == json.loads(json.dumps(band.record()))
    assert m["proxies"]["eye"]["kind"] == "sphere" and m["proxies"]["eye"]["fit"] == "flat"
    # per frame, the shape next to (u, v), as the path places it
    assert [rec["relative"][1] for rec in m["frames"]] == pytest.approx([-40.0, 0.0, 40.0])
    for rec in m["frames"]:
        pl = job.paths[0].placement(*rec["relative"])
        assert rec["highlights"]["band"] == [pl.u, pl.v]
        assert rec["shapes"]["band"] == pl.record()
        assert rec["shapes"]["eye"] == {"scale": [1.0, 1.0], "rotation": 0.0, "opacity": 1.0}
    assert m["frames"][1]["shapes"]["band"]["rotation"] == pytest.approx(-5.0)
    px, info = files["frame.0002.exr"]
    for c in ("band.u", "band.v", "band.mask"):
        assert info["formats"][info["channels"].index(c)] == "float"
    cover = channel(files["frame.0002.exr"], "A") > 0.99
    u, v = channel((px, info), "band.u"), channel((px, info), "band.v")
    assert u[cover].min() >= 0.0 and u[cover].max() < 1.0 and v[cover].min() >= 0.0
    np.testing.assert_array_equal(channel((px, info), "band.mask")[cover], 1.0)
    shapes = json.loads(info["attributes"]["tsuya:shapes"])
    assert shapes["band"] == m["frames"][1]["shapes"]["band"]


def test_one_face_mask_gets_an_eyeball_and_an_ellipsoid_is_refused(engine, tmp_path):
    layer = {"mask": {"ranges": [[100, 101]]}, "gamma": 1.0}
    d = sphere_job(tmp_path, layer)
    m, _ = render(engine, tmp_path, d)
    rec = m["proxies"]["highlight"]
    assert rec["fit"] == "flat" and rec["radius"] > 0
    d["highlights"][0]["proxy"] = {"kind": "ellipsoid"}
    with pytest.raises(SpecError) as e:
        render(engine, tmp_path, d, out="out2")
    assert e.value.field == "highlights[0].proxy" and "nearly flat" in e.value.reason
    assert not (tmp_path / "out2").exists() or not list((tmp_path / "out2").glob("*.exr"))


def test_proxy_fit_on_one_vertex_names_the_field(engine, tmp_path):
    v, f = sphere(2)
    v = np.vstack([v, [[2.0, 0.0, 0.0]] * 3])  # three vertices at one point
    f = np.vstack([f, [[len(v) - 3, len(v) - 2, len(v) - 1]]])
    write_obj(tmp_path / "m.obj", v, f)
    square_png(tmp_path / "h.png")
    last = len(f) - 1
    for kind in ("sphere", "capsule"):
        d = spec(layer={"mask": {"ranges": [[last, last + 1]]}, "proxy": {"kind": kind}})
        with pytest.raises(SpecError) as e:
            render(engine, tmp_path, d)
        assert e.value.field == "highlights[0].proxy" and "one point" in e.value.reason
    # the layer's plain `center: auto` names the layer itself
    d = spec(layer={"mask": {"ranges": [[last, last + 1]]}})
    with pytest.raises(SpecError) as e:
        render(engine, tmp_path, d)
    assert e.value.field == "highlights[0]" and "give the proxy's centre" in e.value.reason


def test_bone_names_need_bones(engine, tmp_path):
    d = sphere_job(tmp_path, {"center": "head"})
    with pytest.raises(SpecError) as e:
        render(engine, tmp_path, d)
    assert e.value.field == "highlights[0].center" and "not a humanoid" in e.value.reason
    d["highlights"][0] = {"texture": "h.png", "proxy": {"kind": "capsule",
                          "segment": [[0, 0, 0], "spine"]}}  # fmt: skip
    with pytest.raises(SpecError) as e:
        render(engine, tmp_path, d)
    assert e.value.field == "highlights[0].proxy.segment[1]"


def test_p_on_the_capsule_axis_falls_back_to_N(engine, tmp_path):
    """The segment runs along the plane's middle row: at its centre vertex (the view axis,
    pixel C, C) p - q(p) = 0, so Nb falls back to N there; nothing is NaN anywhere."""
    write_obj(tmp_path / "m.obj", *grid_plane())
    square_png(tmp_path / "h.png")
    d = spec(
        res=RES,
        layer={"gamma": 1.0, "footprint": [0.1, 0.1],
               "proxy": {"kind": "capsule", "segment": [[-1, 0, 0], [1, 0, 0]], "radius": 0.5}},
        light={"rx": 0.0, "ry": 0.0},
        outputs={"exr": {"aovs": ["N", "Nb"]}, "png": None},
        aa={"mode": "none"},  # pixel centres: the axis vertex is the centre pixel's own
    )  # fmt: skip
    _m, files = render(engine, tmp_path, d)
    px = files["frame.0001.exr"]
    nb = np.stack([channel(px, f"Nb.{c}") for c in "XYZ"], -1)
    n = np.stack([channel(px, f"N.{c}") for c in "XYZ"], -1)
    np.testing.assert_allclose(n[C, C], [0.0, 0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(nb[C, C], n[C, C], atol=1e-6)
    # off the axis the capsule bends Nb across it (up or down), not along it
    off = nb[C - 8, C]
    assert abs(off[1]) > 0.3 and abs(off[0]) < 1e-3
    cover = channel(px, "A") > 0.5
    np.testing.assert_allclose(np.linalg.norm(nb[cover], axis=1), 1.0, atol=1e-4)

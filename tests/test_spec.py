"""Tests for tsuya.spec: the job spec and key file, and the field names in its errors."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.support.paths import ROOT
from tsuya.demo import make_demo_assets
from tsuya.errors import SpecError
from tsuya.method.keys import HighlightPath
from tsuya.spec import (
    Job,
    JobSpec,
    KeyFile,
    json_schema,
    key_path,
    keys_schema,
    load_job,
    load_keys,
    parse_spec,
)

REPO = ROOT
JOBS = REPO / "jobs"


@pytest.fixture(scope="session")
def demo_dir(tmp_path_factory) -> Path:
    """The demo jobs and key files, with freshly made assets, outside the repo."""
    d = tmp_path_factory.mktemp("demo_jobs")
    for name in ("turntable.json", "light_sweep.json"):
        shutil.copy(JOBS / name, d / name)
    shutil.copytree(JOBS / "keys", d / "keys")
    make_demo_assets(d / "assets")
    return d


@pytest.fixture
def job_dir(demo_dir, tmp_path) -> Path:
    d = tmp_path / "job"
    shutil.copytree(demo_dir, d)
    return d


@pytest.fixture
def turntable(job_dir) -> dict:
    return json.loads((job_dir / "turntable.json").read_text())


def _err(data, base) -> SpecError:
    with pytest.raises(SpecError) as ei:
        parse_spec(data, base)
    return ei.value


def _write_keys(path: Path, keys: list[dict], **extra) -> None:
    path.write_text(json.dumps({"version": 1, "keys": keys, **extra}))


def _key(vry, lry, u, v=0.3, vrx=0.0, lrx=-30.0):
    return {"view": {"rx": vrx, "ry": vry}, "light": {"rx": lrx, "ry": lry}, "u": u, "v": v}


# ----------------------------------------------------------------- the demo jobs


def test_turntable_demo_validates(job_dir):
    job = load_job(job_dir / "turntable.json")
    assert isinstance(job, Job)
    assert job.base == job_dir.resolve()
    assert job.mesh_path == (job_dir / "assets" / "head.glb").resolve()
    assert [p.name for p in job.textures] == ["hair_band.png", "sparkle.png"]
    assert job.spec.frame_count() == 24
    assert job.spec.resolution == (512, 512)
    assert [h.name for h in job.spec.highlights] == ["hair_band", "sparkle"]
    assert len(job.paths) == 2 and all(isinstance(p, HighlightPath) for p in job.paths)
    assert job.keys[0].interpolation == "smooth" and job.keys[0].v_range == (0.22, 0.4)
    assert len(job.keys[0].keys) == 6
    # The sparkle keys (linear, relative dry -60 -> 0.47, +60 -> 0.53): at dry 0, u = 0.5.
    u, v = job.paths[1].at(-20.0, 0.0)
    assert (u, v) == (pytest.approx(0.5, abs=1e-12), pytest.approx(0.42, abs=1e-12))
    assert job.backgrounds == [None, None] and job.mask_textures == [None, None]
    assert job.out_dir() == (job_dir / "out" / "turntable").resolve()


def test_light_sweep_demo_validates(job_dir):
    job = load_job(job_dir / "light_sweep.json")
    assert job.spec.frame_count() == 16
    assert job.spec.sequence.kind == "light_sweep"
    assert job.spec.sequence.axis == "ry"
    assert job.spec.aa.mode == "msaa"
    assert len(job.paths) == 1
    # hair_band keys: dry = 0 -> u = 0.5 (two keys there, equal values merged).
    u, v = job.paths[0].at(-30.0, 0.0)
    assert u == pytest.approx(0.5, abs=1e-12)
    assert 0.22 <= v <= 0.4


# ----------------------------------------------------------------- field errors


def test_footprint_zero_names_field(turntable, job_dir):
    turntable["highlights"][0]["footprint"] = [0, 0.1]
    e = _err(turntable, job_dir)
    assert e.field == "highlights[0].footprint[0]"
    assert str(e).startswith("highlights[0].footprint[0]: ")
    turntable["highlights"][1]["footprint"] = [0.1, 0.0]
    turntable["highlights"][0]["footprint"] = [0.1, 0.1]
    assert _err(turntable, job_dir).field == "highlights[1].footprint[1]"


@pytest.mark.parametrize(
    "res, field",
    [
        ([-1, 512], "resolution[0]"),
        ([512, -5], "resolution[1]"),
        ([0, 512], "resolution[0]"),
        ([512, 9000], "resolution[1]"),
    ],
)
def test_bad_resolution_names_field(turntable, job_dir, res, field):
    turntable["resolution"] = res
    assert _err(turntable, job_dir).field == field


@pytest.mark.parametrize(
    "where, field",
    [
        ((), "foo"),
        (("camera",), "camera.foo"),
        (("highlights", 0), "highlights[0].foo"),
        (("sequence",), "sequence.foo"),
        (("outputs", "png"), "outputs.png.foo"),
    ],
)
def test_unknown_field_is_forbidden(turntable, job_dir, where, field):
    node = turntable
    for k in where:
        node = node[k]
    node["foo"] = 1
    e = _err(turntable, job_dir)
    assert e.field == field
    assert "extra" in e.reason.lower()


@pytest.mark.parametrize(
    "path, value, field",
    [
        (("env", "mode"), "sphere", "env.mode"),
        (("highlights", 0, "lookup"), "matcap", "highlights[0].lookup"),
        (("aa", "mode"), "fxaa", "aa.mode"),
        (("camera", "projection"), "fisheye", "camera.projection"),
        (("outputs", "png", "bits"), 12, "outputs.png.bits"),
    ],
)
def test_wrong_enum_value_names_field(turntable, job_dir, path, value, field):
    node = turntable
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    e = _err(turntable, job_dir)
    assert e.field == field
    assert repr(value) not in e.field


def test_unknown_sequence_kind(turntable, job_dir):
    turntable["sequence"] = {"kind": "spin", "frames": 3}
    assert _err(turntable, job_dir).field == "sequence"


@pytest.mark.parametrize("kind", ["turntable", "light_sweep"])
def test_sequence_frames_zero(turntable, job_dir, kind):
    turntable["sequence"] = {"kind": kind, "frames": 0}
    e = _err(turntable, job_dir)
    assert e.field == "sequence.frames"


def test_duplicate_layer_names(turntable, job_dir):
    turntable["highlights"][1]["name"] = "hair_band"
    e = _err(turntable, job_dir)
    assert e.field == "highlights[1].name"
    assert "hair_band" in e.reason


def test_no_outputs_names_outputs(turntable, job_dir):
    turntable["outputs"]["png"] = None
    turntable["outputs"]["exr"] = None
    assert _err(turntable, job_dir).field == "outputs"


def test_not_an_object_names_job(job_dir):
    assert _err([1, 2], job_dir).field == "job"


# ----------------------------------------------------------------- paths


@pytest.mark.parametrize("rel", ["../head.glb", "assets/../../head.glb", "../job/../../x.glb"])
def test_path_escaping_job_folder(turntable, job_dir, rel):
    shutil.copy(job_dir / "assets" / "head.glb", job_dir.parent / "head.glb")  # it exists out there
    turntable["mesh"]["path"] = rel
    e = _err(turntable, job_dir)
    assert e.field == "mesh.path"
    assert "escapes" in e.reason


def test_absolute_path_outside_rejected_inside_accepted(turntable, job_dir, tmp_path):
    outside = tmp_path / "elsewhere.glb"
    shutil.copy(job_dir / "assets" / "head.glb", outside)
    turntable["mesh"]["path"] = str(outside)
    e = _err(turntable, job_dir)
    assert e.field == "mesh.path" and "escapes" in e.reason
    inside = (job_dir / "assets" / "head.glb").resolve()
    turntable["mesh"]["path"] = str(inside)
    assert parse_spec(turntable, job_dir).mesh_path == inside


def test_symlink_out_of_job_folder_rejected(turntable, job_dir, tmp_path):
    outside = tmp_path / "secret.png"
    shutil.copy(job_dir / "assets" / "sparkle.png", outside)
    (job_dir / "assets" / "link.png").symlink_to(outside)
    turntable["highlights"][1]["texture"] = "assets/link.png"
    e = _err(turntable, job_dir)
    assert e.field == "highlights[1].texture"


@pytest.mark.parametrize(
    "where, field",
    [
        (("mesh", "path"), "mesh.path"),
        (("highlights", 0, "texture"), "highlights[0].texture"),
        (("highlights", 1, "keys"), "highlights[1].keys"),
    ],
)
def test_missing_file(turntable, job_dir, where, field):
    node = turntable
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = "assets/nothing_here.bin"
    e = _err(turntable, job_dir)
    assert e.field == field
    assert "not found" in e.reason


def test_missing_job_file(tmp_path):
    with pytest.raises(SpecError) as ei:
        load_job(tmp_path / "nope.json")
    assert ei.value.field == "job"


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_nan_in_job_json(job_dir, token):
    text = (job_dir / "turntable.json").read_text().replace('"fov": 30', f'"fov": {token}')
    assert token in text
    (job_dir / "bad.json").write_text(text)
    with pytest.raises(SpecError) as ei:
        load_job(job_dir / "bad.json")
    assert ei.value.field == "job"
    assert "JSON" in ei.value.reason


@pytest.mark.parametrize("version", [2, 0, "1"])
def test_unsupported_version(turntable, job_dir, version):
    turntable["version"] = version
    e = _err(turntable, job_dir)
    assert e.field == "version"
    assert "version" in e.reason


# ----------------------------------------------------------------- key files


def test_key_file_with_nan(turntable, job_dir):
    (job_dir / "keys" / "nan.json").write_text(
        '{"version": 1, "keys": [{"view": {"rx": 0, "ry": 0}, "light": {"rx": 0, "ry": 0}, "u": NaN, "v": 0.3}]}'
    )
    turntable["highlights"][0]["keys"] = "keys/nan.json"
    e = _err(turntable, job_dir)
    assert e.field == "highlights[0].keys"


def test_key_file_conflict_names_both_keys(turntable, job_dir):
    # keys[0] and keys[2] share the relative rotation (dry = 30) but set different u.
    _write_keys(
        job_dir / "keys" / "clash.json", [_key(0, 30, 0.4), _key(0, 90, 0.6), _key(10, 40, 0.45)]
    )
    turntable["highlights"][0]["keys"] = "keys/clash.json"
    e = _err(turntable, job_dir)
    assert e.field == "highlights[0].keys"
    assert "keys[0]" in e.reason and "keys[2]" in e.reason
    assert "keys[1]" not in e.reason


def test_inline_key_conflict_names_both_keys(turntable, job_dir):
    turntable["highlights"][1]["keys"] = {
        "version": 1,
        "keys": [_key(0, 10, 0.5, v=0.3), _key(0, 20, 0.6, v=0.4)],
    }
    # Same drx (-30) with v 0.3 vs 0.4.
    e = _err(turntable, job_dir)
    assert e.field == "highlights[1].keys"
    assert "keys[0]" in e.reason and "keys[1]" in e.reason


def test_key_file_field_error_is_prefixed(turntable, job_dir):
    bad = _key(0, 0, 0.5)
    del bad["u"]
    _write_keys(job_dir / "keys" / "bad.json", [_key(0, 10, 0.5), bad])
    turntable["highlights"][0]["keys"] = "keys/bad.json"
    e = _err(turntable, job_dir)  # u, v are optional (a key may aim instead), not alone
    assert (e.field, e.reason) == ("highlights[0].keys.keys[1]", "give u and v together")
    _write_keys(job_dir / "keys" / "bad.json", [], v_range=[0.6, 0.2])
    assert _err(turntable, job_dir).field == "highlights[0].keys.v_range"
    _write_keys(job_dir / "keys" / "bad.json", [], interpolation="cubic")
    assert _err(turntable, job_dir).field == "highlights[0].keys.interpolation"


def test_key_file_escaping_job_folder(turntable, job_dir):
    shutil.copy(job_dir / "keys" / "sparkle.json", job_dir.parent / "sparkle.json")
    turntable["highlights"][1]["keys"] = "../sparkle.json"
    assert _err(turntable, job_dir).field == "highlights[1].keys"


def test_inline_and_file_keys_give_the_same_path(turntable, job_dir):
    inline = copy.deepcopy(turntable)
    for h in inline["highlights"]:
        h["keys"] = json.loads((job_dir / h["keys"]).read_text())
    a = parse_spec(turntable, job_dir)
    b = parse_spec(inline, job_dir)
    assert isinstance(b.spec.highlights[0].keys, KeyFile)
    assert isinstance(a.spec.highlights[0].keys, str)
    assert a.keys == b.keys
    rng = np.random.default_rng(99)
    drx, dry = rng.uniform(-180, 180, (2, 4000))
    for pa, pb in zip(a.paths, b.paths):
        ua, va = pa.at(drx, dry)
        ub, vb = pb.at(drx, dry)
        np.testing.assert_array_equal(ua, ub)
        np.testing.assert_array_equal(va, vb)
        assert pa.v_range == pb.v_range and pa.n == pb.n


def test_keyfile_path_uses_relative_rotation(job_dir):
    kf = KeyFile.model_validate(
        {
            "interpolation": "linear",
            "keys": [
                _key(vry=100, lry=70, u=0.2, vrx=10, lrx=-20),  # drx -30, dry -30
                _key(vry=-100, lry=-70, u=0.6, vrx=0, lrx=10),
            ],
        }
    )  # drx 10, dry 30
    p = kf.path((0.5, 0.5))
    assert p.at(-30.0, -30.0) == (pytest.approx(0.2), pytest.approx(0.3))
    assert p.at(10.0, 30.0) == (pytest.approx(0.6), pytest.approx(0.3))
    assert p.at(-10.0, 0.0)[0] == pytest.approx(0.4)


def test_no_keys_uses_layer_position(turntable, job_dir):
    turntable["highlights"][0]["keys"] = None
    turntable["highlights"][0]["position"] = [0.3, 0.6]
    job = parse_spec(turntable, job_dir)
    assert job.keys[0] is None
    assert job.paths[0].at(12.0, -40.0) == (0.3, 0.6)
    layer = job.spec.highlights[0]
    assert key_path(layer, None, "highlights[0]").at(0.0, 0.0) == (0.3, 0.6)


def test_load_keys_direct(job_dir):
    kf = load_keys(job_dir / "keys" / "sparkle.json")
    assert kf.interpolation == "linear" and len(kf.keys) == 2
    with pytest.raises(SpecError) as ei:
        load_keys(job_dir / "keys" / "missing.json", "here")
    assert ei.value.field == "here"


# ----------------------------------------------------------------- schema


def test_json_schema():
    s = json_schema()
    assert isinstance(s, dict)
    props = s["properties"]
    for k in ("mesh", "highlights", "sequence", "camera", "light", "outputs", "version"):
        assert k in props
    assert s["additionalProperties"] is False
    assert json.loads(json.dumps(s)) == s
    assert set(JobSpec.model_fields) == set(props)
    ks = keys_schema()
    assert {"keys", "interpolation", "v_range", "version"} <= set(ks["properties"])


# ----------------------------------------------------------------- proxies, shape keys, AOVs


@pytest.mark.parametrize(
    "proxy,center,field,reason",
    [
        ({"kind": "cone"}, "auto", "highlights[0].proxy", "'sphere', 'ellipsoid', 'capsule'"),
        ({"kind": "ellipsoid", "radii": [1, 0, 1]}, "auto", "highlights[0].proxy.radii[1]", "0"),
        ({"kind": "capsule", "radius": -1}, "auto", "highlights[0].proxy.radius", "0"),
        ({"kind": "capsule", "segment": [[0, 0, 0]]}, "auto", "highlights[0].proxy.segment[1]", ""),
        ({"kind": "sphere"}, [0, 1, 0], "highlights[0]", "give the centre in proxy"),
    ],
)
def test_bad_proxies_name_the_field(turntable, job_dir, proxy, center, field, reason):
    turntable["highlights"][0]["proxy"] = proxy
    turntable["highlights"][0]["center"] = center
    e = _err(turntable, job_dir)
    assert e.field == field and reason in e.reason


def test_proxies_and_bone_names_validate(turntable, job_dir):
    turntable["highlights"][0]["proxy"] = {"kind": "capsule", "segment": ["neck", [0, 1, 2]]}
    turntable["highlights"][1]["center"] = "leftEye"
    job = parse_spec(turntable, job_dir)
    assert job.spec.highlights[0].proxy_spec() == (
        {"kind": "capsule", "segment": ("neck", (0.0, 1.0, 2.0)), "radius": "auto"},
        "proxy",
    )
    assert job.spec.highlights[1].proxy_spec() == ({"kind": "sphere", "center": "leftEye"}, "")


def test_shape_keys_validate_and_interpolate(turntable, job_dir):
    k0 = {**_key(0, -60, 0.4), "scale": [2.0, 0.5], "rotation": 30.0, "opacity": 0.25}
    k1 = {**_key(0, 60, 0.6), "rotation": 90.0}
    turntable["highlights"][1]["keys"] = {"interpolation": "linear", "keys": [k0, k1]}
    job = parse_spec(turntable, job_dir)
    pl = job.paths[1].placement(-30.0, 0.0)  # dry 0: halfway
    assert pl.rotation == pytest.approx(60.0) and pl.scale == (2.0, 0.5) and pl.opacity == 0.25
    assert job.paths[1].turns and not job.paths[0].shaped


@pytest.mark.parametrize(
    "extra,field",
    [
        ({"scale": [0.0, 1.0]}, "highlights[1].keys.keys[0].scale[0]"),
        ({"scale": [1.0, 1e3]}, "highlights[1].keys.keys[0].scale[1]"),
        ({"opacity": 1.5}, "highlights[1].keys.keys[0].opacity"),
        ({"rotation": "left"}, "highlights[1].keys.keys[0].rotation"),
    ],
)
def test_bad_shape_keys_name_the_field(turntable, job_dir, extra, field):
    _write_keys(job_dir / "keys" / "bad.json", [{**_key(0, 10, 0.5), **extra}])
    turntable["highlights"][1]["keys"] = "keys/bad.json"
    e = _err(turntable, job_dir)
    assert e.field == field


def test_layer_aovs_name_a_layer(turntable, job_dir):
    turntable["outputs"]["exr"]["aovs"] = ["N", "hair_band.u", "sparkle.mask"]
    assert parse_spec(turntable, job_dir).spec.outputs.exr.aovs[1] == "hair_band.u"
    turntable["outputs"]["exr"]["aovs"] = ["N", "hair.u"]
    e = _err(turntable, job_dir)
    assert e.field == "outputs.exr.aovs[1]" and "hair_band, sparkle" in e.reason
    turntable["outputs"]["exr"]["aovs"] = ["hair_band.w"]
    e = _err(turntable, job_dir)
    assert e.field == "outputs.exr.aovs" and "<layer>.u" in e.reason

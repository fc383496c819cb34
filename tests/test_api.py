"""The Python API (`tsuya.load_job`, `render`, `preview`, `compare`): the same frames as
the CLI, numbered as the CLI numbers them; previews from one warm context equal the
batch frames; `import tsuya` imports nothing heavy."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from PIL import Image

import tsuya
from tsuya.errors import ImageError, SpecError
from tsuya.io.images import read_pixels_raw, write_png


@pytest.fixture
def job_dict(tmp_path) -> dict:
    trimesh.creation.icosphere(subdivisions=2).export(tmp_path / "ball.obj")
    write_png(tmp_path / "dot.png", np.full((8, 8, 4), 255, np.uint8))
    return {
        "name": "api",
        "mesh": {"path": "ball.obj"},
        "resolution": [48, 32],
        "highlights": [{"texture": "dot.png", "footprint": [0.3, 0.3]}],
        "sequence": {"kind": "turntable", "frames": 4, "degrees": 90},
        "outputs": {"dir": "renders", "name": "ball", "exr": None, "png": {"bits": 8}},
    }


def test_import_is_cheap():
    code = (
        "import sys, tsuya; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
        "{'numpy', 'OpenImageIO', 'moderngl', 'trimesh', 'pydantic', 'PIL'}))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert (r.returncode, r.stdout) == (0, "[]\n"), r.stderr
    assert set(tsuya.__all__) == {"__version__", "load_job", "render", "preview", "compare"}


def test_load_job_from_a_path_a_dict_and_a_job(job_dict, tmp_path):
    (tmp_path / "job.json").write_text(json.dumps(job_dict))
    a = tsuya.load_job(tmp_path / "job.json")
    b = tsuya.load_job(job_dict, base=tmp_path)
    assert a.spec == b.spec and tsuya.load_job(a) is a
    with pytest.raises(SpecError) as e:
        tsuya.load_job(dict(job_dict, resolution=[0, 2]), base=tmp_path)
    assert e.value.field == "resolution[0]"


def test_render_numbers_frames_as_the_cli(job_dict, tmp_path):
    job = tsuya.load_job(job_dict, base=tmp_path)
    m = tsuya.render(job, frames=[2, 4], out=tmp_path / "a")
    assert [f["frame"] for f in m["frames"]] == [2, 4]
    assert sorted(p.name for p in (tmp_path / "a").glob("*.png")) == [
        "ball.0002.png",
        "ball.0004.png",
    ]
    m = tsuya.render(job, frames="1-2", out=tmp_path / "a")
    assert [f["frame"] for f in m["frames"]] == [1, 2, 4] and m["last_run"]["frames"] == 2
    (tmp_path / "job.json").write_text(json.dumps(job_dict))
    cmd = [sys.executable, "-m", "tsuya", "render", str(tmp_path / "job.json")]
    cli = subprocess.run(
        [*cmd, "--frames", "2", "--out", str(tmp_path / "cli"), "--quiet"],
        capture_output=True,
        text=True,
    )
    assert cli.returncode == 0, cli.stderr
    a, _ = read_pixels_raw(tmp_path / "a" / "ball.0002.png")
    c, _ = read_pixels_raw(tmp_path / "cli" / "ball.0002.png")
    np.testing.assert_array_equal(a, c)
    with pytest.raises(SpecError) as e:
        tsuya.render(job, frames=[0])
    assert "frame 0 is outside the job's frames 1-4" in str(e.value)


def test_preview_is_the_batch_frame_warm_and_resized(job_dict, tmp_path):
    """A preview is the batch's frame drawn at a draft's settings (quality.auto with
    `draft`: no supersampling, the env for the draft tolerance): the batch at those
    settings renders the same pixels."""
    from tsuya.quality.auto import choose_settings
    from tsuya.rendering.frame import model_frames
    from tsuya.scene import build_scene

    job = tsuya.load_job(job_dict, base=tmp_path)
    scene = build_scene(job)
    st = choose_settings(scene, model_frames(job, scene), draft=True)
    assert st.aa == "none" and st.auto is not None and st.auto["draft"]
    env = {"mode": st.mode} if st.mode == "direct" else {"mode": "cube", "face_size": st.face_size}
    fixed = tsuya.load_job({**job_dict, "env": env, "aa": {"mode": "none"}}, base=tmp_path)
    tsuya.render(fixed, frames=[3], out=tmp_path / "r")
    png = tsuya.preview(job, frame=3)
    got = np.asarray(Image.open(io.BytesIO(png)))
    want, _ = read_pixels_raw(tmp_path / "r" / "ball.0003.png")
    np.testing.assert_array_equal(got, np.round(want * 255).astype(np.uint8))
    assert tsuya._warm["live"] is not None  # the warm previewer stays for the next call
    thumb = Image.open(io.BytesIO(tsuya.preview(job, size=24)))
    assert thumb.size == (24, 16) and thumb.format == "PNG"
    webp = Image.open(io.BytesIO(tsuya.preview(job, size=(20, 20), format="webp")))
    assert webp.size == (20, 20) and webp.format == "WEBP"
    with pytest.raises(SpecError, match="frame 5 is outside"):
        tsuya.preview(job, frame=5)


def test_a_resized_preview_keeps_a_job_files_trust(job_dict, tmp_path):
    """A job file (the CLI's and Python's door) may name files outside its folder; its
    resized preview is re-read with the same trust, not under the service's sandbox."""
    sub = tmp_path / "jobs"
    sub.mkdir()
    spec = dict(job_dict, mesh={"path": "../ball.obj"})
    spec["highlights"] = [dict(job_dict["highlights"][0], texture="../dot.png")]
    (sub / "job.json").write_text(json.dumps(spec))
    thumb = Image.open(io.BytesIO(tsuya.preview(sub / "job.json", frame=2, size=24)))
    assert thumb.size == (24, 16)
    with pytest.raises(SpecError, match="escapes the job folder"):  # a dict stays sandboxed
        tsuya.preview(tsuya.load_job(spec, base=sub), frame=2, size=24)


def test_compare_with_idiff_thresholds(tmp_path):
    a = np.zeros((10, 10, 3), np.uint8)
    b = a.copy()
    b[1, 2, 0] = 26  # 0.102
    write_png(tmp_path / "a.png", a)
    write_png(tmp_path / "b.png", b)
    r = tsuya.compare(tmp_path / "a.png", tmp_path / "b.png")
    assert (r.verdict, r.code, r.stats.nfail, r.stats.max_at) == ("FAILURE", 2, 1, (2, 1))
    r = tsuya.compare(tmp_path / "a.png", tmp_path / "b.png", fail=0.2)
    assert r.code == 0 and r.to_json()["verdict"] == "PASS"
    r = tsuya.compare(tmp_path / "a.png", tmp_path / "b.png", fail=0.05, failpercent=1.0)
    assert r.verdict == "WARNING"
    # a missing or unreadable file raises, naming the argument (the CLI exits 4)
    with pytest.raises(ImageError) as e:
        tsuya.compare(tmp_path / "a.png", tmp_path / "nope.png")
    assert (e.value.field, e.value.reason) == (
        "b",
        f"cannot read {tmp_path / 'nope.png'}: file not found",
    )
    (tmp_path / "bad.exr").write_bytes(b"not an image")
    with pytest.raises(ImageError) as e:
        tsuya.compare(tmp_path / "bad.exr", tmp_path / "a.png")
    assert e.value.field == "a" and e.value.reason.startswith(
        f"cannot read {tmp_path / 'bad.exr'}: "
    )
    with pytest.raises(TypeError, match="unknown threshold failure"):
        tsuya.compare(tmp_path / "a.png", tmp_path / "b.png", failure=1)

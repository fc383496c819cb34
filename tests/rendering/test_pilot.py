"""The pilot (tsuya.rendering.pilot): automatic settings measured on a few frames against
the renderer converged, a region-limited draw, and the disk cache that makes a second
choice of the same scene a lookup."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from tests.rendering.test_batch import _ball_job
from tsuya.gl.envmap import CubeBuilder
from tsuya.quality.auto import RenderSettings, settings_for
from tsuya.quality.choose import Candidate
from tsuya.quality.measured import aov_names, highlight_errors, p999
from tsuya.rendering import pilot
from tsuya.rendering.frame import frame_inputs
from tsuya.rendering.gpu import upload
from tsuya.rendering.gpu_arrays import frame_arrays
from tsuya.scene import build_scene
from tsuya.sequence import frames as job_frames
from tsuya.spec import parse_spec


def _turning(tmp_path, **over):
    return _ball_job(tmp_path, sequence={"kind": "turntable", "frames": 6, "degrees": 90}, **over)


def test_the_choice_is_cached_and_read_back_the_same(engine, tmp_path, monkeypatch):
    """A second choice of the same scene reads what the first measured (no draw), and
    names it `cached`; a different tolerance is a different entry; `off` writes none."""
    monkeypatch.setenv(pilot.CACHE_ENV, str(tmp_path / "cache"))
    job = parse_spec(_turning(tmp_path), tmp_path)
    scene = build_scene(job)
    first = pilot.choose(scene, engine)
    assert first.auto is not None and not first.auto["pilot"]["cached"]
    files = list((tmp_path / "cache" / "pilot").glob("*.json"))
    assert len(files) == 1
    again = pilot.choose(build_scene(job), engine)
    assert again.auto is not None and again.auto["pilot"]["cached"]
    assert (again.mode, again.face_size, again.aa, again.samples) == (
        first.mode,
        first.face_size,
        first.aa,
        first.samples,
    )
    assert again.auto["pilot"]["tried"] == first.auto["pilot"]["tried"]
    loose = parse_spec(_turning(tmp_path, env={"tolerance": 0.05}), tmp_path)
    pilot.choose(build_scene(loose), engine)
    assert len(list((tmp_path / "cache" / "pilot").glob("*.json"))) == 2
    # a damaged entry is measured again, and written whole
    files[0].write_text("{")
    st = pilot.choose(build_scene(job), engine)
    assert st.auto is not None and not st.auto["pilot"]["cached"]
    assert json.loads(files[0].read_text())["mode"] == st.mode
    monkeypatch.setenv(pilot.CACHE_ENV, "off")
    assert pilot.cache_folder() is None
    assert not pilot.choose(build_scene(job), engine).auto["pilot"]["cached"]


def test_the_upload_handed_to_the_renderer_is_timed_apart(engine, tmp_path, monkeypatch):
    """`handed_s` is the part of the choice's seconds that uploaded the textures a
    caller's renderer takes over: within them where envs are handed on, 0 where they are
    released and on a cache hit (which uploads nothing)."""
    monkeypatch.setenv(pilot.CACHE_ENV, str(tmp_path / "cache"))
    job = parse_spec(_turning(tmp_path), tmp_path)
    envs: dict = {}
    handed = pilot.choose(build_scene(job), engine, envs).auto["pilot"]
    try:
        assert envs and not handed["cached"]
        assert 0.0 < handed["handed_s"] <= handed["seconds"]
    finally:
        with engine.current():
            for env in envs.values():
                env.release()
    hit = pilot.choose(build_scene(job), engine, {}).auto["pilot"]
    assert hit["cached"] and hit["handed_s"] == 0.0
    monkeypatch.setenv(pilot.CACHE_ENV, "off")
    assert pilot.choose(build_scene(job), engine).auto["pilot"]["handed_s"] == 0.0


def test_a_face_size_is_drawn_into_one_set_of_cubes(engine, tmp_path, monkeypatch):
    """The candidates of one face size (its SSAAs) draw with one CubeBuilder, made once
    and released once when the choice is made: a cube an SSAA drew is not drawn again."""
    monkeypatch.setenv(pilot.CACHE_ENV, "off")
    made, released = [], []
    init, release = CubeBuilder.__init__, CubeBuilder.release

    def counting_init(self, *a, **k):
        made.append(self)
        init(self, *a, **k)

    def counting_release(self):
        released.append(self)
        release(self)

    monkeypatch.setattr(CubeBuilder, "__init__", counting_init)
    monkeypatch.setattr(CubeBuilder, "release", counting_release)
    job = parse_spec(_turning(tmp_path, env={"tolerance": 0.001}), tmp_path)
    tried = pilot.choose(build_scene(job), engine).auto["pilot"]["tried"]
    cubes = [t["setting"] for t in tried if t["setting"].startswith("cube")]
    sizes = {c.split(",")[0] for c in cubes}
    assert len(cubes) > len(sizes) > 1  # several SSAAs of a face size were measured
    assert len(made) == len(sizes)
    assert sorted(map(id, released)) == sorted(map(id, made))


def test_the_pilot_frames_spread_over_the_sequence(tmp_path):
    job = parse_spec(_ball_job(tmp_path, sequence={"kind": "turntable", "frames": 24}), tmp_path)
    assert pilot.pilot_frames(build_scene(job)) == [0, 8, 16]
    one = parse_spec(_ball_job(tmp_path, sequence={"kind": "turntable", "frames": 1}), tmp_path)
    assert pilot.pilot_frames(build_scene(one)) == [0]


def test_a_region_draws_only_inside_it_and_the_same_as_all(engine, tmp_path):
    """FrameRenderer.region (what the pilot draws): inside it the pixels are the full
    frame's, bit for bit; outside it nothing is drawn."""
    spec = _ball_job(tmp_path, outputs={"dir": "out", "exr": {"aovs": ["highlight"]}, "png": None})
    job = parse_spec(spec, tmp_path)
    scene = build_scene(job)
    fi = frame_inputs(job, scene, job_frames(job.spec)[0])
    out = {}
    for name, reg in (("all", None), ("cut", (10, 20, 30, 17))):
        with engine.current():
            fr = upload(scene, engine, RenderSettings("direct", None, False, "ssaa", 2))
            try:
                fr.region = reg
                a = fr.new_arrays()
                for arr in a.exr.values():
                    arr[...] = 0
                fr.render(fi.camera, fi.light, fi.placements, a)
                out[name] = {k: np.array(v, np.float32) for k, v in a.exr.items()}
            finally:
                fr.release()
    full, cut = out["all"]["beauty"], out["cut"]["beauty"]
    inside = np.zeros(full.shape[:2], bool)
    inside[20:37, 10:40] = True
    assert full[inside][..., 3].max() > 0.5  # the ball is in the region
    np.testing.assert_array_equal(cut[inside], full[inside])
    assert full[~inside][..., 3].max() > 0.5 and cut[~inside].max() == 0.0
    # frame_arrays hands back the region's crop, rows and columns as the region names them
    st = RenderSettings("direct", None, False, "ssaa", 2)
    crop = frame_arrays(scene, engine, st, [fi, fi], [(10, 20, 30, 17), None])
    assert crop[1] == {} and crop[0]["beauty"].shape[:2] == (17, 30)
    np.testing.assert_array_equal(crop[0]["beauty"], full[20:37, 10:40])


def test_no_highlight_in_view_falls_back_to_the_model(engine, tmp_path, monkeypatch):
    """A highlight that never shows in the pilot frames: nothing to measure, the error
    model's choice (its record, `by` absent)."""
    monkeypatch.setenv(pilot.CACHE_ENV, str(tmp_path / "cache"))
    hidden = {"name": "disc", "texture": "disc.png", "footprint": [0.3, 0.3], "intensity": 0.0}
    job = parse_spec(_ball_job(tmp_path, highlights=[hidden]), tmp_path)
    st = pilot.choose(build_scene(job), engine)
    assert st.auto is not None and "by" not in st.auto and "deciding" in st.auto


def test_nothing_within_a_tight_tolerance_takes_the_most_accurate(engine, tmp_path, monkeypatch):
    """Where no setting measures within the tolerance (with the converged render's own
    error), every one is tried, each drawn only until its first frame's errors put the
    pooled p99.9 over, and the most accurate is taken, measured on every frame, `met`
    false."""
    monkeypatch.setenv(pilot.CACHE_ENV, "off")
    job = parse_spec(_turning(tmp_path, env={"tolerance": 1e-6}), tmp_path)
    st = pilot.choose(build_scene(job), engine)
    a = st.auto
    assert a is not None
    tried = a["pilot"]["tried"]
    frames = len(a["pilot"]["frames"])
    assert frames == 3 and not a["met"] and a["predicted_p999"] > 1e-6
    assert len(tried) == a["candidates"]  # the cubes too, where the direct lookup is over
    assert a["fallback"] == "most accurate measured"
    assert a["measured_p999"] == min(t["p999"] for t in tried)
    pick = next(t for t in tried if t["p999"] == a["measured_p999"])
    assert pick["frames"] == frames
    assert any(t["frames"] == 1 for t in tried if t is not pick)


def test_a_setting_over_on_its_first_frame_is_over_whatever_the_rest_measure(
    engine, tmp_path, monkeypatch
):
    """The early stop changes no choice: measured on every frame, the settings the pilot
    stopped early are over the tolerance too, and the one it took is the same."""
    monkeypatch.setenv(pilot.CACHE_ENV, "off")
    job = parse_spec(_turning(tmp_path), tmp_path)
    scene = build_scene(job)
    a = pilot.choose(scene, engine).auto
    assert a is not None and a["met"]
    stopped = [t for t in a["pilot"]["tried"] if t["frames"] < len(a["pilot"]["frames"])]
    tol, noise = a["tolerance"] * 255.0, a["pilot"]["noise_p999"] * 255.0
    for t in stopped:
        full = _measure_fully(scene, engine, a, t["setting"])
        assert pilot.bound(full, noise) > tol, (t, full)


def _measure_fully(scene, engine, record, setting: str) -> float:
    """The pooled p99.9 (/255) of `setting` ("cube 128, SSAA 2") on every pilot frame,
    against the converged render, as the pilot measures (no early stop)."""
    env, k = setting.split(", SSAA ")
    c = (
        Candidate("direct", None, int(k))
        if env == "direct"
        else Candidate("cube", int(env.split()[1]), int(k))
    )
    names = [sl.spec.name for sl in scene.layers]
    fs = [
        frame_inputs(scene.job, scene, job_frames(scene.job.spec)[i])
        for i in record["pilot"]["frames"]
    ]
    ps = pilot._pilot_scene(scene, aov_names(names))
    refs = frame_arrays(
        ps, engine, RenderSettings("direct", None, False, "ssaa", pilot.CONVERGED), fs
    )
    got = frame_arrays(ps, engine, settings_for(scene.job.spec, c), fs)
    where = [pilot._interior(r, names) for r in refs]
    return p999([highlight_errors(g, r, m) for g, r, m in zip(got, refs, where)])


_CHOOSE = """
import json, sys
from pathlib import Path
from tsuya.rendering import pilot
from tsuya.rendering.engine import shared
from tsuya.scene import build_scene
from tsuya.spec import parse_spec
e = shared().open()
st = pilot.choose(build_scene(parse_spec(json.loads(sys.argv[1]), Path(sys.argv[2]))), e)
print(json.dumps([st.mode, st.face_size, st.samples, st.auto["pilot"]["cached"]]))
"""


def test_concurrent_processes_measure_once_and_agree(tmp_path):
    """Two processes choosing for one job at once (a farm's concurrent chunks on one
    machine): the entry's lock lets one measure, the other reads what it wrote."""
    spec = json.dumps(_turning(tmp_path))
    env = {**os.environ, pilot.CACHE_ENV: str(tmp_path / "cache")}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _CHOOSE, spec, str(tmp_path)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    got = [json.loads(o[0].strip().splitlines()[-1]) for o in outs]
    assert got[0][:3] == got[1][:3]
    assert sorted(g[3] for g in got) == [False, True]  # one measured, one read it

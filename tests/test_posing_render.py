"""Posed avatars through the whole renderer (GL): the blink closes the eyes in the
picture, the A-pose narrows Godette's silhouette, and the committed posed turntable
(jobs/godette_posed_turntable.json) renders her face with a star in each eye.

Pixels are counted from the frame's own AOVs: the layers' mask AOVs (where each eye's
iris is seen) and the beauty's alpha (the silhouette)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.support.avatars import demo_folder, godette
from tests.support.highlights import largest_blob
from tests.support.paths import JOBS
from tsuya.rendering.frame import frame_inputs
from tsuya.rendering.gpu import upload
from tsuya.scene import build_scene
from tsuya.sequence import frames
from tsuya.spec import parse_spec


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demo_folder(tmp_path_factory)


def _frame(engine, job) -> dict:
    """Frame 1's EXR arrays (beauty, the layers' AOVs) as float64."""
    scene = build_scene(job)
    fi = frame_inputs(job, scene, frames(job.spec)[0])
    fr = upload(scene, engine)
    try:
        arrays = fr.new_arrays()
        fr.render(fi.camera, fi.light, fi.placements, arrays)
        return {
            k: np.asarray(v, np.float64)[..., 0 if v.shape[-1] == 1 else slice(None)]
            for k, v in arrays.exr.items()
        }
    finally:
        fr.release()


def _eyes_job(demo, name: str, expressions: dict):
    eye = {"texture": "sparkle.png", "footprint": [0.3, 0.42]}
    return parse_spec(
        {
            "mesh": {"path": name},
            "resolution": [224, 224],
            "camera": {"frame": "head"},
            "expressions": expressions,
            "highlights": [
                {**eye, "name": "eye_l", "mask": {"parts": ["EyeL_1"]}},
                {**eye, "name": "eye_r", "mask": {"parts": ["EyeR_1"]}},
            ],
            "aa": {"mode": "none"},
            "outputs": {"exr": {"aovs": ["eye_l.mask", "eye_r.mask"]}},
        },
        demo,
    )


@pytest.mark.parametrize("name", ["avatar_vrm0.vrm", "avatar_vrm1.vrm"])
def test_blink_at_1_closes_the_eyes(engine, demo, name, failure_dir):
    """blink at 1: each iris shows at most 20 % of the pixels it shows open (its mask
    AOV); blinkLeft closes only the left one."""
    open_ = _frame(engine, _eyes_job(demo, name, {"blink": 0.0}))
    shut = _frame(engine, _eyes_job(demo, name, {"blink": 1.0}))
    left = _frame(engine, _eyes_job(demo, name, {"blinkLeft": 1.0}))
    try:
        for eye in ("eye_l", "eye_r"):
            n_open = int((open_[f"{eye}.mask"] > 0.5).sum())
            n_shut = int((shut[f"{eye}.mask"] > 0.5).sum())
            assert n_open > 100, (eye, n_open)
            assert n_shut <= 0.2 * n_open, (eye, n_open, n_shut)
        assert (left["eye_l.mask"] > 0.5).sum() <= 0.2 * (open_["eye_l.mask"] > 0.5).sum()
        assert (left["eye_r.mask"] > 0.5).sum() == (open_["eye_r.mask"] > 0.5).sum()
    except AssertionError:
        for k, a in (("open", open_), ("blink", shut)):
            failure_dir.save(f"{name}_{k}_irises", a["eye_l.mask"] + a["eye_r.mask"])
        raise


def _silhouette(alpha: np.ndarray) -> tuple[int, int]:
    ys, xs = np.nonzero(alpha > 0.5)
    return int(np.ptp(xs)) + 1, int(np.ptp(ys)) + 1


def test_godette_in_the_a_pose_is_much_narrower_framed_whole(engine, failure_dir):
    """Framed `full`, her T-pose is nearly as wide as tall; the A-pose (arms 60 degrees
    down) brings width / height well under it."""
    g = str(godette())
    shapes = {}
    for pose in ("rest", "a"):
        job = parse_spec(
            {"mesh": {"path": g}, "pose": pose, "resolution": [160, 160], "camera": {"frame": "full"},
             "aa": {"mode": "none"}, "outputs": {"exr": {"aovs": []}}},
            JOBS, sandbox=False,
        )  # fmt: skip
        beauty = _frame(engine, job)["beauty"]
        shapes[pose] = (_silhouette(beauty[..., 3]), beauty)
    (wt, ht), (wa, ha) = shapes["rest"][0], shapes["a"][0]
    try:
        assert wt / ht > 0.7, (wt, ht)
        assert wa / ha < 0.7 * (wt / ht), ((wa, ha), (wt, ht))
    except AssertionError:
        for k, (_, b) in shapes.items():
            failure_dir.save(f"godette_{k}_full", b)
        raise


def test_the_posed_godette_turntable_shows_her_face_and_a_star_in_each_eye(engine, failure_dir):
    """Frame 1 of jobs/godette_posed_turntable.json (Godette in place): both eyes in view,
    each on its side, looking at the camera, the highlights only on their masks and a
    star in each eye; the manifest records the pose."""
    d = json.loads((JOBS / "godette_posed_turntable.json").read_text())
    d["mesh"]["path"] = str(godette())
    d["outputs"]["exr"]["aovs"] = ["highlight"] + [f"{h['name']}.mask" for h in d["highlights"]]
    job = parse_spec(d, JOBS, sandbox=False)
    a = _frame(engine, job)
    alpha = a["highlight"][..., 3]
    scene = build_scene(job)
    assert scene.record()["pose"]["pose"] == "a"
    assert scene.record()["pose"]["expressions"]["happy"] == 1.0
    assert scene.record()["pose"]["look_at"]["type"] == "expression"
    try:
        cx = {}
        for eye in ("eye_l", "eye_r"):
            m = a[f"{eye}.mask"] > 0
            assert m.sum() > 40, eye
            cx[eye] = float(np.nonzero(m)[1].mean())
            star = largest_blob(alpha * m > 0.25)
            assert star is not None and star.w >= 3 and star.h >= 3, (eye, star)
        assert cx["eye_l"] > alpha.shape[1] / 2 > cx["eye_r"]
        anywhere = np.any([a[f"{h['name']}.mask"] > 0 for h in d["highlights"]], axis=0)
        from scipy.ndimage import binary_dilation

        assert int(((alpha > 0.05) & ~binary_dilation(anywhere)).sum()) == 0
    except AssertionError:
        failure_dir.save("godette_posed_frame1", a["beauty"])
        raise


@pytest.mark.parametrize("version", ["0", "1"])
def test_a_posed_demo_avatar_against_the_reference(engine, demo, failure_dir, version):
    """The frame pass and the float64 reference draw the same posed avatar (relaxed, a
    smile, a blush, eyes turned): both take the scene's posed mesh and materials."""
    from tests.gl.test_materials import check, job
    from tests.support.avatars import gl_and_reference

    mesh = demo / f"avatar_vrm{version}.vrm"
    j = job(
        mesh, demo, {"frame": "bust", "ry": 20}, pose="relaxed",
        expressions={"happy": 0.7, "blush": 0.5}, look_at={"yaw": 30, "pitch": 10},
    )  # fmt: skip
    gl, ref, scene = gl_and_reference(engine, j)
    assert scene.mesh.posed["pose"] == "relaxed"
    check(gl, ref, failure_dir, f"posed_demo{version}")


def test_posed_godette_against_the_reference(engine, failure_dir):
    from tests.gl.test_materials import check, job
    from tests.support.avatars import gl_and_reference

    path = godette()
    j = job(path, path.parent, {"frame": "full"}, pose="a", expressions={"joy": 1.0},
            look_at={"yaw": -20, "pitch": 0})  # fmt: skip
    gl, ref, scene = gl_and_reference(engine, j)
    assert scene.mesh.posed["look_at"]["type"] == "expression"
    check(gl, ref, failure_dir, "posed_godette")

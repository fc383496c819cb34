"""The sample avatar jobs as a new user runs them: jobs/avatar_turntable.json (the demo
avatar that `tsuya demo` makes, what `make demo` renders first) and
jobs/godette_turntable.json (the shared Godette, used in place). Frame 1 shows the face,
with a hair band on the hair only and a shaped star in each eye.

"On the hair" is checked twice: against the layer's own mask AOV (nothing outside it, a
pixel of anti-aliasing aside) and against a CPU ray cast of every pixel
(`Scene.piece_at`, with the frame pass's alpha cut-outs): the band is on pixels that show
hair, not on the forehead seen through the cut gaps of the bangs."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from tests.support.avatars import demo_folder, godette
from tests.support.highlights import assert_band, assert_star
from tests.support.paths import JOBS
from tests.test_cli import tsuya
from tsuya.io.images import read_pixels_raw
from tsuya.rendering.batch import render_job
from tsuya.rendering.frame import frame_inputs
from tsuya.scene import build_scene
from tsuya.sequence import frames
from tsuya.spec import parse_spec

DEMO_ASSETS = ["avatar_vrm0.vrm", "hair_band.png", "sparkle.png"]
# what each job's hair is, by the file's own names: the demo avatar's hair materials,
# Godette's hair cap with its bangs and her three buns (tests/io/test_pieces.py)
HAIR = {
    "avatar_turntable": lambda p: p.material in ("Hair", "HairCards"),
    "godette_turntable": lambda p: p.id in (2, 34, 35, 36),
}


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demo_folder(tmp_path_factory)


def test_avatar_job_renders_from_the_cli(demo, tmp_path):
    """The committed job and its key files, with the assets `tsuya demo` writes beside
    them (as `make demo` lays them out): front and back frames, the VRM 0.x file turned
    to face the camera, an eyeball behind each flat iris, the MToon outlines drawn."""
    shutil.copy(JOBS / "avatar_turntable.json", tmp_path)
    (tmp_path / "keys").mkdir()
    for k in JOBS.glob("keys/avatar_*.json"):
        shutil.copy(k, tmp_path / "keys")
    (tmp_path / "assets").mkdir()
    for name in DEMO_ASSETS:
        shutil.copy(demo / name, tmp_path / "assets")
    out = tmp_path / "out"
    r = tsuya("render", tmp_path / "avatar_turntable.json", "--frames", "1,13", "--out", out)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("2 frames in ")
    m = json.loads((out / "manifest.json").read_text())
    assert [f["frame"] for f in m["frames"]] == [1, 13]
    assert [f["view"] for f in m["frames"]] == [[-5.0, 0.0], [-5.0, 180.0]]
    mesh = m["mesh"]
    assert mesh["vrm"]["version"] == "0.x" and mesh["turn"]["degrees"] == 180.0
    assert mesh["framing"]["frame"] == "bust" and mesh["cel_source"] == "material"
    assert mesh["outlines"] == ["Cloth", "Hair", "Skin"]
    assert {k: v["fit"] for k, v in m["proxies"].items() if k.startswith("eye")} == {
        "eye_l": "flat",
        "eye_r": "flat",
    }
    for f in m["frames"]:
        px, info = read_pixels_raw(out / f["files"]["exr"])
        assert {"diffuse.R", "highlight.A", "N.Z", "Z"} <= set(info["channels"])
        assert np.isfinite(px).all() and (out / f["files"]["png"]).is_file()


def _frame_1(name: str, demo, out):
    """Frame 1 of jobs/NAME.json with the highlight and every layer's mask AOV (the job's
    own textures from the demo folder, so no `make demo` is needed): (channel getter,
    job, spec dict, manifest)."""
    d = json.loads((JOBS / f"{name}.json").read_text())
    if name == "avatar_turntable":
        d["mesh"]["path"] = str(demo / "avatar_vrm0.vrm")
    else:
        d["mesh"]["path"] = str(godette())  # the shared assets wherever they are
    for h in d["highlights"]:
        h["texture"] = str(demo / h["texture"].removeprefix("assets/"))
    d["outputs"]["exr"]["aovs"] = ["highlight"] + [f"{h['name']}.mask" for h in d["highlights"]]
    d["outputs"]["png"] = None
    job = parse_spec(d, JOBS, sandbox=False)
    m = render_job(job, frames=[1], out_dir=out)
    px, info = read_pixels_raw(out / m["frames"][0]["files"]["exr"])
    return (lambda c: px[..., info["channels"].index(c)]), job, d, m


@pytest.mark.parametrize("name", sorted(HAIR))
def test_frame_1_face_hair_band_and_a_star_in_each_eye(name, engine, demo, tmp_path, failure_dir):
    """Frame 1 faces the camera (both eyes, each on its side), the highlight is only
    where its layers' masks are, the band is on hair and across it, and each eye holds a
    shaped star on its eyeball proxy. On failure: the highlight over the masks."""
    if name == "godette_turntable":
        godette()  # skips where ../shared is absent
    ch, job, d, m = _frame_1(name, demo, tmp_path)
    assert m["proxies"]["eye_l"]["fit"] == "flat" and m["proxies"]["eye_r"]["fit"] == "flat"
    alpha = ch("highlight.A")
    masks = {h["name"]: ch(f"{h['name']}.mask") for h in d["highlights"]}
    try:
        # the face: both eyes in view, the avatar's left eye on the image's right
        cx = {}
        for eye in ("eye_l", "eye_r"):
            assert masks[eye].sum() > 300, f"the {eye} is in view"
            cx[eye] = float(np.nonzero(masks[eye])[1].mean())
        assert cx["eye_l"] > alpha.shape[1] / 2 > cx["eye_r"]
        # no highlight off its layers' masks (but the anti-aliased pixel at their edges)
        anywhere = binary_dilation(np.any([mk > 0 for mk in masks.values()], axis=0))
        assert int(((alpha > 0.05) & ~anywhere).sum()) == 0
        # the band is on pixels that show hair (a ray cast), a band across it
        scene = build_scene(job)
        cam = frame_inputs(job, scene, frames(job.spec)[0]).camera
        ys, xs = np.mgrid[0 : alpha.shape[0], 0 : alpha.shape[1]] + 0.5
        piece = scene.piece_at(cam, xs, ys)
        is_hair = np.array([HAIR[name](p) for p in scene.mesh.pieces.pieces] + [False])
        hair = binary_dilation(is_hair[piece])  # piece -1 (nothing) reads the False
        band = alpha * (masks["hair_band"] > 0)
        assert int(((band > 0.05) & ~hair).sum()) == 0
        b = assert_band(alpha, masks["hair_band"] > 0, f"{name} hair")
        for eye in ("eye_l", "eye_r"):
            s = assert_star(alpha, masks[eye] > 0, f"{name} {eye}")
            print(f"{name} {eye}: star {s.w}x{s.h} px, fill {s.fill:.2f}")
        print(f"{name} band: {b.w}x{b.h} px, {b.share:.2f} of its ink")
    except AssertionError:
        rgb = np.stack(
            [np.maximum(alpha, masks["hair_band"] * 0.3)]
            + [masks[e] * 0.6 + alpha * 0.4 for e in ("eye_l", "eye_r")],
            -1,
        )
        failure_dir.save(f"{name}_frame1_highlight_over_masks", rgb)
        raise

"""Aimed keys and pinned highlights (tsuya.aim) on real meshes.

- An aimed-key job on the demo avatar (made by code), one key aimed at a pixel and one
  at a point: a gaussian highlight's peak, in GL's highlight AOV and in the float64
  reference, is within 1 px of the target (the pixel; the point's projection).
- Pinned sparkles through the sample jobs' 24-frame turntables (the demo avatar, and
  Godette where ../shared is there): wherever the pin shows (the manifest's fade), the
  layer's mask AOV covers its pixel and the highlight's peak is within 2 px of the
  point's projection; where it is hidden, the layer draws nothing.
- Errors name the key: off the mask, hidden, an unknown piece or bone, a solved v
  outside v_range, aimed keys that share an angle, keys of the wrong form.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from tests.support.avatars import demo_folder, gl_and_reference, godette
from tests.support.highlights import gaussian, peak
from tests.support.paths import JOBS
from tsuya import aim
from tsuya.camera import make_camera
from tsuya.errors import SpecError
from tsuya.io.images import read_pixels_raw, write_exr
from tsuya.rendering.batch import render_job
from tsuya.scene import build_scene
from tsuya.sequence import FrameAngles
from tsuya.spec import parse_spec

FACE = 14  # the demo avatar's face piece (Face, material Skin)
VIEW_A, VIEW_B, LIGHT = (-5.0, 0.0), (5.0, 30.0), (-30.0, 30.0)
PIXEL = (150.5, 140.5)  # on the cheek at VIEW_A, 256 x 256


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    folder = demo_folder(tmp_path_factory)
    write_exr(folder / "gauss.exr", gaussian().astype(np.float32), list("RGBA"), ["float"] * 4)
    return folder


def spot_job(demo, keys, **layer):
    """The demo avatar at 256 x 256, head framed, a gaussian `spot` on the face (reflect,
    gamma 0.5 over the auto sphere), one sample per pixel and the direct lookup (as the
    reference takes them), frames at VIEW_A and VIEW_B."""
    d = {
        "mesh": {"path": str(demo / "avatar_vrm0.vrm")},
        "resolution": [256, 256],
        "camera": {"frame": "head"},
        "sequence": {
            "kind": "frames",
            "frames": [
                {"view": {"rx": v[0], "ry": v[1]}, "light": {"rx": LIGHT[0], "ry": LIGHT[1]}}
                for v in (VIEW_A, VIEW_B)
            ],
        },
        "highlights": [
            {
                "name": "spot",
                "texture": "gauss.exr",
                "footprint": [0.15, 0.15],
                "gamma": 0.5,
                "mask": {"pieces": [FACE]},
                "keys": {"version": 1, "keys": keys},
                **layer,
            }
        ],
        "aa": {"mode": "none"},
        "env": {"mode": "direct"},
        "outputs": {"exr": {"aovs": ["highlight", "spot.mask"]}, "png": None},
    }
    return parse_spec(d, demo, sandbox=False)


def key(view, aim_=None, **kw):
    k = {"view": {"rx": view[0], "ry": view[1]}, "light": {"rx": LIGHT[0], "ry": LIGHT[1]}}
    return k | ({"aim": aim_} if aim_ is not None else {}) | kw


def cheek_point(demo) -> list[float]:
    """A point of the other cheek, 2 mm off the surface (the solve takes the closest point
    of the face piece)."""
    job = spot_job(demo, [key(VIEW_A, u=0.5, v=0.5)])
    scene = build_scene(job)
    cam = make_camera(job, FrameAngles(0, VIEW_A, LIGHT), scene.fit)
    t = aim.target_at_pixel(scene, 0, cam, 105.5, 140.5, "aim")
    return (t.p + 0.002 * t.n).tolist()


def test_aimed_keys_put_a_gaussian_peak_on_the_target_in_gl_and_the_reference(
    engine, demo, failure_dir
):
    """Key A aims at PIXEL of its view, key B at a point; each frame is at one key's
    view and light, so the keyed (u, v) is that key's solve. The peak of the highlight
    (within the layer's mask) is within 1 px of the target in both renderers."""
    job = spot_job(
        demo, [key(VIEW_A, {"pixel": list(PIXEL)}), key(VIEW_B, {"point": cheek_point(demo), "piece": FACE})]
    )  # fmt: skip
    for frame in (0, 1):
        gl, ref, scene = gl_and_reference(engine, job, ss=1, frame=frame)
        if frame == 0:
            want = np.array(PIXEL)
        else:
            rec = scene.aims[0]["keys"][1]
            cam = make_camera(job, FrameAngles(1, VIEW_B, LIGHT), scene.fit)
            want, _ = cam.project(np.array(rec["point"]))
            assert rec["piece"] == FACE and np.allclose(rec["pixel"], want, atol=1e-3)
        for name, alpha, mask in (
            ("GL", gl["highlight"][..., 3], gl["spot.mask"][..., 0] > 0),
            ("reference", ref["highlight"][..., 3], ref["mask"][..., 0] > 0),
        ):
            got = peak(alpha, mask)
            err = float(np.hypot(*(got - want)))
            print(f"frame {frame} {name}: peak {got.round(3)} target {want.round(3)}: {err:.3f} px")
            if err >= 1.0:
                failure_dir.save(
                    f"aim_frame{frame}_{name}", np.stack([alpha, mask * 0.3, alpha], -1)
                )
            assert err < 1.0, (frame, name, err)


def test_the_manifest_and_tsuya_keys_show_the_solved_keys(demo, tmp_path):
    """The manifest's `aims` holds each aimed key's solve; frame A's keyed position is
    key A's (u, v), exactly."""
    job = spot_job(demo, [key(VIEW_A, {"pixel": list(PIXEL)}), key(VIEW_B, u=0.3, v=0.45)])
    d = job.spec.model_dump(mode="json")
    d["outputs"] = {"dir": str(tmp_path), "exr": None, "png": {"bits": 8}}
    m = render_job(parse_spec(d, demo, sandbox=False), frames=[1])
    rec = m["aims"]["spot"]
    assert rec["pin"] is None and [k["key"] for k in rec["keys"]] == [0]
    k0 = rec["keys"][0]
    assert k0["aim"] == {"pixel": list(PIXEL)} and k0["pixel"] == list(PIXEL)
    assert m["frames"][0]["highlights"]["spot"] == pytest.approx([k0["u"], k0["v"]], abs=1e-8)


# ---------------------------------------------------------------- pinned turntables


def _turntable(name: str, demo, out, gauss: bool = True):
    """Every frame of jobs/NAME.json with each layer's mask and the highlight AOVs; the
    eye layers' sparkle swapped for the gaussian (same footprint) when `gauss`, so that
    their peaks are points. Returns (manifest, channel getter per frame, job)."""
    d = json.loads((JOBS / f"{name}.json").read_text())
    if name == "avatar_turntable":
        d["mesh"]["path"] = str(demo / "avatar_vrm0.vrm")
    for h in d["highlights"]:
        tex = "gauss.exr" if gauss and "pin" in h else h["texture"].removeprefix("assets/")
        h["texture"] = str(demo / tex)
    d["outputs"] = {"dir": str(out), "name": "t", "png": None,
                    "exr": {"aovs": ["highlight"] + [f"{h['name']}.mask" for h in d["highlights"]]}}  # fmt: skip
    job = parse_spec(d, JOBS, sandbox=False)
    m = render_job(job)

    def channels(rec):
        px, info = read_pixels_raw(out / rec["files"]["exr"])
        return lambda c: px[..., info["channels"].index(c)]

    return m, channels, job


@pytest.mark.parametrize("name", ["avatar_turntable", "godette_turntable"])
def test_a_pinned_sparkle_stays_on_its_point_through_the_turn(name, demo, tmp_path, failure_dir):
    if name == "godette_turntable":
        godette()  # skips where ../shared is absent
    m, channels, job = _turntable(name, demo, tmp_path)
    pinned = [h.name for h in job.spec.highlights if h.pin is not None]
    assert len(pinned) == 2 and len(m["frames"]) == 24
    shown, worst = 0, 0.0
    for rec in m["frames"]:
        ch = channels(rec)
        alpha = ch("highlight.A")
        for layer in pinned:
            pin, mask = rec["pins"][layer], ch(f"{layer}.mask") > 0
            if pin["fade"] == 0.0:  # hidden: the layer draws nothing
                assert float((alpha * mask).max(initial=0.0)) < 1e-3, (rec["frame"], layer)
                continue
            shown += 1
            x, y = (int(c) for c in pin["pixel"])
            assert mask[y, x], f"frame {rec['frame']}: {layer}'s pin is seen, its mask is not there"
            err = float(np.hypot(*(peak(alpha, mask) - pin["pixel"])))
            worst = max(worst, err)
            if err > 2.0:
                failure_dir.save(
                    f"{name}_{rec['frame']}_{layer}", np.stack([alpha, mask * 0.3, alpha], -1)
                )
            assert err <= 2.0, (rec["frame"], layer, err)
    print(f"{name}: {shown} pinned sparkles shown in 24 frames, worst peak {worst:.2f} px")
    assert shown >= 20  # both eyes over most of the front half of the turn


# ---------------------------------------------------------------- errors


def _err(demo, keys, **layer) -> SpecError:
    with pytest.raises(SpecError) as e:
        build_scene(spot_job(demo, keys, **layer))
    return e.value


def test_aim_errors_name_the_key(demo):
    k0 = "highlights[0].keys.keys[1].aim"
    good = key(VIEW_B, u=0.5, v=0.5)
    e = _err(demo, [good, key(VIEW_A, {"pixel": [128.5, 60.5]})])  # the hair
    assert e.field == k0 and "not on the layer's mask" in e.reason and "Hair" in e.reason
    e = _err(demo, [good, key(VIEW_A, {"pixel": [3.5, 3.5]})])  # the background
    assert e.field == k0 and "shows no surface" in e.reason
    back = [0.0, 1.43, -0.2]  # the back of the head: the face's nearest point is hidden
    e = _err(demo, [good, key((-5.0, 180.0), {"point": [0.0, 1.40, 0.12], "piece": FACE})])
    assert e.field == k0 and "hidden" in e.reason
    e = _err(demo, [good, key(VIEW_A, {"point": back, "piece": 999})])
    assert e.field == f"{k0}.piece" and "no piece 999" in e.reason
    e = _err(demo, [good, key(VIEW_A, {"point": back, "bone": "tail"})])
    assert e.field == f"{k0}.bone" and "no bone 'tail'" in e.reason and "head" in e.reason
    e = _err(demo, [good, key(VIEW_A, {"point": back})])  # nearest: the hair, off the mask
    assert e.field == k0 and "not on the layer's mask" in e.reason
    e = _err(demo, [good, key(VIEW_A, {"pixel": [300.0, 10.0]})])
    assert e.field == f"{k0}.pixel" and "outside the 256x256 frame" in e.reason


def test_pin_errors_name_the_pin(demo):
    e = _err(demo, [], pin={"point": [0.0, 1.43, -0.2]})
    assert e.field == "highlights[0].pin" and "not on the layer's mask" in e.reason
    e = _err(demo, [], pin={"point": [0.0, 1.43, 0.1], "piece": 77})
    assert e.field == "highlights[0].pin.piece"


def test_a_solved_v_outside_v_range_is_refused(demo):
    job = spot_job(demo, [key(VIEW_A, {"pixel": list(PIXEL)})])
    scene = build_scene(job)
    v = scene.aims[0]["keys"][0]["v"]
    d = job.spec.model_dump(mode="json")
    d["highlights"][0]["keys"]["v_range"] = [0.0, v - 0.05]
    with pytest.raises(SpecError) as e:
        build_scene(parse_spec(d, demo, sandbox=False))
    assert e.value.field == "highlights[0].keys.keys[0].aim" and "v_range" in e.value.reason


def test_aimed_keys_at_one_angle_with_two_solves_say_to_pin(demo):
    """Two aimed keys of a turntable (same drx) solve to two v: refused, naming both and
    saying what to do instead."""
    e = _err(
        demo, [key(VIEW_A, {"pixel": list(PIXEL)}), key((-5.0, 30.0), {"pixel": [120.5, 150.5]})]
    )
    assert e.field == "highlights[0].keys" and "keys[0]" in e.reason and "keys[1]" in e.reason
    assert "pin the layer" in e.reason


def test_key_forms_follow_the_pin(demo):
    pin = {"point": [0.03, 1.42, 0.12], "piece": FACE}
    with pytest.raises(SpecError) as e:
        spot_job(demo, [key(VIEW_A, u=0.5, v=0.5)], pin=pin)
    assert e.value.field == "highlights[0].keys.keys[0].u" and "pinned" in e.value.reason
    with pytest.raises(SpecError) as e:
        spot_job(demo, [key(VIEW_A, offset=[0.01, 0.0])])
    assert e.value.field == "highlights[0].keys.keys[0].offset"
    with pytest.raises(SpecError) as e:
        spot_job(demo, [key(VIEW_A)])
    assert (
        e.value.field == "highlights[0].keys.keys[0]" and "give u and v, or aim" in e.value.reason
    )


def test_a_pinned_layers_offset_key_moves_it_by_the_offset(demo):
    """The keyed offset adds to the pin's solve: (u, v) = (u_pin + du, v_pin + dv); an
    aimed key in a pinned layer becomes the offset from the pin to its point."""
    pin = {"point": cheek_point(demo), "piece": FACE}
    job = spot_job(demo, [key(VIEW_A, offset=[0.02, -0.01], scale=[0.8, 0.8])], pin=pin)
    scene = build_scene(job)
    cam = make_camera(job, FrameAngles(0, VIEW_A, LIGHT), scene.fit)
    (at,) = aim.pinned(scene, cam)
    (pl,) = aim.frame_placements(scene, cam, -25.0, 30.0)
    assert (pl.u, pl.v) == pytest.approx(((at.u + 0.02) % 1.0, at.v - 0.01), abs=1e-12)
    assert pl.scale == (0.8, 0.8) and pl.opacity == at.fade == 1.0
    job = spot_job(demo, [key(VIEW_A, {"pixel": list(PIXEL)})], pin=pin)
    scene = build_scene(job)
    (pl,) = aim.frame_placements(scene, cam, -25.0, 30.0)
    solo = aim.aim_at(build_scene(spot_job(demo, [key(VIEW_A, u=0.5, v=0.5)])), 0, cam, PIXEL)
    assert (pl.u, pl.v) == pytest.approx((solo.u, solo.v), abs=1e-9)


# ---------------------------------------------------------------- the CLI


def test_keys_aim_prints_and_writes_the_key(demo, tmp_path):
    from tests.test_cli import tsuya

    keys = tmp_path / "keys.json"
    keys.write_text(
        json.dumps(
            {"version": 1, "interpolation": "linear", "keys": [key((10.0, -30.0), u=0.6, v=0.5)]}
        )
    )
    d = spot_job(demo, []).spec.model_dump(mode="json")
    d["highlights"][0]["keys"] = str(keys)
    d["highlights"][0]["texture"] = str(demo / "gauss.exr")
    (tmp_path / "job.json").write_text(json.dumps(d))
    args = ("keys", "aim", tmp_path / "job.json", "--layer", "spot", "--frame", "1")
    r = tsuya(*args, "--pixel", *PIXEL)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["key"]["view"] == {"rx": -5.0, "ry": 0.0} and out["key"]["aim"]["piece"] == FACE
    assert out["pixel"] == pytest.approx(list(PIXEL), abs=1e-3) and "written" not in out
    r = tsuya(*args, "--pixel", *PIXEL, "--write")
    assert r.returncode == 0, r.stderr
    written = json.loads(keys.read_text())
    assert written["interpolation"] == "linear" and len(written["keys"]) == 2
    # sorted by dry: the new key (dry 30) before the old one (dry 60); one key per line
    assert [k.get("aim") is not None for k in written["keys"]] == [True, False]
    assert sum('"view"' in line for line in keys.read_text().splitlines()) == 2
    r = tsuya(
        "keys",
        tmp_path / "job.json",
        "--layer",
        "spot",
        "--view",
        "-5",
        "0",
        "--light",
        "-30",
        "30",
    )
    assert r.returncode == 0, r.stderr
    shown = json.loads(r.stdout)
    assert (shown["u"], shown["v"]) == pytest.approx((out["u"], out["v"]), abs=1e-6)
    assert shown["aims"]["keys"][0]["key"] == 0
    r = tsuya(*args, "--pixel", "128.5", "60.5")
    assert r.returncode == 2 and "not on the layer's mask" in r.stderr
    r = tsuya("keys", keys)
    assert r.returncode == 2 and "keys.keys[0].aim" in r.stderr and "give the job" in r.stderr


def test_sample_jobs_copied_with_their_keys_still_render(demo, tmp_path):
    """The sample avatar job and its key files, copied as the README's recipe says."""
    shutil.copy(JOBS / "avatar_turntable.json", tmp_path)
    shutil.copytree(JOBS / "keys", tmp_path / "keys")
    (tmp_path / "assets").mkdir()
    for n in ("avatar_vrm0.vrm", "hair_band.png", "sparkle.png"):
        shutil.copy(demo / n, tmp_path / "assets")
    job = parse_spec(
        json.loads((tmp_path / "avatar_turntable.json").read_text()), tmp_path, sandbox=False
    )
    scene = build_scene(job)
    assert [p is not None for p in scene.pins] == [False, True, True]

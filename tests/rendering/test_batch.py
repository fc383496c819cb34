"""The batch (rendering.batch.render_job): frames chosen by number, the settings the
error model chose recorded in the manifest, and the framing (framing.fit): the camera's
`distance: auto` counts only what is drawn. Vertices no face uses, and those that only
zero-area faces use, must not move the camera (they used to shift the highlight by +-3.4
px between the frames of a turntable)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tsuya.framing import fit
from tsuya.io.images import read_pixels_raw, write_png
from tsuya.io.meshes import MeshData, load_mesh
from tsuya.quality.auto import choose_settings
from tsuya.quality.choose import EDGE_SSAA
from tsuya.rendering.batch import Cancelled, render_job
from tsuya.rendering.frame import model_frames
from tsuya.scene import build_scene
from tsuya.spec import SpecError, parse_spec


def _obj(path: Path, v: np.ndarray, f: np.ndarray) -> Path:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(v, np.float64).tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(f).tolist()]
    path.write_text("\n".join(lines) + "\n")
    return path


def _meshes(folder: Path) -> tuple[Path, Path]:
    """An icosphere, and the same with junk: a vertex no face uses, a far vertex used only
    by a face that repeats it, and three far collinear vertices making a sliver of no area."""
    ico = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(ico.vertices), np.asarray(ico.faces)
    n = len(v)
    junk_v = np.array([[-20.0, 5.0, 0.0], [9.0, 0.0, 0.0], [0, 7, 0], [0, 8, 1], [0, 9, 2]])
    junk_f = np.array([[n + 1, n + 1, 0], [n + 2, n + 3, n + 4]])
    clean = _obj(folder / "clean.obj", v, f)
    dirty = _obj(folder / "dirty.obj", np.vstack([v, junk_v]), np.vstack([f, junk_f]))
    return clean, dirty


def test_bounds_ignore_unused_and_degenerate_only_vertices(tmp_path):
    clean, dirty = (load_mesh(p) for p in _meshes(tmp_path))
    assert len(dirty.positions) > len(clean.positions)  # the junk is really loaded
    assert np.abs(dirty.positions).max() == 9.0
    np.testing.assert_array_equal(dirty.bounds(), clean.bounds())
    # a vertex no face uses (the loader drops them; MeshData built by hand may have one)
    unused = MeshData(
        np.vstack([clean.positions, [[-20.0, 5.0, 0.0]]]),
        np.vstack([clean.normals, [[0.0, 0.0, 1.0]]]).astype(np.float32),
        clean.faces,
        None,
    )
    np.testing.assert_array_equal(unused.bounds(), clean.bounds())
    a, b = fit(clean), fit(dirty)
    np.testing.assert_array_equal(a.target, b.target)
    assert a.radius == b.radius
    # a face mask: only its faces' vertices
    upper = np.zeros(len(dirty.faces), bool)
    upper[np.flatnonzero(dirty.positions[dirty.faces][:, :, 1].min(axis=1) > 0.5)] = True
    upper[-2:] = True  # the degenerate faces, masked in, still do not count
    lo, hi = dirty.bounds(upper)
    assert lo[1] > 0.5 and hi[1] <= 1.0 + 1e-9


def test_degenerate_faces_do_not_move_a_turntable(engine, tmp_path):
    clean, dirty = _meshes(tmp_path)
    write_png(tmp_path / "dot.png", np.full((8, 8, 4), 255, np.uint8))
    frames = {}
    for p in (clean, dirty):
        spec = {
            "mesh": {"path": p.name},
            "resolution": [64, 64],
            "highlights": [{"texture": "dot.png", "footprint": [0.2, 0.2]}],
            "sequence": {"kind": "turntable", "frames": 3, "degrees": 90},
            "env": {"mode": "direct"},
            "aa": {"mode": "none"},
            "outputs": {"dir": f"out_{p.stem}", "exr": None, "png": {"bits": 8}},
        }
        (tmp_path / f"{p.stem}.json").write_text(json.dumps(spec))
        m = render_job(parse_spec(spec, tmp_path), engine=engine)
        out = tmp_path / f"out_{p.stem}"
        frames[p.stem] = [read_pixels_raw(out / r["files"]["png"])[0] for r in m["frames"]]
    for a, b in zip(frames["clean"], frames["dirty"]):
        assert a[..., 3].sum() > 500  # the sphere is in the picture
        np.testing.assert_array_equal(a, b)


def _ball_job(folder: Path, **over) -> dict:
    _obj(folder / "ball.obj", *(lambda m: (m.vertices, m.faces))(trimesh.creation.icosphere(3)))
    yy, xx = np.mgrid[0:16, 0:16]
    disc = np.zeros((16, 16, 4), np.uint8)
    disc[np.hypot(xx - 7.5, yy - 7.5) < 6] = 255
    write_png(folder / "disc.png", disc)
    spec = {
        "mesh": {"path": "ball.obj"},
        "resolution": [64, 64],
        "highlights": [{"name": "disc", "texture": "disc.png", "footprint": [0.3, 0.3]}],
        "outputs": {"dir": "out", "exr": None, "png": {"bits": 8}},
    }
    spec.update(over)
    return spec


def test_defaults_are_measured_by_the_pilot_and_recorded(engine, tmp_path, monkeypatch):
    """`auto` with a highlight: the pilot (rendering.pilot) measures the settings (the
    direct lookup first, then in the order of their estimated frame time) and takes the
    first whose measured error plus the converged render's own is within the tolerance;
    the manifest says so."""
    monkeypatch.setenv("TSUYA_CACHE", str(tmp_path / "cache"))
    m = render_job(parse_spec(_ball_job(tmp_path), tmp_path), engine=engine)
    env = m["env"]
    auto = env["auto"]
    assert auto["auto"] == ["env.mode", "env.face_size", "aa.mode"]
    assert env["mode"] == auto["mode"] in ("cube", "direct")
    assert env["face_size"] == auto["face_size"]
    assert env["aa"]["samples"] == auto["ssaa"]
    assert env["aa"]["mode"] == ("ssaa" if auto["ssaa"] > 1 else "none")
    assert auto["tolerance"] == m["job"]["env"]["tolerance"]
    assert auto["met"] == (auto["predicted_p999"] <= auto["tolerance"])
    pilot = auto["pilot"]
    assert auto["by"] == "pilot" and auto["met"] and pilot["pixels"] > 20
    noise = pilot["noise_p999"]
    assert auto["predicted_p999"] == pytest.approx(auto["measured_p999"] + noise, abs=2e-6)
    tried = pilot["tried"]
    assert [t["ms"] for t in tried] == sorted(t["ms"] for t in tried)
    name = ("direct" if auto["mode"] == "direct" else f"cube {auto['face_size']}") + (
        f", SSAA {auto['ssaa']}"
    )
    i = next(k for k, t in enumerate(tried) if t["setting"] == name)
    assert tried[i]["p999"] == auto["measured_p999"] and tried[i]["ms"] == auto["estimated_ms"]
    # nothing estimated cheaper was within
    assert all(t["p999"] + noise > auto["tolerance"] for t in tried[:i])
    # the tolerance bounds the highlight; edges and terminators get the stated filter
    assert auto["bounds"] == "highlight" and auto["ssaa"] >= EDGE_SSAA
    edges = auto["edges"]
    assert edges["aa"] == env["aa"] and not edges["bounded"]
    assert edges["default"] == {"mode": "ssaa", "samples": EDGE_SSAA}
    # a looser tolerance never costs more
    loose = _ball_job(tmp_path, env={"tolerance": 0.2})
    a2 = render_job(parse_spec(loose, tmp_path), engine=engine)["env"]["auto"]
    assert a2["met"] and a2["estimated_ms"] <= auto["estimated_ms"]


def test_without_a_highlight_the_edges_filter_is_all_and_the_cel_step_is_recorded(engine, tmp_path):
    """No layer: the environment is never looked up and nothing is bounded (met, predicted
    0); `aa: auto` is the edges' pixel filter (SSAA EDGE_SSAA), flat cel or not, and the
    record says what the cel model expects of a step there."""
    step = _ball_job(tmp_path, highlights=[], cel={"softness": 0.0})
    m = render_job(parse_spec(step, tmp_path), engine=engine)
    auto = m["env"]["auto"]
    assert m["env"]["aa"] == {"mode": "ssaa", "samples": EDGE_SSAA} and auto["met"]
    assert auto["predicted_p999"] == 0.0 and "deciding" not in auto
    assert auto["edges"]["cel_predicted_p999"] > auto["tolerance"]  # a step: not bounded
    assert m["env"]["mode"] == "direct"  # nothing to build a cube for
    flat = _ball_job(tmp_path, highlights=[], cel={"shade": [1.0, 1.0, 1.0]})
    m2 = render_job(parse_spec(flat, tmp_path), engine=engine)
    assert m2["env"]["aa"] == {"mode": "ssaa", "samples": EDGE_SSAA}
    assert m2["env"]["auto"]["edges"]["cel_predicted_p999"] == 0.0  # no terminator


def test_an_opaque_background_hides_the_cel_step_from_the_model(engine, tmp_path):
    """The diffuse under an opaque environment never shows: its terminator is no error."""
    cel = {}
    for alpha in (0.0, 1.0):
        layer = {"name": "disc", "texture": "disc.png", "footprint": [0.3, 0.3]}
        layer["background"] = {"color": [0.1, 0.1, 0.1, alpha]}
        spec = _ball_job(tmp_path, highlights=[layer], cel={"softness": 0.0})
        job = parse_spec(spec, tmp_path)
        scene = build_scene(job)
        auto = choose_settings(scene, model_frames(job, scene)).auto
        cel[alpha] = auto["edges"]["cel_predicted_p999"]
        assert "cel" not in auto["deciding"]["terms"]  # never in the bound
    assert cel[0.0] > 0.0 and cel[1.0] == 0.0


def test_fixed_settings_are_kept(engine, tmp_path):
    spec = _ball_job(
        tmp_path, env={"mode": "cube", "face_size": 64}, aa={"mode": "ssaa", "samples": 2}
    )
    m = render_job(parse_spec(spec, tmp_path), engine=engine)
    assert m["env"] == {
        "mode": "cube",
        "face_size": 64,
        "mipmaps": False,
        "aa": {"mode": "ssaa", "samples": 2},
    }
    # one field left auto: only it is chosen
    spec = _ball_job(tmp_path, env={"mode": "cube"}, aa={"mode": "none"})
    m = render_job(parse_spec(spec, tmp_path), engine=engine)
    assert m["env"]["auto"]["auto"] == ["env.face_size"]
    assert m["env"]["aa"] == {"mode": "none", "samples": 1} and m["env"]["mode"] == "cube"


def test_auto_aa_takes_no_samples(tmp_path):
    with pytest.raises(SpecError) as e:
        parse_spec(_ball_job(tmp_path, aa={"mode": "auto", "samples": 2}), tmp_path)
    assert e.value.field == "aa" and "samples" in e.value.reason


def test_frames_are_chosen_by_number(engine, tmp_path):
    """Frame numbers count from `outputs.first_frame`, as the files are named: the frames
    asked for are those of the sequence at (number - first)."""
    seq = {"kind": "turntable", "frames": 4, "degrees": 90}
    outputs = {"dir": "out", "name": "b", "exr": None, "png": {"bits": 8}, "first_frame": 10}
    job = parse_spec(_ball_job(tmp_path, sequence=seq, outputs=outputs), tmp_path)
    m = render_job(job, frames=[11, 13], engine=engine)
    assert [r["frame"] for r in m["frames"]] == [11, 13]
    assert [r["view"][1] for r in m["frames"]] == [22.5, 67.5]  # the sequence's 2nd and 4th
    assert sorted(p.name for p in (tmp_path / "out").glob("*.png")) == ["b.0011.png", "b.0013.png"]
    with pytest.raises(SpecError) as e:
        render_job(job, frames=[9], engine=engine)
    assert e.value.field == "frames" and "outside the job's frames 10-13" in e.value.reason


def test_cancel_stops_before_the_next_frame(engine, tmp_path):
    seq = {"kind": "turntable", "frames": 4, "degrees": 90}
    job = parse_spec(_ball_job(tmp_path, sequence=seq), tmp_path)
    asked = []
    with pytest.raises(Cancelled) as e:
        render_job(job, engine=engine, cancelled=lambda: asked.append(1) or len(asked) > 2)
    assert (e.value.done, e.value.total) == (2, 4)
    assert sorted(p.name for p in (tmp_path / "out").glob("*.png")) == [
        "frame.0001.png",
        "frame.0002.png",
    ]  # the frames started are written whole; no manifest for a cancelled run
    assert not (tmp_path / "out" / "manifest.json").exists()

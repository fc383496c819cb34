"""runner.fit: the camera's `distance: auto` framing counts only what is drawn. Vertices
no face uses, and those that only zero-area faces use, must not move the camera (they
used to shift the highlight by +-3.4 px between the frames of a turntable)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

from tsuya.io.images import read_pixels_raw, write_png
from tsuya.io.meshes import MeshData, load_mesh
from tsuya.runner import fit, render_job
from tsuya.spec import parse_spec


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
        None,
        None,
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


def test_degenerate_faces_do_not_move_a_turntable(renderer, tmp_path):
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
        m = render_job(parse_spec(spec, tmp_path), renderer=renderer)
        out = tmp_path / f"out_{p.stem}"
        frames[p.stem] = [read_pixels_raw(out / r["files"]["png"])[0] for r in m["frames"]]
    for a, b in zip(frames["clean"], frames["dirty"]):
        assert a[..., 3].sum() > 500  # the sphere is in the picture
        np.testing.assert_array_equal(a, b)

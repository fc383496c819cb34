"""Temporal stability: over a 360-frame turntable the highlight's centroid on screen moves
no more per frame than the keyed motion predicts.

The scene: the bench sphere (radius r_px on screen) at 96², camera orbiting a full turn
in 1° steps, light fixed in the world, so Δry sweeps all of [-180, 180) once; the keys
move u with Δry (bench.workloads.keys: u = 0.5 + Δry/720 through the keys, and the closing
segment from Δry 90 back to the first key, the shorter way round, 3x faster). The sphere
is symmetric, so the keyed position is the only thing that moves the highlight.

Prediction: a highlight direction that turns by Δθ between two frames (from the keyed
(u, v) in the manifest) moves a reflection on a sphere by at most about (r_px / 2) Δθ on
screen (the reflected direction turns twice as fast as the normal; x = r sin α).
Asserted: every frame-to-frame centroid jump <= 1.5 (r_px / 2) Δθ + 0.1 px (the 0.1 px
for point sampling of the highlight's edge at aa none). The measured worst ratio is
printed (run with -s) and in docs/benchmarks.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from tsuya.bench import measure, workloads
from tsuya.method.latlong import from_latlong

from ._util import exr_channels, sphere_spec

RES = 96
FRAMES = 360


def centroid(a: np.ndarray) -> np.ndarray:
    ys, xs = np.mgrid[0 : a.shape[0], 0 : a.shape[1]]
    s = a.sum()
    return np.array([(a * xs).sum() / s, (a * ys).sum() / s])


@pytest.mark.parametrize(
    "env", [{"mode": "cube", "face_size": 128}, {"mode": "direct"}], ids=["cube128", "direct"]
)
def test_centroid_path_has_no_jumps(engine, tmp_path, env):
    spec = sphere_spec(tmp_path, res=RES, env=env, frames=FRAMES)
    spec["sequence"] = {"kind": "turntable", "frames": FRAMES, "start": 0.0, "degrees": 360.0}
    h = spec["highlights"][0]
    h["footprint"] = [0.1, 0.1]
    h["background"] = {"color": [0, 0, 0, 0]}  # the highlight AOV is the highlight alone
    spec["outputs"] = {
        "dir": "out",
        "name": "f",
        "exr": {"aovs": ["highlight"], "compression": "none"},
        "png": None,
    }
    r = measure.run_job(engine, tmp_path, spec)
    m = r["manifest"]
    # the keys move u alone over a constant background: the cube is drawn once and turned
    # at lookup every frame after (gl/envmap.py), so the turn is what this path measures
    assert r["rebuilds"] == (1 if env["mode"] == "cube" else 0)
    cents, dirs = [], []
    for rec in m["frames"]:
        a = exr_channels(tmp_path / "out" / rec["files"]["exr"], ["highlight.A"])[..., 0]
        assert np.isfinite(a).all() and a.sum() > 5.0, rec["frame"]
        cents.append(centroid(a))
        dirs.append(from_latlong(*rec["highlights"]["highlight"]))
    cents, dirs = np.array(cents), np.array(dirs)
    # the loop closes: frame 360 would be frame 0
    jumps = np.linalg.norm(np.diff(np.vstack([cents, cents[:1]]), axis=0), axis=1)
    dtheta = np.arccos(np.clip(np.sum(dirs * np.roll(dirs, -1, axis=0), axis=1), -1, 1))
    # sphere radius on screen (perspective, fov 30, distance 5)
    r_px = (
        np.tan(np.arcsin(1.0 / workloads.CAMERA_DISTANCE))
        / np.tan(np.radians(workloads.FOV / 2))
        * RES
        / 2
    )
    predicted = 0.5 * r_px * dtheta
    bound = 1.5 * predicted + 0.1
    worst = int(np.argmax(jumps / bound))
    print(
        f"\n{env['mode']}: r_px {r_px:.1f}; jumps median {np.median(jumps):.3f} px, max {jumps.max():.3f} px "
        f"(frame {int(np.argmax(jumps))}); predicted max {predicted.max():.3f} px; "
        f"worst jump / bound {jumps[worst] / bound[worst]:.2f} at frame {worst} "
        f"(jump {jumps[worst]:.3f}, predicted {predicted[worst]:.3f})"
    )
    assert np.all(jumps <= bound), (worst, jumps[worst], bound[worst])
    # and the path really moves: the keyed motion is not hidden by a frozen highlight
    assert jumps.sum() > 0.5 * predicted.sum()

"""Tiled shading (gl/tiles.py): a supersampled frame too large for one target is shaded
tile by tile and resolved into the output; the tiles cover the frame exactly, and the
frame they make is the one a single target makes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.support.avatars import godette
from tests.support.paths import JOBS
from tsuya.gl import tiles
from tsuya.quality.auto import RenderSettings
from tsuya.rendering.frame import frame_inputs
from tsuya.rendering.gpu import upload
from tsuya.scene import build_scene
from tsuya.sequence import frames as job_frames
from tsuya.spec import parse_spec

TOL_SHARE = 0.002  # pixels (of the covered) whose beauty may differ by more than TOL_ABS
TOL_ABS = 1.0 / 255.0  # ... where a sample on a triangle's edge falls on the other side


def test_tile_size_follows_the_samples():
    assert tiles.tile_px(1, 0) == tiles.TILE
    assert tiles.tile_px(4, 0) == tiles.TILE // 4
    assert tiles.tile_px(1, 4) == tiles.TILE // 2  # 2 x 2 samples a pixel
    assert tiles.tile_px(1, 8) == tiles.TILE // 3
    assert tiles.tile_px(8, 0, limit=16) == 2 and tiles.tile_px(32, 0, limit=16) == 1


@pytest.mark.parametrize(
    "rect,size", [((0, 0, 100, 37), 16), ((5, 9, 16, 16), 16), ((3, 4, 1, 1), 7)]
)
def test_tiles_cover_the_rectangle_once(rect, size):
    x, y, w, h = rect
    seen = np.zeros((y + h + 1, x + w + 1), int)
    for tx, ty, tw, th in tiles.split(rect, size):
        assert 0 < tw <= size and 0 < th <= size
        seen[ty : ty + th, tx : tx + tw] += 1
    want = np.zeros_like(seen)
    want[y : y + h, x : x + w] = 1
    np.testing.assert_array_equal(seen, want)


def test_clip_takes_the_tile_to_the_whole_viewport():
    """The tile's window corners land on clip -1 and +1; the whole frame is the identity."""
    width, height = 200, 120
    tile = (40, 30, 50, 60)
    sx, sy, ox, oy = tiles.clip(tile, width, height)
    for wx, want in ((tile[0], -1.0), (tile[0] + tile[2], 1.0)):
        ndc = 2.0 * wx / width - 1.0
        assert ndc * sx + ox == pytest.approx(want)
    for wy, want in ((tile[1], -1.0), (tile[1] + tile[3], 1.0)):
        ndc = 2.0 * wy / height - 1.0
        assert ndc * sy + oy == pytest.approx(want)
    assert tiles.clip((0, 0, width, height), width, height) == (1.0, 1.0, 0.0, 0.0)


def _godette_job():
    spec = json.loads((JOBS / "godette_turntable.json").read_text())
    spec["mesh"]["path"] = str(godette())
    spec["resolution"] = [96, 80]
    spec["outputs"] = {"dir": "out", "exr": {"aovs": ["highlight", "N", "Z"]}, "png": {"bits": 8}}
    return parse_spec(spec, JOBS, sandbox=False)


@pytest.mark.parametrize("aa", [("ssaa", 4), ("msaa", 4)])
def test_a_tiled_frame_is_the_frame_one_target_draws(engine, monkeypatch, aa, failure_dir):
    """Godette (MToon, outlines, blended materials, three layers), SSAA 4 and MSAA 4, in
    tiles of a few pixels against one target: the same pixels, but for samples on a
    triangle's edge (TOL_SHARE of them by TOL_ABS); the PNG likewise."""
    job = _godette_job()
    scene = build_scene(job)
    f = frame_inputs(job, scene, job_frames(job.spec)[0])
    st = RenderSettings("cube", 128, False, aa[0], aa[1])
    out = {}
    for name, limit in (("one", tiles.TILE), ("tiled", 40)):
        monkeypatch.setattr(tiles, "TILE", limit)
        with engine.current():
            fr = upload(scene, engine, st)
            try:
                a = fr.new_arrays()
                fr.render(f.camera, f.light, f.placements, a)
                out[name] = ({k: v.astype(np.float64) for k, v in a.exr.items()}, a.png.copy(), fr)
                tiles_drawn = len(tiles.split((0, 0, 96, 80), fr.tile))
            finally:
                fr.release()
        out[name] += (tiles_drawn,)
    assert out["one"][3] == 1 and out["tiled"][3] >= 6
    one, tiled = out["one"][0], out["tiled"][0]
    cover = one["beauty"][..., 3] > 0
    assert cover.mean() > 0.2
    for aov in ("beauty", "highlight", "N", "Z"):
        d = np.abs(tiled[aov] - one[aov]).max(axis=-1)
        share = float((d > TOL_ABS).mean())
        if share > TOL_SHARE:
            failure_dir.save_diff(aov, one[aov][..., :3], tiled[aov][..., :3])
        assert share <= TOL_SHARE, (aov, share)
    png = np.abs(out["tiled"][1].astype(int) - out["one"][1].astype(int)).max(axis=-1)
    assert float((png > 1).mean()) <= TOL_SHARE

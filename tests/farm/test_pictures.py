"""Pictures for people: the contact sheet and the key-space map of the sample jobs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from tests.support.paths import ROOT
from tsuya.errors import RenderError
from tsuya.farm.pictures import assemble, contact_sheet, key_map, missing_frames
from tsuya.rendering.batch import render_job
from tsuya.spec import parse_spec


def small(name: str, frames: int):
    if not (ROOT / "jobs" / "assets" / "head.glb").is_file():
        pytest.skip("demo assets missing: run `make demo` (or `tsuya demo --out jobs/assets`)")
    d = json.loads((ROOT / "jobs" / f"{name}.json").read_text())
    d["resolution"] = [64, 64]
    d["env"]["face_size"] = 64
    d["sequence"]["frames"] = frames
    return parse_spec(d, ROOT / "jobs")


@pytest.mark.parametrize("name", ["turntable", "light_sweep"])
def test_contact_sheet_and_key_map_of_the_sample_jobs(name, engine, tmp_path):
    job = small(name, 5)
    out = tmp_path / "out"
    m = render_job(job, frames=[1, 2, 3, 4], out_dir=out, engine=engine)
    with pytest.raises(RenderError, match=r"1 frames missing .*: 5"):
        assemble(job, out)
    assert missing_frames(job, m, out) == [5]
    sheet = np.asarray(Image.open(contact_sheet(m, out, tmp_path / "sheet.png", thumb=64)))
    # 4 frames: a 3-column grid of 64 px cells with a title row and a label under each
    assert sheet.shape[1] == 3 * 64 and sheet.shape[0] == 26 + 2 * (64 + 30)
    for i in range(4):
        x0, y0 = (i % 3) * 64, 26 + (i // 3) * 94
        cell = sheet[y0 : y0 + 64, x0 : x0 + 64].astype(int)
        assert cell.std() > 10  # a face, not background
        label = sheet[y0 + 64 : y0 + 94, x0 : x0 + 64].astype(int)
        assert (label > 200).any()  # text
    assert (sheet[26 + 94 :, 64:] == (24, 24, 28)).all(
        axis=-1
    ).mean() > 0.9  # empty cells stay empty
    km = np.asarray(Image.open(key_map(job, tmp_path / "keys.png")).convert("RGB")).astype(int)
    assert km.shape[1] == 720 and km.shape[0] >= 300 * len(job.spec.highlights)
    path_px = (np.abs(km - (255, 59, 107)).sum(-1) < 40).sum()
    keys_px = (km == 255).all(-1).sum()
    assert path_px > 200 and keys_px > 50  # the job's path and the keys are drawn
    # everything rendered: assemble writes both pictures into the output folder
    render_job(job, frames=[5], out_dir=out, engine=engine)
    paths = assemble(job, out)
    assert [p.name for p in paths] == ["contact_sheet.png", "keymap.png"]

"""One frame-pass program per face-mask class (gl/shade.py `split_layers`): a layer the
class's faces do not carry is compiled out of that class's program. Its face mask is 0
there, so it added nothing: the frames must be bit-identical to the one-program pass, in
cube mode and in direct mode, EXR AOVs and PNG alike."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.support.avatars import demo_folder
from tests.support.paths import ROOT
from tsuya.gl.shade import FrameRenderer
from tsuya.rendering.frame import frame_inputs
from tsuya.rendering.gpu import upload
from tsuya.scene import build_scene
from tsuya.sequence import frames as job_frames
from tsuya.spec import parse_spec


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return demo_folder(tmp_path_factory)


def _job(demo, mode: str):
    """The sample avatar turntable (hair band masked to the hair's materials, a pinned
    sparkle masked to each eye) on the demo avatar, 96², 4 frames, AA none, every AOV."""
    d = json.loads((ROOT / "jobs" / "avatar_turntable.json").read_text())
    d["mesh"]["path"] = "avatar_vrm0.vrm"
    for h in d["highlights"]:
        h["texture"] = {"hair_band.png": "hair_band.png", "sparkle.png": "sparkle.png"}[
            h["texture"].split("/")[-1]
        ]
        if isinstance(h.get("keys"), str):
            h["keys"] = json.loads((ROOT / "jobs" / h["keys"]).read_text())
    d.update(
        resolution=[96, 96],
        sequence={"kind": "turntable", "frames": 4, "degrees": 60},
        env={"mode": mode, "face_size": 64} if mode == "cube" else {"mode": mode},
        aa={"mode": "none"},
        outputs={"dir": "out", "exr": {"aovs": ["diffuse", "highlight", "N", "Nb", "Z"]},
                 "png": {"bits": 8}},
    )  # fmt: skip
    return parse_spec(d, demo)


def _frames(engine, job, split: bool):
    saved = FrameRenderer.split_layers
    FrameRenderer.split_layers = split
    try:
        scene = build_scene(job)
        fr = upload(scene, engine)
    finally:
        FrameRenderer.split_layers = saved
    got = []
    try:
        with engine.current():
            n = len(fr.progs)
            for f in job_frames(job.spec):
                out = fr.new_arrays()
                x = frame_inputs(job, scene, f)
                fr.render(x.camera, x.light, x.placements, out)
                got.append(({k: v.copy() for k, v in out.exr.items()}, out.png.copy()))
    finally:
        with engine.current():
            fr.release()
    return got, n


@pytest.mark.parametrize("mode", ["cube", "direct"])
def test_split_programs_give_the_same_frames(engine, demo, mode):
    job = _job(demo, mode)
    split, n_split = _frames(engine, job, True)
    one, n_one = _frames(engine, job, False)
    assert n_one == 1 and n_split >= 3  # the hair's class, each eye's, the rest's
    shown = 0.0
    for k, ((ea, pa), (eb, pb)) in enumerate(zip(split, one)):
        for name in eb:
            np.testing.assert_array_equal(ea[name], eb[name], err_msg=f"frame {k}: {name}")
        np.testing.assert_array_equal(pa, pb, err_msg=f"frame {k}: png")
        shown = max(shown, float(ea["highlight"][..., 3].max()))
    assert shown > 0.5  # the layers show

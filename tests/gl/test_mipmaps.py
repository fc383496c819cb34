"""The cube's mip chain is built only where the lookup minifies the cube
(quality.choose.needs_mipmaps: face larger than the shading resolution). Both choices are
measured against the float64 reference on a sharp, checkered highlight (the hard case
for sampling without mips): the automatic one must have the lower RMSE. (Minified, the
mip chain wins on RMSE, by averaging the aliasing, but not on p99.9: its blur is the
same either way.)"""

from __future__ import annotations

import numpy as np
import pytest

from tsuya.bench import measure, workloads
from tsuya.io.images import write_exr
from tsuya.quality.choose import needs_mipmaps
from tsuya.spec import SpecError, parse_spec


def checker_highlight(h: int = 128, w: int = 256) -> np.ndarray:
    """A hard-edged ellipse, checkered inside (8-texel squares), premultiplied."""
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot((xx + 0.5 - w / 2) / (w / 2), (yy + 0.5 - h / 2) / (h / 2))
    a = (r < 0.9).astype(np.float32)
    a[(xx // 8 + yy // 8) % 2 == 0] *= 0.3
    rgb = np.stack([np.ones_like(a), np.full_like(a, 0.85), np.full_like(a, 0.55)], -1)
    return np.concatenate([rgb * a[..., None], a[..., None]], -1).astype(np.float32)


def test_the_rule():
    assert not needs_mipmaps(256, 256) and not needs_mipmaps(64, 512)
    assert needs_mipmaps(512, 256) and needs_mipmaps(1024, 1023)


def test_the_setting_is_checked(tmp_path):
    spec = workloads.job_spec(
        tmp_path,
        "sphere",
        64,
        {"mode": "cube", "face_size": 64, "mipmaps": "yes"},
        {"mode": "none"},
        1,
        level=2,
    )
    with pytest.raises(SpecError) as e:
        parse_spec(spec, tmp_path)
    assert "env.mipmaps" in str(e.value)


@pytest.mark.parametrize(
    "res, face", [(160, 128), (160, 1024)], ids=["face_below_res", "face_above_res"]
)
def test_auto_mipmaps_pick_the_more_accurate_lookup(engine, tmp_path, res, face):
    spec = workloads.job_spec(
        tmp_path,
        "sphere",
        res,
        {"mode": "cube", "face_size": face},
        {"mode": "none"},
        1,
        level=5,
        footprint=(0.25, 0.25),
    )
    write_exr(tmp_path / "hl.exr", checker_highlight(), list("RGBA"), ["float"] * 4)
    err, used = {}, {}
    for mip in ("auto", True, False):
        spec["env"]["mipmaps"] = mip
        r = measure.run_job(engine, tmp_path, spec)
        used[mip] = r["manifest"]["env"]["mipmaps"]
        err[mip] = measure.errors(tmp_path, r, "sphere", ss=4)
    auto = needs_mipmaps(face, res)
    assert used == {"auto": auto, True: True, False: False}
    assert err["auto"] == err[auto]
    print(
        f"{res}² face {face}: mips RMSE {err[True]['rmse_int']:.5f} p99.9 {err[True]['p999_int']:.4f}, "
        f"none RMSE {err[False]['rmse_int']:.5f} p99.9 {err[False]['p999_int']:.4f}"
    )
    assert err[auto]["rmse_int"] < err[not auto]["rmse_int"]
    if not auto:
        # at about a texel per pixel the mips' blur is most of the error
        assert err[False]["p999_int"] < 0.5 * err[True]["p999_int"]

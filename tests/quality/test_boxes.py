"""quality.boxes: the direct lookup's boxes counted from a frame's lookup AOVs, as
shaders/latlong.glsl's env_eval splits a footprint (what the pilot's cost order weighs)."""

from __future__ import annotations

import numpy as np
import pytest

from tsuya.constants import MAX_ANISO
from tsuya.quality.boxes import direct_boxes, lookup_aovs


def _frame(du: float, dv: float, u0=0.3, v0=0.5, size=8, mask=None) -> dict[str, np.ndarray]:
    """A layer `h`'s lookups stepping du along x and dv along y per pixel."""
    ys, xs = np.mgrid[0:size, 0:size].astype(float)
    m = np.ones((size, size)) if mask is None else mask.astype(float)
    return {
        "h.u": (u0 + xs * du)[..., None],
        "h.v": (v0 + ys * dv)[..., None],
        "h.mask": m[..., None],
    }


RECT = (0.3, 0.5, 0.2, 0.2)  # the highlight over the whole frame's lookups
TEX = (100, 100)  # texels: 500 per unit of u' and of v' inside the footprint


def _boxes(frame, ssaa=1, rect=RECT, bg=None) -> float:
    return direct_boxes(frame, ["h"], [rect], [TEX], [ssaa], [bg])[ssaa]


def test_the_aovs_it_reads_and_every_factor_from_one_pass():
    assert lookup_aovs(["a", "b"]) == ["a.u", "a.v", "a.mask", "b.u", "b.v", "b.mask"]
    all_k = direct_boxes(_frame(0.0012, 0.0004), ["h"], [RECT], [TEX], [1, 2, 4])
    assert all_k == pytest.approx({1: 3.0, 2: 2.0, 4: 1.0})


@pytest.mark.parametrize(("ssaa", "boxes"), [(1, 3.0), (2, 2.0), (4, 1.0)])
def test_a_footprint_splits_by_its_length_in_highlight_texels(ssaa, boxes):
    """0.6 texels a pixel along x, 0.2 along y: ceil(0.6 / k / 0.25) boxes along x."""
    got = _boxes(_frame(0.0012, 0.0004), ssaa)
    assert got == pytest.approx(boxes)


def test_a_long_footprint_takes_at_most_max_aniso_boxes():
    got = _boxes(_frame(0.02, 0.02, u0=0.23, v0=0.43))
    assert got == pytest.approx(MAX_ANISO)


def test_far_from_the_highlight_one_box_and_outside_the_mask_none():
    far = _boxes(_frame(0.0012, 0.0004, u0=0.8))
    assert far == pytest.approx(1.0)
    half = np.zeros((8, 8), bool)
    half[:, :4] = True
    got = _boxes(_frame(0.0012, 0.0004, mask=half))
    assert got == pytest.approx(0.5 * 3.0)  # a frame average: half its pixels look up


def test_a_background_image_splits_every_footprint_by_its_texels():
    """A background of 4096 texels around u' turns 0.0012 of u' a pixel into 4.9 texels:
    20 boxes along x, far from the highlight too, at most MAX_ANISO in all."""
    far = _frame(0.0012, 0.0001, u0=0.8)
    assert _boxes(far, bg=(4096, 2048)) == pytest.approx(16.0)
    assert _boxes(far) == pytest.approx(1.0)


def test_near_a_pole_the_parts_multiply_the_boxes():
    """A lookup a few footprints from the north pole is split into POLE_SPLIT² parts."""
    polar = _boxes(_frame(0.0, 0.002, u0=0.8, v0=0.001))
    assert polar > 4.0
    assert _boxes(_frame(0.0, 0.002, u0=0.8)) == 1.0


def test_the_seam_wraps():
    """Lookups across u' = 0/1 step by the short way round, as GL's closed form does."""
    seam = _frame(0.0012, 0.0004, u0=0.996)
    seam["h.u"] = np.mod(seam["h.u"], 1.0)
    across = _boxes(seam, rect=(0.0, 0.5, 0.2, 0.2))
    assert across == pytest.approx(3.0)

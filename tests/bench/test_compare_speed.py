"""The bench's compare row: tsuya compare (with and without --flip) and idiff timed in
one run on a frame-like 19-channel EXR pair, with the same exit code; the report section
quotes the targets."""

from __future__ import annotations

import shutil

import pytest

from tsuya.bench import compare_speed
from tsuya.io.images import read_pixels_raw


@pytest.mark.skipif(shutil.which("idiff") is None, reason="idiff not installed")
def test_compare_row_quick(tmp_path):
    (row,) = compare_speed.rows(tmp_path, quick=True, log=lambda *a: None)
    assert (row["group"], row["res"], row["frames"], row["peer"]) == ("compare", 256, 2, "idiff")
    assert row["frame_ms"] > 0 and row["idiff_ms"] > 0 and row["oiio_ms"] > 0
    assert row["ratio_idiff"] > 0 and row["same_verdict"] is True
    px, info = read_pixels_raw(tmp_path / "compare" / "pair_a.exr")
    assert px.shape == (256, 256, 19) and len(info["channels"]) == 19
    md = "\n".join(compare_speed.markdown([row]))
    assert "## Image compare" in md and "target 1.2×" in md
    # --flip timed in the same rounds, with the same exit code
    assert row["flip_ms"] > 0 and row["ratio_flip"] > 0 and "--flip" in md and "target 3.0×" in md

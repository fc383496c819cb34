"""bench.oracle: the frames the oracle measures each setting on."""

from __future__ import annotations

from tsuya.bench.oracle import CHECK_FRAMES, check_frames


def test_the_check_frames_spread_and_leave_out_the_pilots_but_the_first():
    assert CHECK_FRAMES == 8
    assert check_frames(24, [0, 8, 16]) == [0, 3, 6, 9, 12, 15, 18, 21]
    assert check_frames(8, [0, 2, 5]) == [0, 1, 3, 4, 6, 7]
    assert check_frames(3, [0, 1, 2]) == [0]
    assert check_frames(1, [0]) == [0]

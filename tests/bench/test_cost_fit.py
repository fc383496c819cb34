"""bench.cost_fit: the pilot's frame-time model fitted to swept settings' frame times,
each scene's fixed cost its own."""

from __future__ import annotations

import dataclasses

import pytest

from tsuya.bench import cost_fit
from tsuya.quality.choose import Candidate, Cost

TRUE = Cost(
    px_ns=11.0, direct_px_ns=100.0, cube_px_ns=9.0, tap_ns=60.0, texel_ns=2.0, rebuild_ms=0.5
)
SCENES = {
    "small": ({"res": [128, 128], "shown": 0.45, "boxes": {"2": 1.4, "4": 0.8}, "redrawn": 1}, 5.0),
    "big": ({"res": [512, 512], "shown": 0.1, "boxes": {"2": 0.3, "4": 0.26}, "redrawn": 2}, 40.0),
    "mid": ({"res": [256, 256], "shown": 0.3, "boxes": {"2": 2.0, "4": 1.1}, "redrawn": 0}, 12.0),
}


def _swept() -> tuple[list[dict], list[dict]]:
    """The verify rows (auto with the pilot's inputs, and sweeps) of scenes timed by TRUE."""
    verify = []
    for name, (p, fixed) in SCENES.items():
        verify.append({"case": name, "setting": "auto", "pilot": p})
        w, h = p["res"]
        for c in [Candidate("direct", None, k) for k in (2, 4)] + [
            Candidate("cube", s, k) for s in (64, 256, 1024) for k in (2, 4)
        ]:
            taps = max(p["boxes"][str(c.ssaa)] - p["shown"], 0.0) if c.mode == "direct" else 0.0
            ms = fixed + TRUE.ms(c, w, h, p["redrawn"], p["redrawn"] > 0, taps, p["shown"])
            verify.append(
                {
                    "case": name,
                    "setting": "sweep",
                    "mode": c.mode,
                    "face_size": c.face_size,
                    "ssaa": c.ssaa,
                    "frame_ms": ms,
                }
            )
    return verify, []


def test_the_fit_recovers_the_coefficients_that_timed_the_rows():
    rows = cost_fit.rows(*_swept())
    assert len(rows) == 3 * 8 and {r["scene"] for r in rows} == set(SCENES)
    fit = cost_fit.fit(rows)
    assert fit is not None and fit["scenes"] == 3 and fit["error"] < 1e-6
    for name, want in dataclasses.asdict(TRUE).items():
        assert fit["cost"][name] == pytest.approx(want, rel=1e-3, abs=1e-3), name
    assert cost_fit.error(rows, TRUE) == pytest.approx(0.0, abs=1e-9)
    off = dataclasses.replace(TRUE, px_ns=1.0, cube_px_ns=50.0)  # samples priced wrong
    assert cost_fit.error(rows, off) > 0.01


def test_rows_without_the_pilots_inputs_are_left_out_and_too_few_fit_nothing():
    verify, _ = _swept()
    no_pilot = [r for r in verify if r["case"] != "mid" or r["setting"] != "auto"]
    assert {r["scene"] for r in cost_fit.rows(no_pilot, [])} == {"small", "big"}
    assert cost_fit.fit(cost_fit.rows(verify, [])[:5]) is None

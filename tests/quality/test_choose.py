"""quality.choose: the candidates a job allows and the cheapest within the tolerance."""

from __future__ import annotations

import dataclasses

import numpy as np

from tests.quality.test_model import COEF, SHARP, SOFT, _layer, _view
from tsuya.quality import choose as C
from tsuya.quality.model import CAP, Candidate, predict

COST = C.Cost(
    px_ns=70.0, direct_px_ns=45.0, cube_px_ns=5.0, tap_ns=12.0, texel_ns=9.0, rebuild_ms=3.0
)


def test_candidates_follow_the_fixed_fields():
    all_ = C.candidates("auto", "auto", "auto", None, 128)
    # aa auto: from the edges' pixel filter (EDGE_SSAA) up
    assert {s.mode for s in all_} == {"cube", "direct"} and {s.ssaa for s in all_} == {2, 4}
    # faces up to the shading resolution only (larger ones would need mips)
    assert all(s.face_size <= 128 * s.ssaa for s in all_ if s.mode == "cube")
    assert max(s.face_size for s in all_ if s.mode == "cube") == 512
    assert all(s.face_size is None for s in all_ if s.mode == "direct")
    fixed = C.candidates("cube", 256, "ssaa", 2, 128)
    assert fixed == [Candidate("cube", 256, 2)]
    assert C.candidates("direct", "auto", "msaa", 4, 128) == [Candidate("direct", None, 1)]
    assert {s.face_size for s in C.candidates("cube", "auto", "none", None, 100)} == {32, 64}
    assert {s.ssaa for s in C.candidates("cube", "auto", "none", None, 100)} == {1}


def test_faces_start_at_a_quarter_of_the_frame():
    assert [C.min_face(n) for n in (64, 128, 200, 256, 384, 512, 1024, 4096)] == [
        32, 32, 64, 64, 128, 128, 256, 1024,
    ]  # fmt: skip
    for n in (256, 512, 1024):
        faces = {s.face_size for s in C.candidates("cube", "auto", "auto", None, n)}
        assert min(faces) == n // 4 and max(faces) == min(4 * n, C.SIZES[-1])
    # a fixed face is taken as given, however small
    assert C.candidates("cube", 32, "none", None, 1024) == [Candidate("cube", 32, 1)]
    # a frame too small for any face keeps the smallest
    assert {s.face_size for s in C.candidates("cube", "auto", "none", None, 16)} == {32}


def test_cost_order():
    ms = lambda *s, moving=True: COST.ms(Candidate(*s), 512, 512, 1, moving)
    assert ms("cube", 64, 1) < ms("cube", 256, 1) < ms("cube", 64, 2)
    assert ms("cube", 128, 1) < ms("direct", None, 1) < ms("direct", None, 2)
    assert ms("cube", 512, 1, moving=False) < ms("cube", 512, 1)  # rebuilt only if it moves


def _choose(layers, tol, options=None):
    opts = options or C.candidates("auto", "auto", "auto", None, 128)
    return C.choose(layers, _view("perspective"), opts, tol, 128, 128, True, COEF, COST)


def test_the_cheapest_within_the_tolerance():
    lay = _layer(SHARP, lookup="reflect")
    view = _view("perspective")
    opts = C.candidates("auto", "auto", "auto", None, 128)
    errs = {s: predict(lay, view, s, COEF).error for s in opts}
    tol = sorted(errs.values())[len(errs) // 3]  # a third of the settings meet it
    s, rec = _choose([lay], tol)
    assert errs[s] <= tol and rec["met"] and rec["predicted_p999"] == round(errs[s], 6)
    cheaper = [o for o in opts if COST.ms(o, 128, 128, 1, True) < COST.ms(s, 128, 128, 1, True)]
    assert all(errs[o] > tol for o in cheaper)
    assert rec["candidates"] == len(opts) and rec["deciding"]["layer"] == "hl"
    assert rec["deciding"]["term"] in ("sampling", "cube", "mip", "border", "floor")
    # nothing within: the direct lookup's most accurate, and it says so
    s, rec = _choose([lay], min(errs.values()) / 2)
    direct = {o: e for o, e in errs.items() if o.mode == "direct"}
    assert not rec["met"] and rec["fallback"] == "direct"
    assert s.mode == "direct" and errs[s] == min(direct.values())
    # a job that fixes the cube: the most accurate cube
    cube = C.candidates("cube", "auto", "auto", None, 128)
    s, rec = _choose([lay], min(errs.values()) / 2, cube)
    assert s.mode == "cube" and rec["fallback"] == "most accurate"
    assert errs[s] == min(errs[o] for o in cube)


def test_a_smooth_texture_gets_only_the_edge_filter_and_the_worst_layer_decides():
    soft = _layer(SOFT, lookup="reflect")
    s, rec = _choose([soft], 0.02)
    assert s.ssaa == C.EDGE_SSAA and rec["met"]
    sharp = _layer(SHARP, lookup="reflect", footprint=(0.3, 0.3))
    sharp = dataclasses.replace(sharp, name="sharp")
    _, rec2 = _choose([soft, sharp], 0.02)
    assert rec2["deciding"]["layer"] == "sharp"
    assert rec2["estimated_ms"] >= rec["estimated_ms"]


def test_a_tolerance_above_the_cap_is_the_cap():
    # the model is a bound only up to CAP: a looser tolerance chooses as CAP does
    lay = _layer(SHARP, lookup="reflect")
    opts = C.candidates("auto", "auto", "auto", None, 128)
    errs = {s: predict(lay, _view("perspective"), s, COEF).error for s in opts}
    assert any(e > CAP for e in errs.values())
    s_cap, _ = _choose([lay], CAP)
    s_big, rec_big = _choose([lay], 0.5)
    assert s_big == s_cap and errs[s_big] <= CAP and rec_big["met"]
    assert rec_big["tolerance"] == 0.5  # the record keeps what the job asked


def test_over_the_cap_the_most_samples_and_the_largest_face():
    """Above CAP a prediction only says it is over: where nothing meets the tolerance and
    the job fixes the cube and no AA, the largest face is taken, not the one the model
    ranks first among predictions it does not bound (issue 18: a hard band got cube 64,
    predicted 44.8/255, where cube 128 measured better)."""
    lay = _layer(SHARP, lookup="reflect", footprint=(0.1, 0.1))
    opts = C.candidates("cube", "auto", "none", None, 128)
    errs = {o: predict(lay, _view("perspective"), o, COEF).error for o in opts}
    assert len(opts) > 1 and min(errs.values()) > CAP
    assert min(errs, key=errs.get).face_size < max(o.face_size for o in opts)  # the trap
    s, rec = _choose([lay], 1.0 / 255, opts)
    assert s.face_size == max(o.face_size for o in opts) and not rec["met"]
    assert rec["fallback"] == "most accurate"


def test_a_tiny_footprint_needs_the_direct_lookup():
    # 0.0035 of a turn: no cube face up to 512 has texels that small
    sparkle = _layer(SHARP, footprint=(0.0035, 0.0035))
    opts = C.candidates("auto", "auto", "none", None, 128)
    s, _ = C.choose([sparkle], _view(), opts, 0.03, 128, 128, True, COEF, COST)
    assert s.mode == "direct"
    cube_best = min(predict(sparkle, _view(), o, COEF).error for o in opts if o.mode == "cube")
    assert predict(sparkle, _view(), s, COEF).error < cube_best
    assert np.isfinite(cube_best)

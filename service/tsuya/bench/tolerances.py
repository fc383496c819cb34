"""The error bounds `tsuya bench --quick` holds the bench's rows to (tests/bench checks
them; the report lists them). Speed is reported, never bounded."""

from __future__ import annotations

# Tolerances on interior pixels (linear RGBA, premultiplied): (RMSE, p99.9), per env mode
# and AA, for the bench scenes at 256² and above; the quick run checks them (test_bench).
# From the measured full run with a margin of about 1.5x (docs/benchmarks.md).
TOLERANCES = {
    ("cube", "none"): (0.006, 0.070),
    ("cube", "msaa"): (0.006, 0.070),
    ("cube", "ssaa"): (0.004, 0.050),
    ("direct", "none"): (0.004, 0.040),
    ("direct", "msaa"): (0.004, 0.040),
    ("direct", "ssaa"): (0.002, 0.020),
}
# the head mesh: its bumpy cap and part boundaries alias at aa none whatever the lookup
# (direct measured p99.9 0.067 at 512², 0.099 at 256²)
TOLERANCES_HEAD = {"none": (0.013, 0.15), "msaa": (0.013, 0.15), "ssaa": (0.008, 0.07)}
# cube faces below 64 add their own discretisation on top: not held to the table above
TOLERANCE_MIN_FACE = 64


def check_tolerances(rows: list[dict]) -> list[str]:
    """Rows whose interior error breaks TOLERANCES (cube faces >= TOLERANCE_MIN_FACE)."""
    bad = []
    for r in rows:
        if "p999_int" not in r or r["group"] in ("fit", "tess"):
            continue
        mode = "cube" if r["env"].removeprefix("auto ").startswith("cube") else "direct"
        if mode == "cube" and (r.get("face_size") or 0) < TOLERANCE_MIN_FACE:
            continue
        aa = r["aa"].removeprefix("auto ").rstrip("0123456789")
        tr, tp = TOLERANCES_HEAD[aa] if r["scene"] == "head" else TOLERANCES[(mode, aa)]
        if r["rmse_int"] > tr or r["p999_int"] > tp or not r.get("finite", True):
            bad.append(
                f"{r['group']} {r['scene']} {r['res']} {r['env']} {r['aa']}: rmse {r['rmse_int']} "
                f"(tol {tr}), p99.9 {r['p999_int']} (tol {tp})"
            )
    return bad

"""The bench's editor row (`tsuya bench`: bench/editor_live.py): Godette dragged at 384²
through the editor's engine. Its speed is the report's to state; here: the row is made
the way it says (the cube redrawn every step, the scene never rebuilt after the first),
the report quotes it, and without Godette the row is left out with the reason."""

from __future__ import annotations

from tests.support.avatars import godette


def test_editor_live_row(tmp_path, monkeypatch):
    from tsuya.bench import editor_live
    from tsuya.bench.run import Bench

    monkeypatch.setenv("TSUYA_GODETTE", str(godette()))
    b = Bench(tmp_path, quick=True, log=lambda *a: None)
    try:
        row = editor_live.measure(b)
        monkeypatch.setenv("TSUYA_GODETTE", str(tmp_path / "absent.vrm"))
        assert editor_live.measure(b) is None
    finally:
        b.close()
    assert b.rows == [row] and (row["group"], row["scene"], row["res"]) == (
        "editor",
        "godette",
        384,
    )
    assert row["triangles"] == 3439 and row["rebuilds"] == 0
    assert row["cube_rebuilds"] >= row["frames"]  # the band moved every step
    assert 0 < row["frame_ms"] <= row["p95_ms"] and row["pick_ms"] > 0
    md = "\n".join(editor_live.markdown(b.rows))
    assert f"**p50 {row['frame_ms']:.1f} ms**" in md and "target p50 ≤ 60 ms" in md
    assert "Not measured: Godette not found." in "\n".join(editor_live.markdown([]))

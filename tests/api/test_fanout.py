"""Progress that scales: 200 SSE streams on a 2000-chunk job that a worker renders, and
GET /v1/jobs stays fast (one change feed per process, not a poll per stream)."""

from __future__ import annotations

from tests.support.load import sse_fanout


def test_200_streams_on_a_2000_chunk_job(tmp_path, assets):
    r = sse_fanout(tmp_path, assets, streams=200, chunks=2000, seconds=10.0)
    print("\nFANOUT", r)
    assert r["open_streams_at_end"] == 200, r
    assert r["events_per_stream_median"] >= 2, r  # they follow the progress
    assert r["frames_rendered_meanwhile"] > 0, r
    # The figure against the 50 ms target is docs/service.md's (measured alone by
    # tests/support/service_report.py). Here: the streams must not make the listing slow.
    # A poll per stream cost 16 ms -> 4.4 s; one change feed costs about nothing, so the
    # listing with 200 streams stays within a small multiple of the idle one, however
    # loaded the machine running the test is.
    idle, busy = r["list_jobs_idle"]["p50_ms"], r["list_jobs_with_streams"]["p50_ms"]
    assert busy <= max(3.0 * idle, idle + 50.0), r

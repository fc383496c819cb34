"""/metrics (Prometheus). Job, chunk and frame figures are read from the job table at
scrape time (workers are other processes, maybe other machines); request and preview
timings are this API process's own."""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

from prometheus_client import CollectorRegistry, Histogram, generate_latest
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    Metric,
    SummaryMetricFamily,
)
from prometheus_client.exposition import CONTENT_TYPE_LATEST

from ..errors import TsuyaError

if TYPE_CHECKING:  # the services hold the metrics: annotations only
    from ..jobs.services import Services


class _TableCollector:
    def __init__(self, state: Services) -> None:
        self.state = state

    def collect(self) -> Iterator[Metric]:
        try:
            yield from self._collect()
        except TsuyaError:  # the job table is down: no table figures this scrape
            return

    def _collect(self) -> Iterator[Metric]:
        st = self.state
        jobs = GaugeMetricFamily("tsuya_jobs", "jobs by state", labels=["state"])
        for s, n in st.store.counts_by_state().items():
            jobs.add_metric([s], n)
        yield jobs
        cc = st.store.chunk_counts()
        chunks = GaugeMetricFamily(
            "tsuya_chunks", "frame chunks (tasks) by state", labels=["state"]
        )
        for s in ("queued", "running", "done", "cancelled"):
            chunks.add_metric([s], cc.get(s, 0))
        yield chunks
        yield GaugeMetricFamily(
            "tsuya_queue_depth", "chunks waiting for a worker", value=cc.get("queued", 0)
        )
        try:
            pending = st.queue.pending_count()
        except Exception:
            pending = float("nan")
        yield GaugeMetricFamily("tsuya_huey_pending", "messages in the Huey queue", value=pending)
        n, secs = st.store.frame_stats()
        summary = SummaryMetricFamily(
            "tsuya_frame_seconds", "render time per frame (chunk time / frames)"
        )
        summary.add_metric([], count_value=n, sum_value=secs)
        yield summary
        yield CounterMetricFamily("tsuya_frames_rendered", "frames of finished chunks", value=n)


class Metrics:
    def __init__(self, state: Services) -> None:
        self.registry = CollectorRegistry()
        self.registry.register(_TableCollector(state))
        self.http = Histogram(
            "tsuya_http_request_seconds",
            "HTTP requests",
            ["method", "route", "status"],
            registry=self.registry,
            buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10),
        )
        self.previews = Histogram(
            "tsuya_preview_seconds",
            "POST /v1/preview latency",
            ["cache"],
            registry=self.registry,
            buckets=(0.002, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5),
        )

    def request(self, method: str, route: str, status: int, seconds: float) -> None:
        self.http.labels(method, route, str(status)).observe(seconds)

    def preview(self, seconds: float, cache: str) -> None:
        self.previews.labels(cache).observe(seconds)

    def render(self) -> tuple[bytes, str]:
        return generate_latest(self.registry), CONTENT_TYPE_LATEST

"""Prometheus metrics, one registry per app (so several apps can live in one process, e.g. tests)."""

from __future__ import annotations

from typing import Callable

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest
from prometheus_client.core import GaugeMetricFamily

_LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120)


class _JobsCollector:
    """Job gauges read from the DB at scrape time (the DB is the truth, whoever runs the jobs)."""

    def __init__(self, counts: Callable[[], dict[str, int]]) -> None:
        self._counts = counts

    def collect(self):
        try:
            counts = self._counts()
        except Exception:  # a broken DB must not break /metrics
            counts = {}
        by_status = GaugeMetricFamily("zeropose_jobs", "Onboarding jobs by status", labels=["status"])
        for status, n in sorted(counts.items()):
            by_status.add_metric([status], n)
        yield by_status
        depth = GaugeMetricFamily("zeropose_job_queue_depth", "Onboarding jobs queued (waiting for a worker)")
        depth.add_metric([], counts.get("queued", 0))
        yield depth


class Metrics:
    """All service metrics."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.http_latency = Histogram(
            "zeropose_http_request_duration_seconds", "HTTP request latency by route",
            ["method", "route", "status"], buckets=_LATENCY_BUCKETS, registry=r,
        )
        self.stage_latency = Histogram(
            "zeropose_pipeline_stage_seconds", "Pipeline stage wall time per estimate request",
            ["stage"], buckets=_LATENCY_BUCKETS, registry=r,
        )
        self.estimate_queue_wait = Histogram(
            "zeropose_estimate_queue_wait_seconds", "Time an estimate waited for a free estimator",
            buckets=_LATENCY_BUCKETS, registry=r,
        )
        self.pool_size = Gauge("zeropose_pool_size", "Warm estimators in the pool", registry=r)
        self.pool_busy = Gauge("zeropose_pool_busy", "Estimators running a request", registry=r)
        self.pool_utilisation = Gauge("zeropose_pool_utilisation", "Busy estimators / pool size (0..1)", registry=r)
        self.pool_waiting = Gauge("zeropose_pool_waiting", "Estimate requests waiting for an estimator", registry=r)
        self.pool_rejected = Counter("zeropose_pool_rejected", "Estimate requests rejected with 503 (queue full)", registry=r)
        self.pool_timeouts = Counter("zeropose_pool_timeouts", "Estimate requests answered 504", registry=r)
        self.jobs_finished = Counter(
            "zeropose_jobs_finished", "Onboarding job runs finished in this process, by outcome", ["outcome"], registry=r
        )
        self.onboarding_seconds = Histogram(
            "zeropose_onboarding_seconds", "Wall time of successful onboarding runs",
            buckets=_LATENCY_BUCKETS + (300, 600, 1800), registry=r,
        )
        self.template_cache_items = Gauge("zeropose_template_cache_items", "Template sets in the memory cache", registry=r)
        self.template_cache_bytes = Gauge("zeropose_template_cache_bytes", "Bytes of template sets in the cache", registry=r)

    def add_job_counts(self, counts: Callable[[], dict[str, int]]) -> None:
        self.registry.register(_JobsCollector(counts))

    def render(self) -> bytes:
        return generate_latest(self.registry)

"""The model pool: backends loaded once (in the lifespan), N warm estimators, bounded concurrency.

``run(fn, timeout)`` hands ``fn`` a free estimator on one of N worker threads. At most
``size + queue_size`` requests are admitted; more -> :class:`PoolFull` (503). A request that
is not done within ``timeout`` (queue wait included) -> :class:`PoolTimeout` (504); a queued
one is dropped, a running one finishes in the background and then frees its estimator.
"""

from __future__ import annotations

import asyncio
import logging
import queue
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, Callable, TypeVar

import numpy as np

from app.metrics import Metrics
from app.settings import Settings

log = logging.getLogger("app.pool")
T = TypeVar("T")


class PoolFull(Exception):
    """Every estimator is busy and the wait queue is full."""


class PoolTimeout(Exception):
    """The request did not finish within the timeout."""


_WEIGHTS = {"dinov2": "dinov2_weights", "fastsam": "fastsam_weights", "sam": "sam_weights"}


def _backend_kwargs(name: str, settings: Settings) -> dict[str, Any]:
    """Constructor arguments of a built-in backend: neural ones get their weights and device.
    (A missing weights path is passed on as None: the backend raises a BackendLoadError naming
    the setting.)"""
    if name not in _WEIGHTS:
        return {}
    kw: dict[str, Any] = {"weights": getattr(settings, _WEIGHTS[name]), "device": settings.device}
    if name == "dinov2":
        kw["arch"] = settings.dinov2_arch
    return kw


def build_visual_backend(settings: Settings):
    from zeropose.visual import create_visual_backend

    return create_visual_backend(settings.visual_backend, **_backend_kwargs(settings.visual_backend, settings))


def build_proposal_backend(settings: Settings):
    from zeropose.discovery import create_proposal_backend

    name = settings.proposal_backend
    return create_proposal_backend(name, **_backend_kwargs(name, settings))


def backend_label(backend: Any) -> dict[str, str]:
    return {"name": str(getattr(backend, "name", type(backend).__name__)), "version": str(getattr(backend, "version", ""))}


class EstimatorPool:
    """N estimators sharing one visual backend (thread-safe ``embed``), one proposal backend each."""

    def __init__(self, estimators: list[Any], visual: Any, queue_size: int, metrics: Metrics | None = None,
                 workers: Any = None) -> None:
        if not estimators:
            raise ValueError("the pool needs at least one estimator")
        self.visual = visual
        self.workers = workers  # the estimators' shared WorkerPool (closed with the pool), or None
        self.size = len(estimators)
        self.queue_size = queue_size
        self.metrics = metrics
        self._idle: queue.SimpleQueue[Any] = queue.SimpleQueue()
        for e in estimators:
            self._idle.put(e)
        self._estimators = list(estimators)
        self._executor = ThreadPoolExecutor(max_workers=self.size, thread_name_prefix="estimator")
        self._lock = threading.Lock()
        self._inflight = 0
        self._busy = 0
        self._closed = False
        self._service_s: float | None = None  # moving average of one run's wall time
        if metrics is not None:
            metrics.pool_size.set(self.size)

    @classmethod
    def build(cls, settings: Settings, metrics: Metrics | None = None, visual: Any = None) -> "EstimatorPool":
        """Load the configured backends and make ``settings.pool_size`` estimators."""
        from zeropose.pipeline import Estimator, PipelineConfig

        t0 = time.perf_counter()
        visual = visual if visual is not None else build_visual_backend(settings)
        workers = None
        if settings.registration_workers > 0:
            from zeropose.pipeline.workers import WorkerPool

            workers = WorkerPool(settings.registration_workers)
            workers.start()
        estimators = [
            Estimator(PipelineConfig(), visual=visual, proposals=build_proposal_backend(settings), workers=workers)
            for _ in range(settings.pool_size)
        ]
        pool = cls(estimators, visual, settings.queue_size, metrics, workers=workers)
        pool.warm_up()
        log.info("estimator pool ready", extra={"pool_size": pool.size, "load_s": round(time.perf_counter() - t0, 3),
                                                **{f"visual_{k}": v for k, v in backend_label(visual).items()}})
        return pool

    def warm_up(self) -> None:
        """One tiny embedding so lazily loaded weights are in memory before the first request,
        and the registration kernels compiled (or loaded from numba's disk cache)."""
        from zeropose.registration import warm_kernels

        log.info("registration kernels ready", extra={"kernels_s": round(warm_kernels(), 3)})
        size = int(getattr(self.visual, "crop_size", 224))
        crops = np.zeros((1, size, size, 3), np.uint8)
        masks = np.ones((1, size, size), bool)
        try:
            self.visual.embed(crops, masks)
        except Exception as exc:  # pragma: no cover - depends on the backend
            log.warning("visual backend warm-up failed: %s", exc)

    @property
    def backends(self) -> dict[str, dict[str, str]]:
        est = self._estimators[0]
        return {
            "visual": backend_label(getattr(est, "visual_backend", self.visual)),
            "proposal": backend_label(getattr(est, "proposal_backend", None)),
        }

    @property
    def busy(self) -> int:
        return self._busy

    @property
    def waiting(self) -> int:
        return max(0, self._inflight - self._busy)

    @property
    def ready(self) -> bool:
        return not self._closed

    def _update_gauges(self) -> None:
        if self.metrics is not None:
            self.metrics.pool_busy.set(self._busy)
            self.metrics.pool_utilisation.set(self._busy / self.size)
            self.metrics.pool_waiting.set(self.waiting)

    def _work(self, fn: Callable[[Any], T], submitted: float) -> tuple[T, float]:
        wait = time.perf_counter() - submitted
        est = self._idle.get()
        with self._lock:
            self._busy += 1
            self._update_gauges()
        t0 = time.perf_counter()
        try:
            return fn(est), wait
        finally:
            self._idle.put(est)
            took = time.perf_counter() - t0
            with self._lock:
                self._busy -= 1
                self._service_s = took if self._service_s is None else 0.7 * self._service_s + 0.3 * took
                self._update_gauges()

    def _done(self, _fut: Future) -> None:
        with self._lock:
            self._inflight -= 1
            self._update_gauges()

    def submit(self, fn: Callable[[Any], T], timeout: float | None = None) -> Future:
        """Admit ``fn`` or raise PoolFull; the future resolves to ``(result, queue_wait_s)``.
        With ``timeout``, a request that would have to wait and could not finish in time by the
        average run time is refused now (a fast 503) instead of timing out later (504)."""
        with self._lock:
            if self._closed:
                raise PoolFull("the pool is shutting down")
            if self._inflight >= self.size + self.queue_size:
                if self.metrics is not None:
                    self.metrics.pool_rejected.inc()
                raise PoolFull(f"all {self.size} estimators busy and {self.queue_size} requests waiting")
            rounds = self._inflight // self.size  # runs each estimator must finish before this one starts
            if timeout is not None and rounds and self._service_s and (rounds + 1) * self._service_s > timeout:
                if self.metrics is not None:
                    self.metrics.pool_rejected.inc()
                raise PoolFull(f"{self._inflight} requests ahead at ~{self._service_s:.1f} s each would not finish "
                               f"within the {timeout:g} s timeout")
            self._inflight += 1
            self._update_gauges()
        fut = self._executor.submit(self._work, fn, time.perf_counter())
        fut.add_done_callback(self._done)
        return fut

    async def run(self, fn: Callable[[Any], T], timeout: float) -> tuple[T, float]:
        fut = self.submit(fn, timeout)
        try:
            result, wait = await asyncio.wait_for(asyncio.wrap_future(fut), timeout)
        except (asyncio.TimeoutError, TimeoutError):
            fut.cancel()  # drops it if still queued; a running one finishes on its own
            if self.metrics is not None:
                self.metrics.pool_timeouts.inc()
            raise PoolTimeout(f"no result within {timeout:g} s") from None
        if self.metrics is not None:
            self.metrics.estimate_queue_wait.observe(wait)
        return result, wait

    def close(self) -> None:
        with self._lock:
            self._closed = True
        self._executor.shutdown(wait=True, cancel_futures=True)
        if self.workers is not None:
            self.workers.close()

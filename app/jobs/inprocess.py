"""The in-process JobRunner: a bounded thread pool in the API process, with a sweeper that
picks up queued jobs (after a restart, or inserted by another process) and orphaned ones."""

from __future__ import annotations

import logging
import threading
from concurrent.futures import ThreadPoolExecutor

from app.db.models import JobStatus
from app.jobs.base import JobRunner
from app.jobs.deps import JobDeps
from app.jobs.work import JobOutcome, recover_orphaned_jobs, run_onboarding_job
from app.repositories.jobs import JobRepository

log = logging.getLogger("app.jobs")


class InProcessJobRunner(JobRunner):
    """Runs jobs on ``workers`` threads (0: runs nothing; jobs wait for another runner)."""

    def __init__(self, deps: JobDeps, workers: int) -> None:
        self.deps = deps
        self._workers = workers
        self._executor: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()
        self._pending: set[str] = set()  # submitted to the executor, not finished
        self._running: set[str] = set()
        self._cancel: set[str] = set()
        self._stopping = threading.Event()
        self._sweeper: threading.Thread | None = None
        self._timers: list[threading.Timer] = []

    @property
    def workers(self) -> int:
        return self._workers

    def start(self) -> None:
        if self._workers <= 0 or self._executor is not None:
            return
        self._stopping.clear()
        self._executor = ThreadPoolExecutor(max_workers=self._workers, thread_name_prefix="onboard")
        self.sweep()
        self._sweeper = threading.Thread(target=self._sweep_loop, name="job-sweeper", daemon=True)
        self._sweeper.start()
        log.info("in-process job runner started", extra={"workers": self._workers})

    def stop(self) -> None:
        if self._executor is None:
            return
        self._stopping.set()  # running jobs see "shutdown" and re-queue themselves
        for t in self._timers:
            t.cancel()
        self._executor.shutdown(wait=True, cancel_futures=True)
        if self._sweeper is not None:
            self._sweeper.join(timeout=5)
        self._executor = None
        with self._lock:
            self._pending.clear()
        log.info("in-process job runner stopped")

    def submit(self, job_id: str) -> None:
        with self._lock:
            if self._executor is None or self._stopping.is_set() or job_id in self._pending:
                return
            self._pending.add(job_id)
            self._cancel.discard(job_id)
            try:
                self._executor.submit(self._run, job_id)
            except RuntimeError:  # shut down meanwhile
                self._pending.discard(job_id)

    def cancel(self, job_id: str) -> None:
        with self._lock:
            if job_id in self._pending:
                self._cancel.add(job_id)

    # -- internals --------------------------------------------------------------------------
    def _local_cancel(self, job_id: str) -> str | None:
        if job_id in self._cancel:
            return "cancel"
        if self._stopping.is_set():
            return "shutdown"
        return None

    def _run(self, job_id: str) -> None:
        with self._lock:
            self._running.add(job_id)
        outcome = JobOutcome.SKIPPED
        try:
            outcome = run_onboarding_job(job_id, self.deps, local_cancel=lambda: self._local_cancel(job_id))
        except Exception:  # the work function records failures itself; this is a bug guard
            log.exception("job runner: unexpected error", extra={"job_id": job_id})
        finally:
            with self._lock:
                self._running.discard(job_id)
                self._pending.discard(job_id)
                self._cancel.discard(job_id)
        if self.deps.metrics is not None:
            self.deps.metrics.jobs_finished.labels(outcome.value).inc()
        if outcome is JobOutcome.RETRY and not self._stopping.is_set():
            self._retry_later(job_id)

    def _retry_later(self, job_id: str) -> None:
        with self.deps.sessions() as s:
            job = JobRepository(s).get(job_id)
            attempts = job.attempts if job is not None else 1
        delay = self.deps.settings.job_retry_backoff_s * attempts
        t = threading.Timer(delay, self.submit, args=(job_id,))
        t.daemon = True
        self._timers = [x for x in self._timers if x.is_alive()] + [t]
        t.start()

    def sweep(self) -> None:
        """Re-queue orphaned running jobs, then submit every queued job not already submitted."""
        try:
            with self._lock:
                mine = set(self._running)
            recover_orphaned_jobs(self.deps, exclude=mine)
            with self.deps.sessions() as s:
                queued = JobRepository(s).ids_with_status(JobStatus.QUEUED)
            for jid in queued:
                self.submit(jid)
        except Exception:
            log.exception("job sweep failed")

    def _sweep_loop(self) -> None:
        while not self._stopping.wait(self.deps.settings.job_sweep_interval_s):
            self.sweep()

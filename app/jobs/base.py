"""The JobRunner interface. Jobs live in the DB; a runner only decides where and when they run.

Implementations: :class:`app.jobs.inprocess.InProcessJobRunner` (bounded thread pool in the
API process) and :class:`app.jobs.celery_runner.CeleryJobRunner` (sends a task that calls
:func:`app.jobs.work.run_onboarding_job` on a Celery worker, :mod:`app.jobs.celery_app`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod


class JobRunner(ABC):
    @abstractmethod
    def start(self) -> None:
        """Begin running jobs; picks up queued and orphaned jobs found in the DB."""

    @abstractmethod
    def stop(self) -> None:
        """Stop; running jobs are interrupted and put back in the queue (no attempt used)."""

    @abstractmethod
    def submit(self, job_id: str) -> None:
        """Run the (already committed, status queued) job soon."""

    @abstractmethod
    def cancel(self, job_id: str) -> None:
        """Ask a running job to stop soon (the DB flag ``cancel_requested`` is set by the caller)."""

    @property
    def workers(self) -> int:
        return 0

"""Onboarding jobs: read, cancel, retry."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from app.db.models import Job, JobStatus, ObjectStatus, utcnow
from app.problems import ProblemError
from app.repositories.jobs import JobRepository

if TYPE_CHECKING:
    from app.services.container import Services

log = logging.getLogger("app.jobs")


class JobService:
    def __init__(self, services: "Services") -> None:
        self.c = services

    def get(self, job_id: str) -> Job:
        with self.c.sessions() as s:
            job = JobRepository(s).get(job_id)
            if job is None:
                raise ProblemError(404, "job_not_found", f"no job {job_id!r}", field="job_id")
            return job

    def list(self, **filters: Any) -> tuple[list[Job], int]:
        with self.c.sessions() as s:
            return JobRepository(s).list(**filters)

    def counts(self) -> dict[str, int]:
        with self.c.sessions() as s:
            return JobRepository(s).counts_by_status()

    def cancel(self, job_id: str) -> Job:
        """queued -> cancelled now; running -> cancel requested (the worker stops at its next check)."""
        now = utcnow()
        with self.c.sessions.begin() as s:
            job = JobRepository(s).get(job_id)
            if job is None:
                raise ProblemError(404, "job_not_found", f"no job {job_id!r}", field="job_id")
            if job.status == JobStatus.QUEUED:
                job.status, job.finished_at = JobStatus.CANCELLED, now
                job.error_code, job.error_message = "cancelled", "cancelled on request before it ran"
                job.object.status = ObjectStatus.CANCELLED
                job.object.updated_at = now
            elif job.status == JobStatus.RUNNING:
                job.cancel_requested = True
            else:
                raise ProblemError(409, "job_not_cancellable", f"job {job_id} is {job.status}; only queued or running "
                                   "jobs can be cancelled")
            job.updated_at = now
            running = job.status == JobStatus.RUNNING
        if running:
            self.c.runner.cancel(job_id)
        log.info("job cancel requested", extra={"job_id": job_id})
        return self.get(job_id)

    def retry(self, job_id: str) -> Job:
        """failed / cancelled -> queued again with fresh attempts."""
        now = utcnow()
        with self.c.sessions.begin() as s:
            job = JobRepository(s).get(job_id)
            if job is None:
                raise ProblemError(404, "job_not_found", f"no job {job_id!r}", field="job_id")
            if job.status not in (JobStatus.FAILED, JobStatus.CANCELLED):
                raise ProblemError(409, "job_not_retryable", f"job {job_id} is {job.status}; only failed or cancelled "
                                   "jobs can be retried")
            latest = JobRepository(s).latest_for_object(job.object_id)
            if latest is not None and latest.id != job.id:
                raise ProblemError(409, "job_superseded", f"job {job_id} is not the latest job of object "
                                   f"{job.object_id}; retry {latest.id}")
            job.status = JobStatus.QUEUED
            job.attempts, job.cancel_requested, job.progress_done = 0, False, 0
            job.error_code = job.error_message = None
            job.started_at = job.finished_at = job.heartbeat_at = None
            job.timings = {}
            job.updated_at = now  # queued again from now
            job.object.status, job.object.updated_at = ObjectStatus.PENDING, now
        self.c.runner.submit(job_id)
        log.info("job retried", extra={"job_id": job_id})
        return self.get(job_id)

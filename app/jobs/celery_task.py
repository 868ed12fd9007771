"""What one delivery of the Celery task ``onboard_object(job_id)`` does, without Celery.

Idempotent by job id: the DB row decides. A delivery of a finished, cancelled or deleted job
does nothing; a delivery of a job running on a live worker does nothing (the sweepers watch its
lease); a delivery of a job whose worker died (a dead local process, or no heartbeat for
``job_lease_s``) takes it back first. Only the caller whose atomic queued -> running claim wins
does the work (:func:`app.jobs.work.run_onboarding_job`), so duplicates are harmless.

A failed attempt (``RETRY``: the job is queued again, attempts left) is sent again after an
exponential backoff; after ``job_max_attempts`` the work function marks it failed with the
reason. Errors reaching the database or the blob store before a claim are retried the same way.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from sqlalchemy import exc as sa_exc
from sqlalchemy import select

from app.db.locks import db_mutex
from app.db.models import Job, JobStatus
from app.jobs.deps import JobDeps
from app.jobs.work import JobOutcome, LocalCancel, recover_orphaned_jobs, run_onboarding_job
from app.settings import Settings

log = logging.getLogger("app.jobs")

TASK_NAME = "zeropose.onboard_object"
MAX_BACKOFF_S = 600.0
RECOVERY_MUTEX = "recover-orphaned-jobs"


class WorkerNotReady(RuntimeError):
    """The worker cannot run jobs yet (e.g. the database is not migrated to head)."""


# Worth another delivery later: the DB or the shared volume was unreachable for a moment.
TRANSIENT_ERRORS: tuple[type[BaseException], ...] = (
    sa_exc.OperationalError, sa_exc.InterfaceError, sa_exc.TimeoutError, OSError, WorkerNotReady,
)


def backoff_s(settings: Settings, attempt: int) -> float:
    """Delay before attempt ``attempt + 1``: ``job_retry_backoff_s * 2**(attempt-1)``, capped."""
    return float(min(MAX_BACKOFF_S, settings.job_retry_backoff_s * 2 ** max(0, attempt - 1)))


def infra_retry_limit(settings: Settings) -> int:
    """How many times a delivery that failed on a transient error is retried (then it fails;
    the job, still queued, is sent again by a sweeper after ``job_redispatch_s``)."""
    return 2 * settings.job_max_attempts


@dataclass(frozen=True)
class Delivery:
    """The result of one delivery.

    ``outcome``: a :class:`JobOutcome` value, or ``"gone"`` (no such job).
    ``retry_in_s``: send the task for this job again after this delay (it is queued again).
    ``resend``: other jobs this delivery took back from dead workers; they need a message.
    """

    outcome: str
    retry_in_s: float | None = None
    resend: tuple[str, ...] = ()


def _job_status(deps: JobDeps, job_id: str) -> tuple[str, int] | None:
    with deps.sessions() as s:
        row = s.execute(select(Job.status, Job.attempts).where(Job.id == job_id)).first()
    return None if row is None else (str(row[0]), int(row[1]))


def recover_orphans(deps: JobDeps) -> list[str]:
    """:func:`recover_orphaned_jobs` under a database-wide mutex (several replicas and workers
    sweep; the recovery reads then writes). Returns the ids re-queued."""
    with db_mutex(deps.sessions, RECOVERY_MUTEX):
        return recover_orphaned_jobs(deps)


def handle_delivery(job_id: str, deps: JobDeps, *, local_cancel: LocalCancel | None = None) -> Delivery:
    """Run the job if this delivery may (see the module doc); never raises for job errors
    (they are recorded on the job), only for transient infrastructure errors."""
    state = _job_status(deps, job_id)
    if state is None:
        return Delivery("gone")
    status, _ = state
    if status in JobStatus.FINAL:
        return Delivery(JobOutcome.SKIPPED.value)
    resend: tuple[str, ...] = ()
    if status == JobStatus.RUNNING:
        requeued = recover_orphans(deps)
        if job_id not in requeued:  # alive elsewhere (or failed: attempts used up)
            return Delivery(JobOutcome.SKIPPED.value, resend=tuple(requeued))
        resend = tuple(j for j in requeued if j != job_id)
        log.warning("took back a job whose worker died", extra={"job_id": job_id})
    outcome = run_onboarding_job(job_id, deps, local_cancel=local_cancel)
    if outcome is JobOutcome.RETRY:
        after = _job_status(deps, job_id)
        attempts = after[1] if after is not None else 1
        return Delivery(outcome.value, retry_in_s=backoff_s(deps.settings, attempts), resend=resend)
    if outcome is JobOutcome.REQUEUED:  # this worker is shutting down: let another one have it now
        return Delivery(outcome.value, retry_in_s=0.0, resend=resend)
    return Delivery(outcome.value, resend=resend)

"""The Celery JobRunner of an API replica (``job_runner = "celery"``): jobs run on Celery
workers (``celery -A app.jobs.celery_app worker``), never in the API process.

``submit`` sends the task ``onboard_object(job_id)``. A sweeper thread in every replica (the DB
decides which replica acts, so any number can run) re-queues jobs whose worker died, and sends
a message for every queued job that has none: its submitter could not reach Redis, a worker
died holding it, or it was queued by the startup repair or a retry of another replica.
"""

from __future__ import annotations

import datetime as dt
import logging
import threading
from typing import Any

from app.db.models import utcnow
from app.jobs.base import JobRunner
from app.jobs.celery_task import TASK_NAME, recover_orphans
from app.jobs.deps import JobDeps
from app.jobs.dispatch import clear_dispatched, mark_dispatched, needing_dispatch
from app.settings import Settings

log = logging.getLogger("app.jobs")


def send_job(celery: Any, deps: JobDeps, job_id: str, *, countdown: float = 0.0,
             unless_since: dt.datetime | None = None) -> bool:
    """Record and send a task message for the queued job; False when it is not queued, another
    sender won (``unless_since``), or the broker is unreachable (the mark is undone)."""
    due = utcnow() + dt.timedelta(seconds=max(0.0, countdown))
    if not mark_dispatched(deps.sessions, job_id, due, unless_since=unless_since):
        return False
    try:
        celery.send_task(TASK_NAME, args=[job_id], queue=deps.settings.celery_queue,
                         countdown=countdown if countdown > 0 else None)
    except Exception as exc:  # the broker is down: the sweeper sends it later
        log.warning("could not send onboarding task: %s", exc, extra={"job_id": job_id})
        clear_dispatched(deps.sessions, job_id, due)
        return False
    return True


class CeleryJobRunner(JobRunner):
    """Sends jobs to Celery workers; sweeps for orphaned and undispatched jobs."""

    def __init__(self, deps: JobDeps, celery: Any) -> None:
        self.deps = deps
        self.celery = celery
        self._stop = threading.Event()
        self._sweeper: threading.Thread | None = None

    @classmethod
    def from_settings(cls, settings: Settings, deps: JobDeps) -> "CeleryJobRunner":
        from app.jobs.celery_app import make_celery

        return cls(deps, make_celery(settings))

    def start(self) -> None:
        if self._sweeper is not None:
            return
        self._stop.clear()
        self.sweep()
        self._sweeper = threading.Thread(target=self._loop, name="celery-job-sweeper", daemon=True)
        self._sweeper.start()
        log.info("celery job runner started", extra={"queue": self.deps.settings.celery_queue})

    def stop(self) -> None:
        self._stop.set()
        if self._sweeper is not None:
            self._sweeper.join(timeout=10)
            self._sweeper = None
        try:
            self.celery.close()
        except Exception:
            pass

    def submit(self, job_id: str) -> None:
        send_job(self.celery, self.deps, job_id)

    def cancel(self, job_id: str) -> None:
        """Nothing to do here: the worker polls the job row (``cancel_requested``, or the row
        deleted with its object) about once a second and stops."""

    def sweep(self) -> None:
        """Take back jobs of dead workers, then send a message for each queued job without a
        recent one. Errors are logged (the next sweep tries again)."""
        s = self.deps.settings
        try:
            for jid in recover_orphans(self.deps):
                send_job(self.celery, self.deps, jid)
            now = utcnow()
            sent_before = now - dt.timedelta(seconds=s.job_redispatch_s)
            queued_before = now - dt.timedelta(seconds=s.job_sweep_interval_s)
            for jid in needing_dispatch(self.deps.sessions, sent_before=sent_before, queued_before=queued_before):
                if send_job(self.celery, self.deps, jid, unless_since=sent_before):
                    log.info("queued job (re)sent to the workers", extra={"job_id": jid})
        except Exception:
            log.exception("celery job sweep failed")

    def _loop(self) -> None:
        while not self._stop.wait(self.deps.settings.job_sweep_interval_s):
            self.sweep()

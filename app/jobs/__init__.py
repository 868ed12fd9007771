"""Background onboarding: the JobRunner interface, the job's work function, the in-process and
Celery runners (the Celery modules import Celery lazily: the ``scale`` extra)."""

from app.jobs.base import JobRunner
from app.jobs.deps import JobDeps
from app.jobs.work import JobOutcome, recover_orphaned_jobs, run_onboarding_job

__all__ = ["JobDeps", "JobOutcome", "JobRunner", "recover_orphaned_jobs", "run_onboarding_job"]

"""Jobs table access, including the atomic claim used by every runner."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from app.db.models import Job, JobStatus


class JobRepository:
    def __init__(self, session: Session) -> None:
        self.s = session

    def get(self, job_id: str) -> Job | None:
        return self.s.get(Job, job_id)

    def add(self, job: Job) -> None:
        self.s.add(job)

    def latest_for_object(self, object_id: str) -> Job | None:
        q = select(Job).where(Job.object_id == object_id).order_by(Job.created_at.desc(), Job.id.desc()).limit(1)
        return self.s.scalar(q)

    def list(
        self, *, status: str | None = None, object_id: str | None = None, limit: int = 50, offset: int = 0
    ) -> tuple[list[Job], int]:
        q = select(Job)
        if status is not None:
            q = q.where(Job.status == status)
        if object_id is not None:
            q = q.where(Job.object_id == object_id)
        total = self.s.scalar(select(func.count()).select_from(q.subquery())) or 0
        rows = self.s.scalars(q.order_by(Job.created_at.desc(), Job.id).limit(limit).offset(offset))
        return list(rows), int(total)

    def ids_with_status(self, status: str) -> list[str]:
        return list(self.s.scalars(select(Job.id).where(Job.status == status).order_by(Job.created_at)))

    def stale_running(self, older_than: dt.datetime) -> list[Job]:
        q = select(Job).where(Job.status == JobStatus.RUNNING)
        return [j for j in self.s.scalars(q) if (j.heartbeat_at or j.started_at or j.created_at) < older_than]

    def claim(self, job_id: str, worker: str, now: dt.datetime) -> bool:
        """queued -> running and attempts += 1, atomically; False if someone else has it (or it is gone)."""
        res = self.s.execute(
            update(Job)
            .where(Job.id == job_id, Job.status == JobStatus.QUEUED)
            .values(
                status=JobStatus.RUNNING, attempts=Job.attempts + 1, started_at=now, heartbeat_at=now,
                updated_at=now, worker=worker, progress_done=0,
            )
            .execution_options(synchronize_session=False)
        )
        return res.rowcount == 1

    def heartbeat(self, job_id: str, now: dt.datetime, done: int | None = None, total: int | None = None) -> bool:
        """Touch a running job (and its progress); False when it is no longer running."""
        values: dict = {"heartbeat_at": now, "updated_at": now}
        if done is not None:
            values["progress_done"] = done
        if total is not None:
            values["progress_total"] = total
        res = self.s.execute(
            update(Job).where(Job.id == job_id, Job.status == JobStatus.RUNNING).values(**values)
            .execution_options(synchronize_session=False)
        )
        return res.rowcount == 1

    def still_ours(self, job_id: str, worker: str) -> bool:
        """The job exists, is running on ``worker`` and nobody asked to cancel it."""
        row = self.s.execute(select(Job.status, Job.worker, Job.cancel_requested).where(Job.id == job_id)).first()
        return row is not None and row[0] == JobStatus.RUNNING and row[1] == worker and not row[2]

    def counts_by_status(self) -> dict[str, int]:
        counts = {s: 0 for s in JobStatus.ALL}
        for status, n in self.s.execute(select(Job.status, func.count()).group_by(Job.status)):
            counts[status] = int(n)
        return counts

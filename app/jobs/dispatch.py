"""Which queued jobs need a (new) task message: the ``jobs.dispatched_at`` bookkeeping of the
Celery runner. Every update is one conditional UPDATE, so when several API replicas sweep at
once exactly one of them sends the message for a given job."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Job, JobStatus


def mark_dispatched(
    sessions: sessionmaker[Session], job_id: str, due: dt.datetime, *, unless_since: dt.datetime | None = None
) -> bool:
    """Record that a message for the queued job ``job_id`` is sent now (or due at ``due``).

    With ``unless_since``, only when no message was recorded at or after it (the sweeper's
    "nobody sent one recently"). False: not queued (gone, claimed, finished) or lost the race.
    """
    cond = [Job.id == job_id, Job.status == JobStatus.QUEUED]
    if unless_since is not None:
        cond.append(or_(Job.dispatched_at.is_(None), Job.dispatched_at < unless_since))
    with sessions.begin() as s:
        res = s.execute(update(Job).where(*cond).values(dispatched_at=due).execution_options(synchronize_session=False))
        return res.rowcount == 1


def clear_dispatched(sessions: sessionmaker[Session], job_id: str, due: dt.datetime) -> None:
    """Undo :func:`mark_dispatched` after the send failed, so the next sweep tries again."""
    with sessions.begin() as s:
        s.execute(update(Job).where(Job.id == job_id, Job.dispatched_at == due).values(dispatched_at=None)
                  .execution_options(synchronize_session=False))


def needing_dispatch(
    sessions: sessionmaker[Session], *, sent_before: dt.datetime, queued_before: dt.datetime, limit: int = 500
) -> list[str]:
    """Queued jobs with no message recorded since ``sent_before``, oldest first. A job never
    dispatched counts only once queued before ``queued_before`` (its submitter is probably
    sending right now)."""
    q = (
        select(Job.id)
        .where(Job.status == JobStatus.QUEUED)
        .where(or_(Job.dispatched_at < sent_before, Job.dispatched_at.is_(None) & (Job.updated_at < queued_before)))
        .order_by(Job.created_at, Job.id)
        .limit(limit)
    )
    with sessions() as s:
        return list(s.scalars(q))

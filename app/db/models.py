"""ORM models (SQLAlchemy 2, typed ``Mapped``). The schema itself is owned by Alembic migrations."""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import JSON, Boolean, DateTime, Float, ForeignKey, Integer, String, Text, TypeDecorator
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.timezone.utc)


class UTCDateTime(TypeDecorator[dt.datetime]):
    """Timezone-aware UTC datetimes, stored naive-UTC (SQLite has no time zones)."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime; use timezone-aware UTC")
        return value.astimezone(dt.timezone.utc).replace(tzinfo=None)

    def process_result_value(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        return None if value is None else value.replace(tzinfo=dt.timezone.utc)


class Base(DeclarativeBase):
    pass


class ObjectStatus:
    PENDING = "pending"  # onboarding job queued
    ONBOARDING = "onboarding"  # job running
    READY = "ready"  # templates stored and loadable
    FAILED = "failed"
    CANCELLED = "cancelled"
    ALL = (PENDING, ONBOARDING, READY, FAILED, CANCELLED)


class JobStatus:
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"
    ALL = (QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELLED)
    FINAL = (SUCCEEDED, FAILED, CANCELLED)


class CadObject(Base):
    """An uploaded CAD model and its onboarding outcome."""

    __tablename__ = "objects"

    id: Mapped[str] = mapped_column(String(40), primary_key=True)
    name: Mapped[str | None] = mapped_column(String(200), index=True)
    external_id: Mapped[str | None] = mapped_column(String(200), index=True)
    status: Mapped[str] = mapped_column(String(16), index=True)
    idempotency_key: Mapped[str] = mapped_column(String(64), unique=True)
    file_name: Mapped[str | None] = mapped_column(String(255))
    file_type: Mapped[str | None] = mapped_column(String(16))
    file_sha256: Mapped[str] = mapped_column(String(64), index=True)
    file_size: Mapped[int] = mapped_column(Integer)
    options: Mapped[dict[str, Any]] = mapped_column(JSON)
    units_requested: Mapped[str] = mapped_column(String(8))
    units: Mapped[str | None] = mapped_column(String(8))
    units_inferred: Mapped[bool] = mapped_column(Boolean, default=False)
    units_reason: Mapped[str | None] = mapped_column(Text)
    num_faces: Mapped[int | None] = mapped_column(Integer)
    has_color: Mapped[bool | None] = mapped_column(Boolean)  # colours or a texture; None: not recorded
    content_hash: Mapped[str | None] = mapped_column(String(64))
    diameter_mm: Mapped[float | None] = mapped_column(Float)
    models_info: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    source_blob: Mapped[str] = mapped_column(String(100))
    templates_blob: Mapped[str | None] = mapped_column(String(100))
    num_templates: Mapped[int | None] = mapped_column(Integer)
    visual_backend: Mapped[str | None] = mapped_column(String(64))
    visual_version: Mapped[str | None] = mapped_column(String(64))
    version: Mapped[int] = mapped_column(Integer, default=1)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    ready_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)

    jobs: Mapped[list["Job"]] = relationship(
        back_populates="object", cascade="all, delete-orphan", passive_deletes=True, order_by="Job.created_at"
    )


class Job(Base):
    """One onboarding job of an object (a retry reuses the job; attempts count runs)."""

    __tablename__ = "jobs"

    id: Mapped[str] = mapped_column(String(40), primary_key=True)
    object_id: Mapped[str] = mapped_column(ForeignKey("objects.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(16), default="onboard")
    status: Mapped[str] = mapped_column(String(16), index=True)
    progress_done: Mapped[int] = mapped_column(Integer, default=0)
    progress_total: Mapped[int] = mapped_column(Integer, default=0)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    error_code: Mapped[str | None] = mapped_column(String(64))
    error_message: Mapped[str | None] = mapped_column(Text)
    timings: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    worker: Mapped[str | None] = mapped_column(String(100))
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    finished_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    heartbeat_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    # celery runner: when the latest task message for this (queued) job was sent, or is due for a
    # delayed retry; the sweepers send another only when it is older than job_redispatch_s.
    dispatched_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)

    object: Mapped[CadObject] = relationship(back_populates="jobs")


class ApiKey(Base):
    """An API key: only a salted HMAC-SHA256 of its secret is stored; ``id`` is the public prefix."""

    __tablename__ = "api_keys"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    roles: Mapped[str] = mapped_column(String(200))  # comma separated
    salt: Mapped[str] = mapped_column(String(64))
    secret_hash: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    revoked_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    last_used_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)

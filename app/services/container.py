"""The service container: everything a request needs, built from settings; started in the lifespan."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import Engine, text
from sqlalchemy.orm import Session, sessionmaker

from app.blobs import BlobStore, LocalBlobStore
from app.db.engine import make_engine, make_sessionmaker
from app.db.migrate import check_at_head
from app.jobs.base import JobRunner
from app.jobs.deps import JobDeps, Lazy
from app.metrics import Metrics
from app.services.auth import AuthService
from app.services.cache import TemplateCache
from app.services.images import configure_pil
from app.services.repair import RepairReport, repair_storage
from app.settings import Settings

log = logging.getLogger("app")


def make_runner(settings: Settings, deps: JobDeps) -> JobRunner:
    if settings.job_runner == "inprocess":
        from app.jobs.inprocess import InProcessJobRunner

        return InProcessJobRunner(deps, settings.job_workers)
    if settings.job_runner == "celery":  # jobs run on Celery workers; this process only sends and sweeps
        from app.jobs.celery_runner import CeleryJobRunner

        return CeleryJobRunner.from_settings(settings, deps)
    raise ValueError(f"unknown job_runner {settings.job_runner!r}; use 'inprocess' or 'celery'")


@dataclass
class Services:
    settings: Settings
    engine: Engine
    sessions: sessionmaker[Session]
    blobs: BlobStore
    metrics: Metrics
    cache: TemplateCache
    auth: AuthService
    job_deps: JobDeps
    runner: JobRunner
    pool: Any = None  # EstimatorPool, loaded by start()
    repair: RepairReport | None = None
    started: bool = False
    objects: Any = field(init=False)
    jobs: Any = field(init=False)
    estimation: Any = field(init=False)

    def __post_init__(self) -> None:
        from app.services.estimation import EstimationService
        from app.services.jobs import JobService
        from app.services.objects import ObjectService

        self.objects = ObjectService(self)
        self.jobs = JobService(self)
        self.estimation = EstimationService(self)

    @classmethod
    def build(cls, settings: Settings) -> "Services":
        """Cheap: no DB connection, no model loading (that is :meth:`start`)."""
        metrics = Metrics()
        engine = make_engine(settings.resolved_database_url)
        sessions = make_sessionmaker(engine)
        blobs = LocalBlobStore(settings.resolved_blob_dir)

        def cache_changed(n: int, nbytes: int) -> None:
            metrics.template_cache_items.set(n)
            metrics.template_cache_bytes.set(nbytes)

        cache = TemplateCache(settings.template_cache_size, int(settings.template_cache_mb * 1024 * 1024), cache_changed)
        holder: dict[str, Any] = {}

        def visual() -> Any:  # the pool's visual backend when there is one, else our own
            pool = holder.get("services").pool if holder.get("services") else None
            if pool is not None:
                return pool.visual
            from app.services.pool import build_visual_backend

            return build_visual_backend(settings)

        deps = JobDeps(settings, sessions, blobs, visual=Lazy(visual), on_object_changed=cache.invalidate, metrics=metrics)
        svc = cls(settings, engine, sessions, blobs, metrics, cache, AuthService(sessions), deps, make_runner(settings, deps))
        holder["services"] = svc
        metrics.add_job_counts(svc._job_counts)
        return svc

    def _job_counts(self) -> dict[str, int]:
        return self.jobs.counts()

    def start(self) -> None:
        """Lifespan start: check the schema, repair storage, load the pool, start the job runner."""
        from app.services.pool import EstimatorPool

        configure_pil(self.settings.max_image_pixels)
        check_at_head(self.engine)
        self.repair = repair_storage(self.sessions, self.blobs, grace_s=self.settings.orphan_blob_grace_s,
                                     max_attempts=self.settings.job_max_attempts)
        self.pool = EstimatorPool.build(self.settings, self.metrics)
        self.runner.start()
        self.started = True

    def stop(self) -> None:
        self.started = False
        self.runner.stop()
        if self.pool is not None:
            self.pool.close()
        self.job_deps.close()
        self.engine.dispose()

    def readiness(self) -> dict[str, str]:
        checks: dict[str, str] = {}
        try:
            with self.engine.connect() as conn:
                conn.execute(text("SELECT 1"))
            checks["database"] = "ok"
        except Exception as exc:
            checks["database"] = f"error: {type(exc).__name__}"
        try:
            self.blobs.ping()
            checks["blobs"] = "ok"
        except Exception as exc:
            checks["blobs"] = f"error: {type(exc).__name__}"
        checks["pool"] = "ok" if (self.pool is not None and self.pool.ready and self.started) else "error: not loaded"
        return checks

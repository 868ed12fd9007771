"""The Celery application of the onboarding workers: ``celery -A app.jobs.celery_app worker``.

Broker and result backend: Redis at ``ZEROPOSE_REDIS_URL``; the queue ``ZEROPOSE_CELERY_QUEUE``;
every other setting (database, blob folder, backends) as for the API (``app.settings``).
Delivery semantics: ``acks_late`` + ``reject_on_worker_lost`` (a task whose worker process dies
is delivered again), ``worker_prefetch_multiplier = 1`` (a busy worker holds no waiting jobs),
a Redis ``visibility_timeout`` after which an unacknowledged task is delivered again. The task
itself is idempotent by job id (see :mod:`app.jobs.celery_task`).

Needs the ``scale`` extra (``pip install -e ".[scale]"``).
"""

from __future__ import annotations

import datetime as dt
import logging
import os
import threading
from typing import Any

from app.db.models import utcnow
from app.jobs.celery_task import (
    TASK_NAME, TRANSIENT_ERRORS, WorkerNotReady, backoff_s, handle_delivery, infra_retry_limit,
)
from app.jobs.deps import JobDeps
from app.jobs.dispatch import mark_dispatched
from app.settings import Settings

log = logging.getLogger("app.jobs")

RESULT_EXPIRES_S = 24 * 3600

_deps: dict[int, JobDeps] = {}  # per process (a prefork child builds its own after the fork)
_deps_lock = threading.Lock()
_shutting_down = threading.Event()


def _import_celery() -> Any:
    try:
        import celery
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError('job_runner="celery" needs Celery and Redis: pip install -e ".[scale]"') from exc
    return celery


def worker_deps(settings: Settings) -> JobDeps:
    """This process's JobDeps (own engine, blob store, lazily built backends), schema checked."""
    pid = os.getpid()
    deps = _deps.get(pid)
    if deps is not None:
        return deps
    with _deps_lock:
        deps = _deps.get(pid)
        if deps is None:
            from app.db.migrate import check_at_head

            deps = JobDeps.from_settings(settings)
            try:
                check_at_head(deps.sessions.kw["bind"])
            except RuntimeError as exc:  # an API replica migrates at its start; try again soon
                deps.sessions.kw["bind"].dispose()
                raise WorkerNotReady(str(exc)) from exc
            _deps.clear()
            _deps[pid] = deps
    return deps


def _local_cancel() -> str | None:
    return "shutdown" if _shutting_down.is_set() else None


def make_celery(settings: Settings) -> Any:
    """A Celery app for ``settings`` with the ``onboard_object`` task registered."""
    celery_mod = _import_celery()
    capp = celery_mod.Celery("zeropose", broker=settings.redis_url, backend=settings.redis_url, set_as_current=False)
    transport = {"visibility_timeout": int(settings.celery_visibility_timeout_s)}
    capp.conf.update(
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_default_queue=settings.celery_queue,
        task_serializer="json",
        result_serializer="json",
        accept_content=["json"],
        result_expires=RESULT_EXPIRES_S,
        broker_transport_options=transport,
        result_backend_transport_options=transport,
        broker_connection_retry_on_startup=True,
        broker_connection_timeout=5,
        task_publish_retry_policy={"max_retries": 3, "interval_start": 0.2, "interval_step": 0.5, "interval_max": 1.0},
        worker_hijack_root_logger=False,
        worker_cancel_long_running_tasks_on_connection_loss=False,  # the job's DB lease decides, not the broker
        task_track_started=True,
        enable_utc=True,
    )

    @capp.task(name=TASK_NAME, bind=True, acks_late=True, reject_on_worker_lost=True, max_retries=None,
               default_retry_delay=settings.job_retry_backoff_s)
    def onboard_object(self: Any, job_id: str) -> str:
        """Onboard the object of job ``job_id`` (idempotent: the job row decides)."""
        try:
            deps = worker_deps(settings)
            d = handle_delivery(job_id, deps, local_cancel=_local_cancel)
        except TRANSIENT_ERRORS as exc:
            n = self.request.retries
            if n >= infra_retry_limit(settings):
                log.error("onboarding task gave up after %d retries: %s", n, exc, extra={"job_id": job_id})
                raise
            delay = backoff_s(settings, n + 1)
            log.warning("onboarding task hit a transient error; retrying in %.1f s: %s", delay, exc,
                        extra={"job_id": job_id})
            raise self.retry(exc=exc, countdown=delay)
        from app.jobs.celery_runner import send_job

        for other in d.resend:
            send_job(self.app, deps, other)
        if d.retry_in_s is not None:
            due = utcnow() + dt.timedelta(seconds=d.retry_in_s)
            if mark_dispatched(deps.sessions, job_id, due):
                raise self.retry(countdown=d.retry_in_s, queue=settings.celery_queue)  # 0: at once
        return d.outcome

    return capp


_signals_connected = False


def _connect_worker_signals() -> None:
    global _signals_connected
    if _signals_connected:
        return
    _signals_connected = True
    from celery import signals

    @signals.setup_logging.connect(weak=False)
    def _logging(**_: Any) -> None:  # our JSON logs instead of Celery's
        from app.logging import configure_logging

        s = Settings()
        configure_logging(s.log_level, s.log_json)

    @signals.worker_shutting_down.connect(weak=False)
    def _shutdown(**_: Any) -> None:  # a running job (solo / threads pool) re-queues itself
        _shutting_down.set()

    @signals.worker_process_shutdown.connect(weak=False)
    def _close(**_: Any) -> None:
        for deps in list(_deps.values()):
            deps.close()
            deps.sessions.kw["bind"].dispose()
        _deps.clear()


_cli_app: Any = None


def __getattr__(name: str) -> Any:
    """``celery``: the app the Celery CLI finds (``-A app.jobs.celery_app``), built on first
    use from the environment's settings, so importing this module costs nothing."""
    global _cli_app
    if name == "celery":
        if _cli_app is None:
            _cli_app = make_celery(Settings())
            _cli_app.set_current()
            _connect_worker_signals()
        return _cli_app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

"""The onboarding job's work function, callable from any process given :class:`JobDeps`.

Ordering: the template blob is written atomically (temp + rename) and read back and loaded
before the DB row is pointed at it and the object is marked ``ready``.
"""

from __future__ import annotations

import datetime as dt
import enum
import logging
import os
import socket
import threading
import time
from dataclasses import dataclass
from typing import Callable

from sqlalchemy import select

from app import faults
from app.blobs import BlobNotFound, new_blob_key
from app.db.models import Job, JobStatus, ObjectStatus, utcnow
from app.jobs.deps import JobDeps
from app.jobs.memory import release_free_memory
from app.repositories.jobs import JobRepository
from app.services.options import onboarding_config

log = logging.getLogger("app.jobs")

_PROGRESS_EVERY_S = 0.5
_CANCEL_POLL_S = 1.0


class JobOutcome(str, enum.Enum):
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"
    RETRY = "retry"  # failed transiently, queued again: the runner should resubmit it
    REQUEUED = "requeued"  # interrupted by shutdown, queued again without using an attempt
    SKIPPED = "skipped"  # not claimable (gone, already running elsewhere, not queued)


class _PermanentError(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


# LocalCancel returns None (go on), "cancel" (user asked) or "shutdown" (the runner is stopping).
LocalCancel = Callable[[], str | None]


def _set_final(
    deps: JobDeps, job_id: str, job_status: str, obj_status: str, *, code: str | None = None,
    message: str | None = None, timings: dict | None = None, refund_attempt: bool = False,
) -> bool:
    """Record the end of this worker's run; a no-op (False) when the job is no longer ours."""
    now = utcnow()
    with deps.sessions.begin() as s:
        # row lock: a replica's orphan recovery cannot re-queue the job between check and write
        job = s.get(Job, job_id, with_for_update=True)
        if job is None or job.status != JobStatus.RUNNING or job.worker != deps.worker:
            return False
        job.status, job.updated_at = job_status, now
        job.error_code, job.error_message = code, message
        if timings is not None:
            job.timings = {**(job.timings or {}), **timings}
        job.finished_at = now if job_status in JobStatus.FINAL else None
        if refund_attempt:
            job.attempts = max(0, job.attempts - 1)
        if job_status == JobStatus.CANCELLED:
            job.cancel_requested = False
        job.object.status, job.object.updated_at = obj_status, now
        return True


class _Heartbeat:
    """Touches the running job every ``interval`` s from a side thread, so long single steps
    (one big embedding batch) do not look like a dead worker."""

    def __init__(self, deps: JobDeps, job_id: str, interval: float) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, args=(deps, job_id, interval), daemon=True,
                                        name=f"heartbeat-{job_id[:12]}")

    def _loop(self, deps: JobDeps, job_id: str, interval: float) -> None:
        while not self._stop.wait(interval):
            try:
                with deps.sessions.begin() as s:
                    if not JobRepository(s).heartbeat(job_id, utcnow()):
                        return
            except Exception as exc:  # a busy DB: try again next time
                log.warning("heartbeat failed: %s", exc, extra={"job_id": job_id})

    def __enter__(self) -> "_Heartbeat":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


@dataclass(frozen=True)
class _Claim:
    object_id: str
    source_blob: str
    units: str
    file_type: str | None
    options: dict
    attempts: int
    max_attempts: int
    queued_s: float


def _claim(deps: JobDeps, job_id: str) -> _Claim | None:
    now = utcnow()
    with deps.sessions.begin() as s:
        repo = JobRepository(s)
        job = repo.get(job_id)
        if job is None:
            return None
        enqueued_at = job.updated_at  # the last change of a queued job is when it was (re-)queued
        if not repo.claim(job_id, deps.worker, now):
            return None
        s.refresh(job)
        obj = job.object
        obj.status, obj.updated_at = ObjectStatus.ONBOARDING, now
        return _Claim(obj.id, obj.source_blob, obj.units_requested, obj.file_type, dict(obj.options), job.attempts,
                      job.max_attempts, max(0.0, (now - enqueued_at).total_seconds()))


def run_onboarding_job(job_id: str, deps: JobDeps, *, local_cancel: LocalCancel | None = None) -> JobOutcome:
    """Claim the queued job, onboard its object, store the templates, mark the object ready.

    Safe to call from any process and more than once: only the caller whose claim
    (queued -> running) succeeds does the work; the others get ``SKIPPED``.
    """
    claim = _claim(deps, job_id)
    if claim is None:
        return JobOutcome.SKIPPED
    log.info("onboarding started", extra={"job_id": job_id, "object_id": claim.object_id, "attempt": claim.attempts})
    try:
        with _Heartbeat(deps, job_id, max(0.5, deps.settings.job_lease_s / 4)):
            return _execute(job_id, deps, claim, local_cancel)
    finally:
        release_free_memory()  # the job's renders and embeddings were freed in this thread's arena


def _execute(job_id: str, deps: JobDeps, claim: _Claim, local_cancel: LocalCancel | None) -> JobOutcome:
    from zeropose.mesh import MeshError, load_mesh
    from zeropose.onboarding import OnboardingCancelled, onboard_timed, template_set_from_bytes, template_set_to_bytes
    from zeropose.render import Renderer

    settings = deps.settings
    t0 = time.perf_counter()
    state = {"last_progress": 0.0, "last_poll": 0.0, "lost": False}

    def progress(done: int, total: int) -> None:
        t = time.perf_counter()
        if done < total and t - state["last_progress"] < _PROGRESS_EVERY_S:
            return
        state["last_progress"] = t
        with deps.sessions.begin() as s:
            if not JobRepository(s).heartbeat(job_id, utcnow(), done, total):
                state["lost"] = True  # no longer running (deleted, re-queued elsewhere)

    def should_cancel() -> bool:
        if local_cancel is not None and local_cancel():
            return True
        t = time.perf_counter()
        if not state["lost"] and t - state["last_poll"] >= _CANCEL_POLL_S:
            state["last_poll"] = t
            with deps.sessions() as s:
                if not JobRepository(s).still_ours(job_id, deps.worker):
                    state["lost"] = True  # cancel requested, deleted, or taken over
        return bool(state["lost"])

    timings: dict[str, float] = {"queued_s": round(claim.queued_s, 3)}
    key: str | None = None
    try:
        try:
            data = deps.blobs.get(claim.source_blob)
        except BlobNotFound:
            raise _PermanentError("source_blob_missing", "the uploaded CAD file is missing from the blob store") from None
        tm = time.perf_counter()
        model = load_mesh(data, claim.units, file_type=claim.file_type, max_faces=settings.max_faces,
                          decimate=bool(claim.options.get("decimate")))
        timings["load_mesh_s"] = round(time.perf_counter() - tm, 3)
        progress(0, int(claim.options["num_templates"]))
        config = onboarding_config(claim.options, settings.visual_backend)
        renderer = Renderer()  # one per job: pyrender/OSMesa hold memory per render until the context closes
        try:
            result = onboard_timed(model, config, object_id=claim.object_id,
                                   visual=faults.wrap(deps.visual(), "embed", "embed"),
                                   renderer=faults.wrap(renderer, "render", "render_views"),
                                   progress=progress, should_cancel=should_cancel)
        finally:
            renderer.close()
        timings.update({"render_s": round(result.timings.render, 3), "visual_s": round(result.timings.visual, 3),
                        "geometric_s": round(result.timings.geometric, 3)})
        if should_cancel():
            raise OnboardingCancelled(claim.object_id)

        # blob first (atomic), read back and loaded, and only then the row that points at it
        tst = time.perf_counter()
        key = new_blob_key("templates", "npz")
        deps.blobs.put(key, template_set_to_bytes(result.templates))
        stored = template_set_from_bytes(deps.blobs.get(key))
        timings["store_s"] = round(time.perf_counter() - tst, 3)
        timings["run_s"] = round(time.perf_counter() - t0, 3)
        old_blob, committed, job_gone = None, False, False
        with deps.sessions.begin() as s:
            job = s.get(Job, job_id, with_for_update=True)  # see _set_final
            if job is None:
                job_gone = True  # the object was deleted meanwhile
            elif job.status == JobStatus.RUNNING and not job.cancel_requested and job.worker == deps.worker:
                now = utcnow()
                obj = job.object
                old_blob = obj.templates_blob
                obj.templates_blob = key
                obj.status = ObjectStatus.READY
                obj.num_templates = stored.num_templates
                obj.visual_backend, obj.visual_version = stored.visual_backend, stored.visual_version
                obj.version = (obj.version or 0) + 1
                obj.ready_at = obj.updated_at = now
                job.status = JobStatus.SUCCEEDED
                job.progress_done = job.progress_total = stored.num_templates
                job.error_code = job.error_message = None
                job.timings = {**(job.timings or {}), **timings}
                job.finished_at = job.updated_at = now
                committed = True
                if faults.armed("db_commit"):  # test-only crash point: flushed, not committed
                    s.flush()
                    faults.hit("db_commit")
        if not committed:
            deps.blobs.delete(key)
            key = None
            if job_gone:
                return JobOutcome.CANCELLED
            raise OnboardingCancelled(claim.object_id)
        key_done, key = key, None
        if old_blob and old_blob != key_done:
            deps.blobs.delete(old_blob)
        if deps.on_object_changed is not None:
            deps.on_object_changed(claim.object_id)
        if deps.metrics is not None:
            deps.metrics.onboarding_seconds.observe(timings["run_s"])
        log.info("onboarding succeeded", extra={"job_id": job_id, "object_id": claim.object_id,
                                                "run_s": timings["run_s"], "num_templates": stored.num_templates})
        return JobOutcome.SUCCEEDED
    except OnboardingCancelled:
        timings["run_s"] = round(time.perf_counter() - t0, 3)
        reason = local_cancel() if local_cancel is not None else None
        with deps.sessions() as s:
            job = s.get(Job, job_id)
            if job is None:
                return JobOutcome.CANCELLED  # deleted
            user_cancel = bool(job.cancel_requested)
        if reason == "shutdown" and not user_cancel:
            if _set_final(deps, job_id, JobStatus.QUEUED, ObjectStatus.PENDING, timings=timings, refund_attempt=True):
                log.info("onboarding interrupted by shutdown; re-queued", extra={"job_id": job_id})
                return JobOutcome.REQUEUED
            return JobOutcome.SKIPPED
        if _set_final(deps, job_id, JobStatus.CANCELLED, ObjectStatus.CANCELLED, code="cancelled",
                      message="cancelled on request", timings=timings):
            log.info("onboarding cancelled", extra={"job_id": job_id})
            return JobOutcome.CANCELLED
        return JobOutcome.SKIPPED  # taken over by another worker (declared orphaned)
    except (_PermanentError, MeshError, ValueError) as exc:
        # Deterministic: another attempt would fail the same way (bad mesh, degenerate templates).
        if key is not None:
            deps.blobs.delete(key)
        code = exc.code if isinstance(exc, (_PermanentError, MeshError)) else "onboarding_error"
        timings["run_s"] = round(time.perf_counter() - t0, 3)
        _set_final(deps, job_id, JobStatus.FAILED, ObjectStatus.FAILED, code=code, message=str(exc), timings=timings)
        log.warning("onboarding failed", extra={"job_id": job_id, "code": code, "error": str(exc)})
        return JobOutcome.FAILED
    except Exception as exc:  # transient or unknown: retry while attempts remain
        if key is not None:
            deps.blobs.delete(key)
        timings["run_s"] = round(time.perf_counter() - t0, 3)
        message = f"{type(exc).__name__}: {exc}"
        if claim.attempts < claim.max_attempts:
            _set_final(deps, job_id, JobStatus.QUEUED, ObjectStatus.PENDING, code="attempt_failed",
                       message=f"attempt {claim.attempts} of {claim.max_attempts} failed: {message}", timings=timings)
            log.warning("onboarding attempt failed; will retry",
                        extra={"job_id": job_id, "attempt": claim.attempts, "error": message})
            return JobOutcome.RETRY
        _set_final(deps, job_id, JobStatus.FAILED, ObjectStatus.FAILED, code="attempts_exhausted",
                   message=f"failed {claim.attempts} of {claim.max_attempts} attempts; last error: {message}",
                   timings=timings)
        log.error("onboarding failed after all attempts", extra={"job_id": job_id, "error": message})
        return JobOutcome.FAILED


def _worker_dead(worker: str | None) -> bool:
    """True when ``worker`` ("host:pid:tag") was a process on this host that no longer exists."""
    if not worker:
        return False
    parts = worker.split(":")
    if len(parts) != 3 or parts[0] != socket.gethostname() or not parts[1].isdigit():
        return False
    pid = int(parts[1])
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def recover_orphaned_jobs(deps: JobDeps, *, exclude: set[str] | frozenset[str] = frozenset()) -> list[str]:
    """Running jobs whose worker is gone (no heartbeat for ``job_lease_s``, or a dead local
    process) go back to ``queued``, or to ``failed`` once their attempts are used up.
    Returns the ids that were re-queued."""
    now = utcnow()
    cutoff = now - dt.timedelta(seconds=deps.settings.job_lease_s)
    requeued: list[str] = []
    with deps.sessions.begin() as s:
        # rows another transaction holds (a worker writing its result right now) are alive: skip
        running = list(s.scalars(select(Job).where(Job.status == JobStatus.RUNNING).with_for_update(skip_locked=True)))
        for job in running:
            if job.id in exclude:
                continue
            beat = job.heartbeat_at or job.started_at or job.created_at
            if not (beat < cutoff or _worker_dead(job.worker)):
                continue
            job.updated_at = now
            if job.attempts >= job.max_attempts:
                job.status, job.finished_at = JobStatus.FAILED, now
                job.error_code = "attempts_exhausted"
                job.error_message = f"worker lost during attempt {job.attempts} of {job.max_attempts}"
                job.object.status = ObjectStatus.FAILED
            else:
                job.status = JobStatus.QUEUED
                job.error_code = "worker_lost"
                job.error_message = f"worker {job.worker} stopped during attempt {job.attempts}; re-queued"
                job.object.status = ObjectStatus.PENDING
                requeued.append(job.id)
            job.object.updated_at = now
    for jid in requeued:
        log.warning("orphaned job re-queued", extra={"job_id": jid})
    return requeued

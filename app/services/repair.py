"""Startup consistency check between the DB and the blob store.

* leftovers of interrupted blob writes are removed;
* blobs no row points at (older than ``orphan_blob_grace_s``) are removed;
* a ready object whose template blob is missing is re-queued (its job runs again);
* an object whose uploaded CAD file is missing is marked failed (nothing to onboard from).
"""

from __future__ import annotations

import datetime as dt
import logging
from dataclasses import dataclass, field

from sqlalchemy.orm import Session, sessionmaker

from app.blobs import BlobStore
from app.db.models import Job, JobStatus, ObjectStatus, utcnow
from app.repositories.jobs import JobRepository
from app.repositories.objects import ObjectRepository
from app.services.ids import new_id

log = logging.getLogger("app.repair")


@dataclass
class RepairReport:
    temporaries_removed: int = 0
    orphan_blobs_removed: list[str] = field(default_factory=list)
    requeued_jobs: list[str] = field(default_factory=list)
    failed_objects: list[str] = field(default_factory=list)


def repair_storage(sessions: sessionmaker[Session], blobs: BlobStore, *, grace_s: float, max_attempts: int) -> RepairReport:
    rep = RepairReport(temporaries_removed=blobs.cleanup_temporaries())
    now = utcnow()
    cutoff = now - dt.timedelta(seconds=grace_s)
    with sessions.begin() as s:
        objects = ObjectRepository(s)
        jobs = JobRepository(s)
        referenced = objects.referenced_blob_keys()
        stored = dict(blobs.keys())
        for key, mtime in stored.items():
            if key not in referenced and mtime <= cutoff:
                blobs.delete(key)
                rep.orphan_blobs_removed.append(key)
        for obj in objects.all():
            latest = jobs.latest_for_object(obj.id)
            if obj.source_blob not in stored:
                if obj.status != ObjectStatus.FAILED:
                    obj.status, obj.updated_at = ObjectStatus.FAILED, now
                    if latest is not None and latest.status not in JobStatus.FINAL:
                        latest.status, latest.finished_at, latest.updated_at = JobStatus.FAILED, now, now
                    if latest is not None:
                        latest.error_code = "source_blob_missing"
                        latest.error_message = "the uploaded CAD file is missing from the blob store; upload it again"
                    rep.failed_objects.append(obj.id)
                continue
            if obj.templates_blob is not None and obj.templates_blob not in stored:
                obj.templates_blob = None
                obj.status, obj.updated_at = ObjectStatus.PENDING, now
                if latest is None or latest.status in (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED):
                    latest = Job(id=new_id("job"), object_id=obj.id, kind="onboard", status=JobStatus.QUEUED,
                                 progress_done=0, progress_total=int(obj.options.get("num_templates", 0)),
                                 attempts=0, max_attempts=max_attempts, cancel_requested=False, timings={},
                                 created_at=now, updated_at=now)
                    jobs.add(latest)
                latest.error_code = "templates_blob_missing"
                latest.error_message = "the template blob was missing at startup; onboarding again"
                rep.requeued_jobs.append(latest.id)
    if rep.orphan_blobs_removed or rep.requeued_jobs or rep.failed_objects or rep.temporaries_removed:
        log.warning("storage repaired", extra={
            "orphan_blobs_removed": len(rep.orphan_blobs_removed), "requeued_jobs": len(rep.requeued_jobs),
            "failed_objects": len(rep.failed_objects), "temporaries_removed": rep.temporaries_removed})
    return rep

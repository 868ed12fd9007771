"""Objects: idempotent upload (validated synchronously), listing, deletion, templates."""

from __future__ import annotations

import hashlib
import logging
from pathlib import PurePath
from typing import TYPE_CHECKING, Any

from sqlalchemy.exc import IntegrityError

from app.blobs import BlobNotFound, new_blob_key
from app.db.models import CadObject, Job, JobStatus, ObjectStatus, utcnow
from app.problems import ProblemError
from app.repositories.jobs import JobRepository
from app.repositories.objects import ObjectRepository
from app.services.ids import new_id
from app.services.images import encode_png
from app.services.options import canonical_json, parse_options

if TYPE_CHECKING:
    from app.services.container import Services

log = logging.getLogger("app.objects")


def _file_type(file_name: str | None) -> str | None:
    if not file_name:
        return None
    suffix = PurePath(file_name).suffix.lower().lstrip(".")
    return suffix[:16] or None


class ObjectService:
    def __init__(self, services: "Services") -> None:
        self.c = services

    # -- upload -----------------------------------------------------------------------------
    def create(
        self, data: bytes, *, file_name: str | None, name: str | None, external_id: str | None, units: str,
        options_text: str | None,
    ) -> tuple[CadObject, Job, bool]:
        """Validate and store an upload; returns (object, job, created). Same bytes + options -> the existing one."""
        settings = self.c.settings
        if len(data) > settings.max_upload_bytes:
            raise ProblemError(413, "upload_too_large", f"the file is {len(data)} bytes; the limit is "
                               f"{settings.max_upload_bytes} bytes ({settings.max_upload_mb:g} MiB)", field="file")
        if not data:
            raise ProblemError(422, "empty_file", "the uploaded file is empty", field="file")
        options = parse_options(options_text, settings.default_num_templates)
        sha = hashlib.sha256(data).hexdigest()
        idem = hashlib.sha256(f"{sha}|{units}|{canonical_json(options)}".encode()).hexdigest()
        existing = self._by_idempotency_key(idem)
        if existing is not None:
            return (*existing, False)

        file_type = _file_type(file_name)
        model = self._validate_mesh(data, units, file_type, bool(options["decimate"]))
        info = model.info
        key = new_blob_key("sources", file_type or "bin")
        self.c.blobs.put(key, data)  # blob first, then the row that points at it
        now = utcnow()
        obj = CadObject(
            id=new_id("obj"), name=name, external_id=external_id, status=ObjectStatus.PENDING, idempotency_key=idem,
            file_name=PurePath(file_name).name[:255] if file_name else None, file_type=file_type, file_sha256=sha,
            file_size=len(data), options=options, units_requested=units, units=str(model.units),
            units_inferred=bool(model.units_inferred), units_reason=str(model.units_reason or "") or None,
            num_faces=int(model.num_faces), has_color=bool(model.has_color), content_hash=str(model.content_hash),
            diameter_mm=float(info.diameter),
            models_info=_jsonable(info.to_bop()), source_blob=key, templates_blob=None, version=0,
            created_at=now, updated_at=now,
        )
        job = Job(
            id=new_id("job"), object_id=obj.id, kind="onboard", status=JobStatus.QUEUED, progress_done=0,
            progress_total=int(options["num_templates"]), attempts=0, max_attempts=settings.job_max_attempts,
            cancel_requested=False, timings={}, created_at=now, updated_at=now,
        )
        try:
            with self.c.sessions.begin() as s:
                ObjectRepository(s).add(obj)
                s.flush()
                JobRepository(s).add(job)
        except IntegrityError:  # an identical upload won the race
            self.c.blobs.delete(key)
            existing = self._by_idempotency_key(idem)
            if existing is None:
                raise
            return (*existing, False)
        except Exception:  # e.g. the DB disk is full: no row points at the blob, so remove it
            self._delete_blobs([key])
            raise
        self.c.runner.submit(job.id)
        log.info("object uploaded", extra={"object_id": obj.id, "job_id": job.id, "file_size": len(data),
                                           "num_faces": obj.num_faces})
        return obj, job, True

    def _validate_mesh(self, data: bytes, units: str, file_type: str | None, decimate: bool) -> Any:
        from zeropose.mesh import MeshError, load_mesh

        try:
            return load_mesh(data, units, file_type=file_type, max_faces=self.c.settings.max_faces, decimate=decimate)
        except MeshError as exc:
            raise ProblemError(422, exc.code, str(exc), field="file", title="Unusable CAD file") from None
        except ValueError as exc:  # e.g. an invalid units value the library refuses
            raise ProblemError(422, "invalid_mesh", str(exc), field="file", title="Unusable CAD file") from None

    def _by_idempotency_key(self, idem: str) -> tuple[CadObject, Job] | None:
        with self.c.sessions() as s:
            obj = ObjectRepository(s).by_idempotency_key(idem)
            if obj is None:
                return None
            job = JobRepository(s).latest_for_object(obj.id)
            assert job is not None
            return obj, job

    # -- reading ----------------------------------------------------------------------------
    def get(self, object_id: str) -> tuple[CadObject, Job | None]:
        with self.c.sessions() as s:
            obj = ObjectRepository(s).get(object_id)
            if obj is None:
                raise ProblemError(404, "object_not_found", f"no object {object_id!r}", field="object_id",
                                   objects=[object_id])
            return obj, JobRepository(s).latest_for_object(object_id)

    def list(self, **filters: Any) -> tuple[list[tuple[CadObject, Job | None]], int]:
        with self.c.sessions() as s:
            rows, total = ObjectRepository(s).list(**filters)
            jobs = JobRepository(s)
            return [(o, jobs.latest_for_object(o.id)) for o in rows], total

    # -- deletion ---------------------------------------------------------------------------
    def delete(self, object_id: str) -> None:
        with self.c.sessions.begin() as s:
            obj = ObjectRepository(s).get(object_id)
            if obj is None:
                raise ProblemError(404, "object_not_found", f"no object {object_id!r}", field="object_id",
                                   objects=[object_id])
            keys = [k for k in (obj.source_blob, obj.templates_blob) if k]
            job_ids = [j.id for j in obj.jobs]
            ObjectRepository(s).delete(obj)
        for jid in job_ids:  # a running job notices and drops what it made
            self.c.runner.cancel(jid)
        self.c.cache.invalidate(object_id)
        self._delete_blobs(keys)  # after the commit: what fails here is an orphan the startup repair removes
        log.info("object deleted", extra={"object_id": object_id, "blobs_removed": len(keys)})

    def _delete_blobs(self, keys: list[str]) -> None:
        for key in keys:
            try:
                self.c.blobs.delete(key)
            except OSError as exc:  # e.g. a read-only blob volume
                log.warning("blob not removed (left for the startup repair): %s", exc, extra={"blob": key})

    # -- templates --------------------------------------------------------------------------
    def template_set(self, obj: CadObject) -> Any:
        """The object's TemplateSet (cached by object id + version)."""
        from zeropose.onboarding import template_set_from_bytes

        if obj.status != ObjectStatus.READY or not obj.templates_blob:
            raise ProblemError(409, "object_not_ready", f"object {obj.id} is {obj.status}, not ready",
                               objects=[obj.id])
        key = obj.templates_blob

        def load() -> Any:
            try:
                return template_set_from_bytes(self.c.blobs.get(key))
            except BlobNotFound:
                raise ProblemError(500, "templates_unavailable", f"templates of {obj.id} are missing from the blob "
                                   "store; restart the service to re-onboard it", objects=[obj.id]) from None

        return self.c.cache.get(obj.id, obj.version, load)

    def template_png(self, object_id: str, k: int) -> bytes:
        obj, _ = self.get(object_id)
        ts = self.template_set(obj)
        if not 0 <= k < ts.num_templates:
            raise ProblemError(404, "template_not_found", f"object {object_id} has templates 0..{ts.num_templates - 1}, "
                               f"not {k}", field="k")
        return encode_png(ts.crops_rgb[k])


def _jsonable(value: Any) -> Any:
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value

"""ORM rows -> response models."""

from __future__ import annotations

from app.api.schemas import BackendInfo, ErrorInfo, JobOut, ObjectOut, ObjectWarning, Progress
from app.db.models import CadObject, Job


def job_out(job: Job) -> JobOut:
    return JobOut(
        id=job.id, object_id=job.object_id, kind=job.kind, status=job.status,  # type: ignore[arg-type]
        progress=Progress(done=job.progress_done, total=job.progress_total), attempts=job.attempts,
        max_attempts=job.max_attempts, cancel_requested=job.cancel_requested,
        error=ErrorInfo(code=job.error_code, message=job.error_message or "") if job.error_code else None,
        timings={k: float(v) for k, v in (job.timings or {}).items()}, created_at=job.created_at,
        updated_at=job.updated_at, started_at=job.started_at, finished_at=job.finished_at,
    )


def object_out(obj: CadObject, job: Job | None, default_visual_backend: str) -> ObjectOut:
    """The object's resource; ``default_visual_backend``: the one this server onboards with (judges a
    pending object's warnings)."""
    return ObjectOut(
        id=obj.id, name=obj.name, external_id=obj.external_id, status=obj.status,  # type: ignore[arg-type]
        file_name=obj.file_name, file_type=obj.file_type, file_sha256=obj.file_sha256, file_size=obj.file_size,
        options=obj.options, units_requested=obj.units_requested, units=obj.units, units_inferred=obj.units_inferred,
        units_reason=obj.units_reason, num_faces=obj.num_faces, diameter_mm=obj.diameter_mm,
        models_info=obj.models_info, num_templates=obj.num_templates,
        visual_backend=BackendInfo(name=obj.visual_backend, version=obj.visual_version or "")
        if obj.visual_backend else None,
        version=obj.version, job=job_out(job) if job is not None else None, created_at=obj.created_at,
        updated_at=obj.updated_at, ready_at=obj.ready_at, has_color=obj.has_color, warnings=object_warnings(obj, default_visual_backend),
    )


def object_warnings(obj: CadObject, default_visual_backend: str) -> list[ObjectWarning]:
    """Known causes of poor estimates for this object (templates made, or to be made, with
    ``obj.visual_backend``, else ``default_visual_backend``)."""
    from zeropose.visual import untextured_cad_warning

    out = []
    if obj.has_color is not None:  # None: uploaded before has_color was recorded
        text = untextured_cad_warning(obj.has_color, obj.visual_backend or default_visual_backend)
        if text is not None:
            out.append(ObjectWarning(code="untextured_cad", message=f"{text} (ZEROPOSE_VISUAL_BACKEND=dinov2 and "
                                     "ZEROPOSE_DINOV2_WEIGHTS), then re-onboard."))
    return out

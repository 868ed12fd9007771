"""/v1/jobs: onboarding job status, cancel, retry."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path, Query, status

from app.api.deps import get_services, require
from app.api.schemas import JobList, JobOut, JobStatusT
from app.api.views import job_out
from app.problems import problem_responses
from app.services.container import Services

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
ServicesDep = Annotated[Services, Depends(get_services)]
JobId = Annotated[str, Path(description="Job id (job_...).", max_length=64)]


@router.get("", response_model=JobList, dependencies=[Depends(require("admin"))],
            responses=problem_responses(401, 403, 422), summary="List jobs (admin)")
def list_jobs(
    services: ServicesDep,
    status_: Annotated[JobStatusT | None, Query(alias="status")] = None,
    object_id: Annotated[str | None, Query(max_length=64)] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=1_000_000_000)] = 0,  # bounded: SQLite integers are 64-bit
) -> JobList:
    rows, total = services.jobs.list(status=status_, object_id=object_id, limit=limit, offset=offset)
    nxt = offset + len(rows) if offset + len(rows) < total else None
    return JobList(items=[job_out(j) for j in rows], total=total, limit=limit, offset=offset, next_offset=nxt)


@router.get("/{job_id}", response_model=JobOut, dependencies=[Depends(require("onboard"))],
            responses=problem_responses(401, 403, 404, 422), summary="Get one job (progress, error, timings)")
def get_job(job_id: JobId, services: ServicesDep) -> JobOut:
    return job_out(services.jobs.get(job_id))


@router.post("/{job_id}/cancel", response_model=JobOut, status_code=status.HTTP_202_ACCEPTED,
             dependencies=[Depends(require("admin"))], responses=problem_responses(401, 403, 404, 409, 422),
             summary="Cancel a queued or running job (admin)")
def cancel_job(job_id: JobId, services: ServicesDep) -> JobOut:
    return job_out(services.jobs.cancel(job_id))


@router.post("/{job_id}/retry", response_model=JobOut, status_code=status.HTTP_202_ACCEPTED,
             dependencies=[Depends(require("admin"))], responses=problem_responses(401, 403, 404, 409, 422),
             summary="Queue a failed or cancelled job again (admin)")
def retry_job(job_id: JobId, services: ServicesDep) -> JobOut:
    return job_out(services.jobs.retry(job_id))

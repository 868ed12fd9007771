"""/v1/objects: upload (idempotent), list, get, delete, template images."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, File, Form, Path, Query, Response, UploadFile, status
from starlette.concurrency import run_in_threadpool

from app.api.deps import get_services, require
from app.api.schemas import ObjectCreated, ObjectList, ObjectOut, ObjectStatusT
from app.api.views import job_out, object_out
from app.problems import problem_responses
from app.services.container import Services
from app.services.options import Units

router = APIRouter(prefix="/v1/objects", tags=["objects"])
ServicesDep = Annotated[Services, Depends(get_services)]
ObjectId = Annotated[str, Path(description="Object id (obj_...).", max_length=64)]


@router.post(
    "",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=ObjectCreated,
    dependencies=[Depends(require("onboard"))],
    responses={200: {"model": ObjectCreated, "description": "An identical upload exists; it is returned."},
               **problem_responses(401, 403, 408, 413, 422)},
    summary="Upload a CAD model and start onboarding it",
)
async def create_object(
    response: Response,
    services: ServicesDep,
    file: Annotated[UploadFile, File(description="The CAD file (PLY, OBJ, STL, GLB/GLTF, OFF, STEP, ...).")],
    name: Annotated[str | None, Form(max_length=200)] = None,
    external_id: Annotated[str | None, Form(max_length=200, description="Your PLM id.")] = None,
    units: Annotated[Units, Form(description="Units of the file; auto infers them.")] = "auto",
    options: Annotated[str | None, Form(description='JSON, e.g. {"num_templates": 42, "decimate": false}.')] = None,
) -> ObjectCreated:
    limit = services.settings.max_upload_bytes
    data = await file.read(limit + 1)
    obj, job, created = await run_in_threadpool(
        services.objects.create, data, file_name=file.filename, name=name, external_id=external_id, units=units,
        options_text=options,
    )
    response.headers["Location"] = f"/v1/objects/{obj.id}"
    if not created:
        response.status_code = status.HTTP_200_OK
    return ObjectCreated(object=object_out(obj, job, services.settings.visual_backend), job=job_out(job), created=created)


@router.get("", response_model=ObjectList, dependencies=[Depends(require("onboard", "estimate"))],
            responses=problem_responses(401, 403, 422), summary="List objects")
def list_objects(
    services: ServicesDep,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=1_000_000_000)] = 0,  # bounded: SQLite integers are 64-bit
    name: Annotated[str | None, Query(max_length=200)] = None,
    external_id: Annotated[str | None, Query(max_length=200)] = None,
    status_: Annotated[ObjectStatusT | None, Query(alias="status")] = None,
) -> ObjectList:
    rows, total = services.objects.list(name=name, external_id=external_id, status=status_, limit=limit, offset=offset)
    nxt = offset + len(rows) if offset + len(rows) < total else None
    return ObjectList(items=[object_out(o, j, services.settings.visual_backend) for o, j in rows], total=total, limit=limit, offset=offset, next_offset=nxt)


@router.get("/{object_id}", response_model=ObjectOut, dependencies=[Depends(require("onboard", "estimate"))],
            responses=problem_responses(401, 403, 404, 422), summary="Get one object")
def get_object(object_id: ObjectId, services: ServicesDep) -> ObjectOut:
    obj, job = services.objects.get(object_id)
    return object_out(obj, job, services.settings.visual_backend)


@router.delete("/{object_id}", status_code=status.HTTP_204_NO_CONTENT, dependencies=[Depends(require("onboard"))],
               responses=problem_responses(401, 403, 404, 422), summary="Delete an object and its blobs")
def delete_object(object_id: ObjectId, services: ServicesDep) -> Response:
    services.objects.delete(object_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get(
    "/{object_id}/templates/{k}.png",
    response_class=Response,
    dependencies=[Depends(require("onboard", "estimate"))],
    responses={200: {"content": {"image/png": {}}, "description": "The k-th template crop (224x224 RGB)."},
               **problem_responses(401, 403, 404, 409, 422)},
    summary="One template image of a ready object",
)
def get_template_png(object_id: ObjectId, k: Annotated[int, Path(ge=0)], services: ServicesDep) -> Response:
    png = services.objects.template_png(object_id, k)
    return Response(content=png, media_type="image/png")

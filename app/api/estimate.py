"""/v1/estimate: one RGB-D frame in, instances with 6D poses out."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, File, Form, Query, UploadFile

from app.api.deps import get_services, require
from app.api.schemas import EstimateResponse
from app.problems import problem_responses
from app.services.container import Services

router = APIRouter(prefix="/v1", tags=["estimate"])
ServicesDep = Annotated[Services, Depends(get_services)]

PARAMS_DOC = (
    'JSON (a form field or a file part): {"K": [[fx,0,cx],[0,fy,cy],[0,0,1]] or 9 values, "depth_scale": 0.1, '
    '"object_ids": ["obj_..."] (default: all ready), "options": {"top_k": 5, "score_threshold": 0.5, '
    '"max_instances": 10}}. All options: top_k, score_threshold, colour_free_threshold, max_instances, min_depth_fit, '
    'grey_cad_colour ("ignore": compare objects whose CAD has no colour on shape alone, the default; "match": '
    'compare the grey too), id_alternatives (runner-up ids per proposal registered too, the best fit wins: '
    'default 1; 0 is faster).'
)


@router.post(
    "/estimate",
    response_model=EstimateResponse,
    dependencies=[Depends(require("estimate"))],
    responses=problem_responses(401, 403, 404, 408, 409, 413, 422, 503, 504),
    summary="Detect the objects in a frame and estimate their 6D poses",
)
async def estimate(
    services: ServicesDep,
    rgb: Annotated[UploadFile, File(description="Colour image, PNG or JPEG.")],
    depth: Annotated[UploadFile, File(description="Depth: 16-bit PNG, or .npy (H, W) numbers; times depth_scale = mm.")],
    params: Annotated[UploadFile | str, Form(description=PARAMS_DOC)],
    overlay: Annotated[bool, Query(description=(
        "Add a base64 PNG overlay of the result: each instance's mask, its model points and axes at the pose, "
        "and a label with the object's name (its id when it has none), score and depth fit."))] = False,
) -> EstimateResponse:
    limit = services.settings.max_upload_bytes + 1
    params_text = params if isinstance(params, str) else await params.read(limit)
    return await services.estimation.estimate(await rgb.read(limit), await depth.read(limit), params_text, overlay)

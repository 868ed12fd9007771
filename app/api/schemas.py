"""Request and response models of the HTTP API (pydantic v2)."""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

ObjectStatusT = Literal["pending", "onboarding", "ready", "failed", "cancelled"]
JobStatusT = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class ErrorInfo(BaseModel):
    code: str = Field(description="Stable machine-readable code, e.g. too_many_faces.")
    message: str = Field(description="What went wrong, for a human.")


class Progress(BaseModel):
    done: int = Field(description="Templates finished.")
    total: int = Field(description="Templates to make (R).")


class JobOut(BaseModel):
    id: str
    object_id: str
    kind: str
    status: JobStatusT
    progress: Progress
    attempts: int
    max_attempts: int
    cancel_requested: bool
    error: ErrorInfo | None = None
    timings: dict[str, float] = Field(description="Seconds: queued_s, load_mesh_s, render_s, visual_s, geometric_s, store_s, run_s.")
    created_at: dt.datetime
    updated_at: dt.datetime
    started_at: dt.datetime | None = None
    finished_at: dt.datetime | None = None


class BackendInfo(BaseModel):
    name: str
    version: str


class ObjectWarning(BaseModel):
    code: str = Field(description="Stable machine-readable code, e.g. untextured_cad.")
    message: str


class ObjectOut(BaseModel):
    id: str
    name: str | None = None
    external_id: str | None = Field(None, description="Your PLM id.")
    status: ObjectStatusT
    file_name: str | None = None
    file_type: str | None = None
    file_sha256: str
    file_size: int
    options: dict[str, Any] = Field(description="Resolved onboarding options.")
    units_requested: str
    units: str | None = Field(None, description="Units the file was read in (converted to mm).")
    units_inferred: bool
    units_reason: str | None = None
    num_faces: int | None = None
    has_color: bool | None = Field(None, description="Whether the CAD has colours or a texture (null: not recorded).")
    diameter_mm: float | None = None
    models_info: dict[str, Any] | None = Field(None, description="BOP models_info entry (mm).")
    num_templates: int | None = None
    visual_backend: BackendInfo | None = Field(None, description="Backend the templates were embedded with.")
    version: int = Field(description="Increments whenever the object's templates change.")
    job: JobOut | None = Field(None, description="The latest onboarding job.")
    created_at: dt.datetime
    updated_at: dt.datetime
    ready_at: dt.datetime | None = None
    warnings: list[ObjectWarning] = Field(default_factory=list, description="What may make estimates of this object "
                                          "poor, with the fix (the object is still usable).")


class ObjectCreated(BaseModel):
    object: ObjectOut
    job: JobOut
    created: bool = Field(description="False when an identical upload (same bytes and options) already existed.")


class Page(BaseModel):
    total: int
    limit: int
    offset: int
    next_offset: int | None = None


class ObjectList(Page):
    items: list[ObjectOut]


class JobList(Page):
    items: list[JobOut]


class EstimateOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    top_k: int | None = Field(None, ge=1, le=64, description="Candidate viewpoints per instance.")
    score_threshold: float | None = Field(None, ge=-1.0, le=1.0, description="Minimum image-level similarity.")
    colour_free_threshold: float | None = Field(
        None, ge=-1.0, le=1.0, description="The same for objects compared without colour (see grey_cad_colour).")
    max_instances: int | None = Field(None, ge=1, le=1000)
    min_depth_fit: float | None = Field(None, ge=0.0, le=1.0, description="Drop poses that fit the depth worse.")
    grey_cad_colour: Literal["ignore", "match"] | None = Field(
        None, description="Objects whose CAD has no colour: compare shape only ('ignore', the default) or the grey "
                          "too ('match': for parts that really are plain grey).")
    id_alternatives: int | None = Field(
        None, ge=0, le=3, description="Runner-up ids per proposal that are registered too, the best fit wins "
                                      "(default 1; 0 = faster, the top id only).")

    def overrides(self) -> dict[str, Any]:
        return {k: v for k, v in self.model_dump().items() if v is not None}


class EstimateParams(BaseModel):
    """The ``params`` part of ``POST /v1/estimate`` (JSON)."""

    model_config = ConfigDict(extra="forbid")

    K: list[float] | list[list[float]] = Field(description="Intrinsics: 3x3 nested or 9 values row-major (px).")
    depth_scale: float = Field(1.0, gt=0, description="mm per depth unit (1 for mm, 0.1 for 0.1 mm).")
    object_ids: list[str] | None = Field(None, min_length=1, description="Objects to look for (default: all ready).")
    options: EstimateOptions = Field(default_factory=EstimateOptions)

    @field_validator("K")
    @classmethod
    def _k_shape(cls, v: Any) -> Any:
        flat = [x for row in v for x in row] if v and isinstance(v[0], list) else v
        if len(flat) != 9 or (v and isinstance(v[0], list) and any(len(r) != 3 for r in v)):
            raise ValueError("K must be 3x3 or 9 values")
        return v

    def K_flat(self) -> list[float]:
        return [x for row in self.K for x in row] if self.K and isinstance(self.K[0], list) else list(self.K)  # type: ignore[union-attr]


class MaskRLE(BaseModel):
    size: list[int] = Field(description="[H, W]")
    counts: str = Field(description="COCO compressed RLE.")


class PoseOut(BaseModel):
    R: list[list[float]] = Field(description="3x3 rotation, model -> camera.")
    t_mm: list[float] = Field(description="Translation, mm, camera frame.")
    cam_from_model: list[list[float]] = Field(description="4x4 transform (OpenCV camera, mm).")
    depth_fit: float = Field(description="Fraction of visible model points agreeing with depth.")
    depth_fit_tol_mm: float
    chamfer_mm: float = Field(description="Mean observed-to-model distance, mm.")
    template_index: int
    viewpoint_candidates: list[int]


class InstanceOut(BaseModel):
    object_id: str
    score: float
    bbox: list[int] = Field(description="[x, y, w, h] px")
    mask: MaskRLE
    pose: PoseOut | None = Field(None, description="null when registration failed.")
    discovery_score: float
    patch_score: float
    visibility: float


class EstimateResponse(BaseModel):
    instances: list[InstanceOut]
    num_proposals: int
    timings: dict[str, float] = Field(description="Seconds per pipeline stage, plus decode_s, queue_s, request_s.")
    backends: dict[str, str] = Field(description="stage -> name@version.")
    object_ids: list[str] = Field(description="Objects that were looked for.")
    overlay_png_base64: str | None = None


class Health(BaseModel):
    status: Literal["ok"] = "ok"


class Readiness(BaseModel):
    status: Literal["ready", "not_ready"]
    checks: dict[str, str]

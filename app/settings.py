"""All service settings in one pydantic-settings class (env prefix ``ZEROPOSE_``, ``.env``)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Service configuration. Every field can be set as ``ZEROPOSE_<FIELD>`` in the environment."""

    model_config = SettingsConfigDict(env_prefix="ZEROPOSE_", env_file=".env", extra="ignore", frozen=True)

    # storage
    data_dir: Path = Field(Path("var/zeropose"), description="Root folder for the default DB and blobs.")
    database_url: str = Field("", description="SQLAlchemy URL; default sqlite:///<data_dir>/zeropose.db (WAL).")
    blob_dir: Path | None = Field(None, description="Blob folder; default <data_dir>/blobs.")
    orphan_blob_grace_s: float = Field(600.0, ge=0, description="Startup repair keeps unreferenced blobs younger than this.")

    # request limits
    max_upload_mb: float = Field(100.0, gt=0, description="Largest accepted upload (CAD file or frame part), MiB.")
    max_faces: int = Field(500_000, gt=0, description="Mesh complexity limit at upload (faces, after decimation).")
    max_image_pixels: int = Field(40_000_000, gt=0, description="Largest decoded image (W*H); bigger -> 413.")
    body_timeout_s: float = Field(120.0, gt=0, description="A request body must have arrived this many seconds after "
                                  "the request started (a stalled or trickling client gets 408).")

    # estimation pool
    pool_size: int = Field(1, ge=1, description="Warm estimators serving /v1/estimate concurrently.")
    queue_size: int = Field(4, ge=0, description="Estimate requests allowed to wait for a free estimator.")
    request_timeout_s: float = Field(60.0, gt=0, description="Per-request estimate timeout (queue wait + run) -> 504.")
    retry_after_s: int = Field(2, ge=1, description="Retry-After sent with 503 when the queue is full.")
    registration_workers: int = Field(0, ge=0, description="Worker processes shared by the pool's estimators for the "
                                      "per-candidate poses of a frame (search, verification), and its proposals' embedding with the weight-free visual backend "
                                      "(0 = in the estimator's thread). "
                                      "About 200 MB each; worth it with cores to spare (2 on 2 cores: registration 1.3-1.4x).")

    # onboarding jobs
    job_runner: Literal["inprocess", "celery"] = "inprocess"
    job_workers: int = Field(1, ge=0, description="Onboarding worker threads in this process (0 = run none here).")
    job_max_attempts: int = Field(3, ge=1)
    job_retry_backoff_s: float = Field(
        1.0, ge=0, description="Delay before attempt n+1: n * this (inprocess), this * 2**(n-1) (celery).")
    job_lease_s: float = Field(120.0, gt=0, description="A running job without a heartbeat this long is orphaned.")
    job_sweep_interval_s: float = Field(30.0, gt=0, description="How often the runner looks for orphaned/queued jobs.")
    default_num_templates: int = Field(42, description="Templates per object when the upload does not say.")
    job_redispatch_s: float = Field(600.0, gt=0, description="celery: a queued job whose last task message is "
                                    "older than this is sent again (a duplicate is harmless: one claim wins).")
    redis_url: str = Field("redis://localhost:6379/0", description="celery: Redis broker and result backend.")
    celery_queue: str = Field("zeropose-onboarding", description="celery: the queue onboarding tasks go to.")
    celery_visibility_timeout_s: float = Field(3600.0, gt=0, description="celery: an unacknowledged task (its worker "
                                               "died) is delivered again after this long.")

    # backends
    visual_backend: str = "handcrafted"
    proposal_backend: str = "rgbd"
    dinov2_weights: Path | None = None
    dinov2_arch: str = Field("vits14", description="DINOv2 architecture of dinov2_weights (vits14, vitb14, ...).")
    fastsam_weights: Path | None = None
    sam_weights: Path | None = None
    device: str = "cpu"

    # caches, logs
    template_cache_size: int = Field(64, ge=1, description="Template sets kept in memory (count).")
    template_cache_mb: float = Field(1024.0, gt=0, description="Template sets kept in memory (MiB).")
    log_level: str = "INFO"
    log_json: bool = True

    @model_validator(mode="after")
    def _check(self) -> "Settings":
        if self.default_num_templates not in (6, 42, 162, 642):
            raise ValueError(f"default_num_templates must be 6, 42, 162 or 642, got {self.default_num_templates}")
        return self

    @property
    def resolved_database_url(self) -> str:
        return self.database_url or f"sqlite:///{(self.data_dir / 'zeropose.db').as_posix()}"

    @property
    def resolved_blob_dir(self) -> Path:
        return self.blob_dir if self.blob_dir is not None else self.data_dir / "blobs"

    @property
    def max_upload_bytes(self) -> int:
        return int(self.max_upload_mb * 1024 * 1024)

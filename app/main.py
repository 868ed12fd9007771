"""``create_app(settings)``: the FastAPI app. Heavy things (DB check, repair, model pool, job
runner) happen in the lifespan, never at import or in ``create_app``."""

from __future__ import annotations

import logging
from contextlib import asynccontextmanager
from typing import AsyncIterator

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

import zeropose
from app.api import estimate, health, jobs, objects
from app.logging import configure_logging
from app.middleware import RequestContextMiddleware
from app.problems import Problem, install_problem_handlers
from app.settings import Settings

log = logging.getLogger("app")

DESCRIPTION = """CAD-prompted zero-shot 6D pose estimation (ZeroPose).

Upload a CAD model to `/v1/objects` (onboarding runs in the background; poll its job), then
post RGB-D frames to `/v1/estimate`. Every error is an RFC 9457 problem
(`application/problem+json`) with `code`, `field` and `request_id`.

Auth: `Authorization: Bearer <key>` or `X-API-Key: <key>`. Roles: `onboard` (objects, read a
job), `estimate` (estimate, read objects), `admin` (everything, incl. job list/cancel/retry).
Keys are managed with `python -m app.cli keys ...`.
"""


def create_app(settings: Settings | None = None, *, configure_logs: bool = True) -> FastAPI:
    settings = settings or Settings()
    if configure_logs:
        configure_logging(settings.log_level, settings.log_json)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        from app.services.container import Services

        services = Services.build(settings)
        try:
            await run_in_threadpool(services.start)
        except BaseException:
            services.stop()
            raise
        app.state.services = services
        log.info("service started", extra={"job_runner": settings.job_runner, "job_workers": settings.job_workers,
                                           "pool_size": settings.pool_size})
        try:
            yield
        finally:
            app.state.services = None
            await run_in_threadpool(services.stop)
            log.info("service stopped")

    app = FastAPI(
        title="ZeroPose",
        version=zeropose.__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        openapi_tags=[
            {"name": "objects", "description": "CAD models and their onboarding."},
            {"name": "jobs", "description": "Background onboarding jobs."},
            {"name": "estimate", "description": "6D pose estimation on RGB-D frames."},
            {"name": "health", "description": "Liveness, readiness, metrics."},
        ],
    )
    app.state.settings = settings
    app.state.services = None
    install_problem_handlers(app)
    app.add_middleware(
        RequestContextMiddleware,
        metrics_getter=lambda: app.state.services.metrics if app.state.services is not None else None,
        max_body_bytes=settings.max_upload_bytes + 1024 * 1024,
        body_timeout_s=settings.body_timeout_s,
    )
    for module in (objects, jobs, estimate, health):
        app.include_router(module.router)
    _install_openapi(app)
    return app


def _install_openapi(app: FastAPI) -> None:
    """OpenAPI 3.1 where every error response is only ``application/problem+json``."""
    from fastapi.openapi.utils import get_openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            spec = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes,
                               tags=app.openapi_tags)
            for path in spec.get("paths", {}).values():
                for op in path.values():
                    for code, resp in op.get("responses", {}).items():
                        content = resp.get("content", {})
                        if code[:1] in "45" and "application/problem+json" in content:
                            content.pop("application/json", None)
            schemas = spec.setdefault("components", {}).setdefault("schemas", {})
            schemas.setdefault("Problem", Problem.model_json_schema(ref_template="#/components/schemas/{model}"))
            for unused in ("HTTPValidationError", "ValidationError"):
                schemas.pop(unused, None)
            app.openapi_schema = spec
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

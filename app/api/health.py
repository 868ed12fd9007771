"""Liveness, readiness and Prometheus metrics (no auth)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from app.api.schemas import Health, Readiness
from app.problems import ProblemError, problem_responses

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health, summary="The process is alive")
def healthz() -> Health:
    return Health()


@router.get("/readyz", response_model=Readiness, responses=problem_responses(503),
            summary="Model pool warm, database and blob store reachable")
def readyz(request: Request) -> Readiness:
    services = getattr(request.app.state, "services", None)
    checks = services.readiness() if services is not None else {"service": "error: starting"}
    bad = {k: v for k, v in checks.items() if v != "ok"}
    if bad:
        raise ProblemError(503, "not_ready", "not ready: " + ", ".join(f"{k} {v}" for k, v in bad.items()),
                           headers={"Retry-After": "5"})
    return Readiness(status="ready", checks=checks)


@router.get("/metrics", response_class=Response, summary="Prometheus metrics",
            responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format."}})
def metrics(request: Request) -> Response:
    services = getattr(request.app.state, "services", None)
    body = services.metrics.render() if services is not None else b""
    return Response(content=body, media_type="text/plain; version=0.0.4; charset=utf-8")

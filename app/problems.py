"""One problem schema (RFC 9457) for every 4xx/5xx, and the exception handlers that produce it."""

from __future__ import annotations

import errno
import logging
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from sqlalchemy.exc import OperationalError, SQLAlchemyError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.logging import get_request_id, redact

log = logging.getLogger("app.problems")

PROBLEM_MEDIA_TYPE = "application/problem+json"
TYPE_PREFIX = "urn:zeropose:problem:"


class Problem(BaseModel):
    """RFC 9457 problem details, plus ``field`` (which input was wrong), ``code`` and ``request_id``."""

    type: str = Field(description="URI naming the problem type: urn:zeropose:problem:<code>.")
    title: str = Field(description="Short summary of the problem type.")
    status: int = Field(description="HTTP status code.")
    detail: str = Field(description="What went wrong, for a human.")
    code: str = Field(description="Stable machine-readable code, e.g. mesh_too_complex.")
    field: str | None = Field(None, description="The offending input, e.g. params.K or file.")
    request_id: str | None = Field(None, description="Echo of X-Request-ID; quote it when reporting.")
    errors: list[dict[str, Any]] | None = Field(None, description="Validation errors, one per field.")
    objects: list[str] | None = Field(None, description="Object ids the problem is about (404/409 of estimate).")


class ProblemError(Exception):
    """Raise anywhere in the service to answer a problem response."""

    def __init__(
        self,
        status: int,
        code: str,
        detail: str,
        *,
        field: str | None = None,
        title: str | None = None,
        headers: dict[str, str] | None = None,
        objects: list[str] | None = None,
        errors: list[dict[str, Any]] | None = None,
    ) -> None:
        super().__init__(detail)
        self.status = status
        self.code = code
        self.detail = detail
        self.field = field
        self.title = title or HTTPStatus(status).phrase
        self.headers = headers or {}
        self.objects = objects
        self.errors = errors


def problem_response(
    status: int,
    code: str,
    detail: str,
    *,
    field: str | None = None,
    title: str | None = None,
    headers: dict[str, str] | None = None,
    objects: list[str] | None = None,
    errors: list[dict[str, Any]] | None = None,
) -> JSONResponse:
    rid = get_request_id()
    body = Problem(
        type=TYPE_PREFIX + code,
        title=title or HTTPStatus(status).phrase,
        status=status,
        detail=redact(detail),  # e.g. a key pasted into a path: never echoed back
        code=code,
        field=field,
        request_id=rid,
        errors=errors,
        objects=[redact(o) for o in objects] if objects is not None else None,
    ).model_dump(exclude_none=True)
    hdrs = dict(headers or {})
    if rid:
        hdrs["X-Request-ID"] = rid
    return JSONResponse(body, status_code=status, headers=hdrs, media_type=PROBLEM_MEDIA_TYPE)


_HTTP_CODES = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    406: "not_acceptable",
    408: "request_timeout",
    413: "content_too_large",
    415: "unsupported_media_type",
    422: "validation_error",
    429: "too_many_requests",
    500: "internal_error",
    503: "unavailable",
    504: "timeout",
}


def _loc_to_field(loc: tuple | list) -> str:
    parts = [str(p) for p in loc]
    if parts and parts[0] in ("body", "query", "path", "header", "form", "cookie"):
        parts = parts[1:] or parts
    return ".".join(parts)


async def _problem_error_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, ProblemError)
    return problem_response(
        exc.status, exc.code, exc.detail, field=exc.field, title=exc.title, headers=exc.headers,
        objects=exc.objects, errors=exc.errors,
    )


async def _http_error_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    status = exc.status_code
    code = _HTTP_CODES.get(status, "http_error")
    detail = exc.detail if isinstance(exc.detail, str) else HTTPStatus(status).phrase
    if status == 404 and detail == "Not Found":
        detail = f"no route {request.method} {request.url.path}"
    if status == 400 and isinstance(exc.__cause__, Exception):
        detail = f"{detail}: {type(exc.__cause__).__name__}"
    return problem_response(status, code, detail, headers=dict(exc.headers or {}))


async def _validation_error_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    errors = []
    for e in exc.errors():
        errors.append({"field": _loc_to_field(e.get("loc", ())), "message": str(e.get("msg", "")), "type": e.get("type")})
    first = errors[0] if errors else {"field": None, "message": "invalid request"}
    detail = f"{first['field']}: {first['message']}" if first["field"] else first["message"]
    if len(errors) > 1:
        detail += f" (and {len(errors) - 1} more)"
    return problem_response(422, "validation_error", detail, field=first["field"], errors=errors)


_FULL_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


def storage_problem(exc: BaseException) -> ProblemError | None:
    """A 503 for a storage failure the operator can fix (disk full, read-only volume, DB
    unreachable or locked); None for anything else. Never includes the SQL or parameters."""
    if isinstance(exc, OperationalError):
        text = str(getattr(exc, "orig", exc)).lower()
        if "full" in text:
            code, what = "storage_full", "the database disk is full"
        elif "readonly" in text or "read-only" in text:
            code, what = "storage_read_only", "the database is read-only"
        else:
            code, what = "database_unavailable", "the database is unavailable"
    elif isinstance(exc, OSError) and exc.errno in _FULL_ERRNOS:
        code, what = "storage_full", "the storage volume is full"
    elif isinstance(exc, OSError) and exc.errno == errno.EROFS:
        code, what = "storage_read_only", "the storage volume is read-only"
    else:
        return None
    return ProblemError(503, code, f"{what}; the request was not carried out, retry later", title="Storage unavailable",
                        headers={"Retry-After": "30"})


async def _storage_error_handler(request: Request, exc: Exception) -> JSONResponse:
    problem = storage_problem(exc)
    if problem is None:
        return await _unhandled_error_handler(request, exc)
    log.warning("storage unavailable: %s: %s", type(exc).__name__, getattr(exc, "orig", exc),
                extra={"code": problem.code})
    return await _problem_error_handler(request, problem)


async def _unhandled_error_handler(request: Request, exc: Exception) -> JSONResponse:
    log.error("unhandled error", exc_info=(type(exc), exc, exc.__traceback__))
    return problem_response(500, "internal_error", "internal server error; quote the request_id when reporting it")


def install_problem_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ProblemError, _problem_error_handler)
    app.add_exception_handler(StarletteHTTPException, _http_error_handler)
    app.add_exception_handler(RequestValidationError, _validation_error_handler)
    app.add_exception_handler(OSError, _storage_error_handler)
    app.add_exception_handler(SQLAlchemyError, _storage_error_handler)
    app.add_exception_handler(Exception, _unhandled_error_handler)


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses=`` entries documenting the problem schema for these statuses."""
    out: dict[int | str, dict[str, Any]] = {}
    for s in sorted(set(statuses) | {500}):
        out[s] = {
            "model": Problem,
            "description": HTTPStatus(s).phrase,
            "content": {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}},
        }
    return out

"""Pure-ASGI middleware: request id, credentials before any body, body size limit and deadline,
access log and latency metrics."""

from __future__ import annotations

import asyncio
import logging
import re
import time
import uuid

from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.logging import redact, set_request_id
from app.metrics import Metrics
from app.problems import problem_response

access_log = logging.getLogger("app.access")
_RID_RE = re.compile(r"^[A-Za-z0-9._:-]{1,128}$")
_BODY_METHODS = {"POST", "PUT", "PATCH"}


def presented_key(headers: dict[bytes, bytes]) -> str | None:
    """The API key a request presents: ``X-API-Key``, else ``Authorization: Bearer <key>``
    (the same precedence as the route dependency). ``headers``: lower-case names -> values."""
    key = headers.get(b"x-api-key", b"").decode("latin-1").strip()
    if key:
        return key
    scheme, _, cred = headers.get(b"authorization", b"").decode("latin-1").strip().partition(" ")
    if scheme.lower() == "bearer" and cred.strip():
        return cred.strip()
    return None


class BodyTooLarge(HTTPException):
    """Raised from ``receive`` when a streamed body passes the limit (an HTTPException, so
    FastAPI's body parsing re-raises it and the problem handler answers 413)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body larger than {limit} bytes")


class BodyTimeout(HTTPException):
    """Raised from ``receive`` when the body has not fully arrived by the deadline (answered 408)."""

    def __init__(self, seconds: float) -> None:
        super().__init__(408, f"the request body did not arrive within {seconds:g} s; send it in one go "
                              "(or ask the operator to raise body_timeout_s)")


class RequestContextMiddleware:
    def __init__(self, app: ASGIApp, metrics_getter, max_body_bytes: int, body_timeout_s: float = 120.0) -> None:
        self.app = app
        self._metrics = metrics_getter
        self.max_body_bytes = max_body_bytes
        self.body_timeout_s = body_timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        rid = headers.get(b"x-request-id", b"").decode("latin-1")
        if not _RID_RE.match(rid) or redact(rid) != rid:  # an API key sent as the id is never echoed or logged
            rid = uuid.uuid4().hex
        scope["zeropose.request_id"] = rid
        set_request_id(rid)
        t0 = time.perf_counter()
        status = {"code": 500}
        limit = self.max_body_bytes

        if scope.get("method") in _BODY_METHODS and scope.get("path", "").startswith("/v1/"):
            # credentials are checked before a byte of the body is read (and parsed): a body
            # nobody may send costs nothing; the route's dependency reuses the principal
            refusal = await self._authenticate_early(scope, headers)
            if refusal is not None:
                await refusal(scope, receive, send)
                self._finish(scope, 401, t0)
                return

        try:
            content_length = int(headers.get(b"content-length", b"-1"))
        except ValueError:
            content_length = -1
        if content_length > limit:
            resp = problem_response(413, "content_too_large",
                                    f"request body is {content_length} bytes; the limit is {limit} bytes")
            await resp(scope, receive, send)
            self._finish(scope, 413, t0)
            return

        received = 0
        body_done = False
        deadline = t0 + self.body_timeout_s

        async def limited_receive() -> Message:
            nonlocal received, body_done
            if body_done:  # after the body: disconnect listening, no deadline
                return await receive()
            remaining = deadline - time.perf_counter()
            try:
                if remaining <= 0:
                    raise asyncio.TimeoutError
                msg = await asyncio.wait_for(receive(), remaining)
            except asyncio.TimeoutError:
                raise BodyTimeout(self.body_timeout_s) from None
            if msg["type"] == "http.request":
                received += len(msg.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
                body_done = not msg.get("more_body", False)
            return msg

        async def send_with_id(msg: Message) -> None:
            if msg["type"] == "http.response.start":
                status["code"] = msg["status"]
                hdrs = [(k, v) for k, v in msg.get("headers", []) if k.lower() != b"x-request-id"]
                hdrs.append((b"x-request-id", rid.encode("latin-1")))
                msg = {**msg, "headers": hdrs}
            await send(msg)

        try:
            await self.app(scope, limited_receive, send_with_id)
        except Exception:
            status["code"] = 500
            raise
        finally:
            self._finish(scope, status["code"], t0)

    @staticmethod
    async def _authenticate_early(scope: Scope, headers: dict):
        """A 401 response for missing or invalid credentials, else None (principal stored in
        ``scope["zeropose.principal"]`` as (presented key, principal))."""
        presented = presented_key(headers)
        if not presented:
            return problem_response(401, "unauthorized", "an API key is required (Authorization: Bearer <key> or "
                                    "X-API-Key)", headers={"WWW-Authenticate": "Bearer"})
        services = getattr(getattr(scope.get("app"), "state", None), "services", None)
        if services is None:  # starting up: the route answers 503
            return None
        try:
            principal = await run_in_threadpool(services.auth.authenticate, presented)  # a DB read
        except Exception:  # the store is unavailable: the route's own check answers (503 problem)
            return None
        if principal is None:
            return problem_response(401, "invalid_api_key", "the API key is unknown, revoked or malformed",
                                    headers={"WWW-Authenticate": "Bearer"})
        scope["zeropose.principal"] = (presented, principal)
        return None

    def _finish(self, scope: Scope, status: int, t0: float) -> None:
        dt = time.perf_counter() - t0
        route = scope.get("route")
        route_path = getattr(route, "path", None) or "unmatched"
        metrics: Metrics | None = self._metrics()
        if metrics is not None:
            metrics.http_latency.labels(scope.get("method", ""), route_path, str(status)).observe(dt)
        if route_path not in ("/healthz", "/metrics"):
            access_log.info(
                "request", extra={"method": scope.get("method"), "path": scope.get("path"), "route": route_path,
                                  "status": status, "duration_ms": round(dt * 1000, 2)},
            )

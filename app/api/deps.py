"""FastAPI dependencies: the service container and role-checked API keys."""

from __future__ import annotations

from typing import Callable

from fastapi import Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from app.problems import ProblemError
from app.services.auth import Principal
from app.services.container import Services

_bearer = HTTPBearer(auto_error=False, scheme_name="bearer", description="Authorization: Bearer <API key>")
_api_key = APIKeyHeader(name="X-API-Key", auto_error=False, scheme_name="apiKey", description="X-API-Key: <API key>")


def get_services(request: Request) -> Services:
    services = getattr(request.app.state, "services", None)
    if services is None:
        raise ProblemError(503, "not_ready", "the service is starting", headers={"Retry-After": "2"})
    return services


def require(*roles: str) -> Callable[..., Principal]:
    """A dependency admitting keys that have any of ``roles`` (admin has all)."""

    def dependency(
        request: Request,
        bearer: HTTPAuthorizationCredentials | None = Security(_bearer),
        api_key: str | None = Security(_api_key),
    ) -> Principal:
        presented = api_key or (bearer.credentials if bearer is not None else None)
        if not presented:
            raise ProblemError(401, "unauthorized", "an API key is required (Authorization: Bearer <key> or X-API-Key)",
                               headers={"WWW-Authenticate": "Bearer"})
        early = request.scope.get("zeropose.principal")  # checked by the middleware before the body
        if early is not None and early[0] == presented:
            principal = early[1]
        else:
            principal = get_services(request).auth.authenticate(presented)
        if principal is None:
            raise ProblemError(401, "invalid_api_key", "the API key is unknown, revoked or malformed",
                               headers={"WWW-Authenticate": "Bearer"})
        if not any(principal.has(r) for r in roles):
            raise ProblemError(403, "forbidden", f"this key lacks the role {' or '.join(roles)}")
        request.state.principal = principal
        return principal

    dependency.__name__ = f"require_{'_or_'.join(roles)}"
    return dependency

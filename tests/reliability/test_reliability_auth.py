"""Nobody let in: every route (enumerated from the app) but health and docs needs a key, roles
are enforced on every route, secrets are compared in constant time and never appear in logs
or error bodies, and uploads cannot escape the blob folder."""

from __future__ import annotations

import asyncio
import hmac
import io
import json
import logging
import re

import pytest
from fastapi.routing import APIRoute, iter_route_contexts
from starlette.routing import Route

from app.blobs.base import validate_blob_key
from app.logging import JsonFormatter
from rel_app import make_keys, make_settings, running_app
from svc_helpers import assert_problem, auth, box_ply

PUBLIC = {"/healthz", "/readyz", "/metrics"}
ROLES = ("onboard", "estimate", "admin")


@pytest.fixture(scope="module")
def app_keys(tmp_path_factory):
    settings = make_settings(tmp_path_factory.mktemp("auth"), job_workers=0, log_level="DEBUG")
    with running_app(settings, raise_server_exceptions=False) as client:
        yield client, make_keys(client)


def _doc_paths(app) -> set[str]:
    return {p for p in (app.openapi_url, app.docs_url, app.redoc_url, app.swagger_ui_oauth2_redirect_url) if p}


def _concrete(path: str) -> str:
    return re.sub(r"\{(\w+)(:\w+)?\}", lambda m: "1" if m.group(1) == "k" else f"{m.group(1)}_x", path)


def _declared_roles(route: APIRoute) -> set[str] | None:
    names = [getattr(d.call, "__name__", "") for d in route.dependant.dependencies]
    req = [n for n in names if n.startswith("require_")]
    assert len(req) <= 1, (route.path, req)
    return set(req[0][len("require_"):].split("_or_")) if req else None


def _routes(app) -> list[tuple[str, str, set[str] | None]]:
    """(method, path, roles) of every API route (routers included); any other route must be a
    docs page."""
    out = []
    for ctx in iter_route_contexts(app.routes):
        route = ctx.original_route
        if isinstance(route, APIRoute):
            for m in sorted(ctx.methods):
                out.append((m, ctx.path, _declared_roles(route)))
        else:
            assert isinstance(route, Route) and ctx.path in _doc_paths(app), f"unexpected route {ctx!r}"
    return out


def _call(client, method: str, path: str, headers: dict | None = None):
    return client.request(method, _concrete(path), headers=headers or {})


def test_every_route_but_health_and_docs_needs_a_key(app_keys):
    client, keys = app_keys
    routes = _routes(client.app)
    assert len(routes) >= 12
    revoked = client.app.state.services.auth.create_key("revoked", ["admin"])
    client.app.state.services.auth.revoke(revoked.key_id)
    wrong_secret = keys["admin"][:-6] + ("000000" if not keys["admin"].endswith("000000") else "111111")
    bad = {"none": {}, "malformed": auth("let-me-in"), "unknown id": auth("zp_" + "0" * 12 + "_" + "0" * 48),
           "wrong secret": auth(wrong_secret), "revoked": auth(revoked.secret_key),
           "wrong scheme": {"Authorization": f"Basic {keys['admin']}"}}
    for method, path, roles in routes:
        if path in PUBLIC:
            assert roles is None
            assert _call(client, method, path).status_code == 200, path
            continue
        assert roles, f"{method} {path} has no role check"
        for what, headers in bad.items():
            r = _call(client, method, path, headers)
            body = assert_problem(r, 401)
            assert body["code"] in ("unauthorized", "invalid_api_key") and r.headers["www-authenticate"] == "Bearer", \
                (method, path, what)
    for p in _doc_paths(client.app):  # public documentation only: the API description, no data
        assert client.get(p).status_code == 200


def test_a_key_for_one_role_cannot_use_another_roles_routes(app_keys):
    client, keys = app_keys
    allowed: dict[str, set[tuple[str, str]]] = {r: set() for r in ROLES}
    for method, path, roles in _routes(client.app):
        if roles is None:
            continue
        for role in ROLES:
            for header in ("bearer", "x-api-key"):
                r = _call(client, method, path, auth(keys[role], header))
                if role == "admin" or role in roles:
                    assert r.status_code not in (401, 403), (role, method, path, r.text)
                    allowed[role].add((method, path))
                else:
                    assert_problem(r, 403, "forbidden")
    # the policy, independently of the declarations: estimate keys only read and estimate;
    # onboard keys never estimate or manage jobs; admin can do everything
    assert all(m == "GET" or p == "/v1/estimate" for m, p in allowed["estimate"])
    assert ("POST", "/v1/estimate") in allowed["estimate"] and ("POST", "/v1/estimate") not in allowed["onboard"]
    assert not any(p.startswith("/v1/jobs") and (m != "GET" or p == "/v1/jobs") for m, p in allowed["onboard"])
    assert ("POST", "/v1/objects") in allowed["onboard"] and ("POST", "/v1/objects") not in allowed["estimate"]
    assert allowed["admin"] >= allowed["onboard"] | allowed["estimate"]


def test_secrets_are_compared_in_constant_time(app_keys, monkeypatch):
    client, keys = app_keys
    svc = client.app.state.services.auth
    calls: list[tuple[int, int]] = []
    real = hmac.compare_digest

    def spy(a, b):
        calls.append((len(a), len(b)))
        return real(a, b)

    monkeypatch.setattr(hmac, "compare_digest", spy)
    good = keys["onboard"]
    cases = {"good": good, "wrong secret": good[:-1] + ("0" if good[-1] != "0" else "1"),
             "unknown id": "zp_" + "f" * 12 + "_" + good.split("_")[2]}
    for what, key in cases.items():
        calls.clear()
        principal = svc.authenticate(key)
        assert (principal is not None) == (what == "good")
        assert calls == [(64, 64)], (what, calls)  # one digest comparison, same work for an unknown id


def test_keys_never_appear_in_logs_or_error_bodies(app_keys):
    client, keys = app_keys
    key = keys["admin"]
    secret = key.split("_")[2]
    lines: list[str] = []

    class Capture(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            lines.append(self.format(record))

    handler = Capture(logging.DEBUG)
    handler.setFormatter(JsonFormatter())
    root = logging.getLogger()
    old_level = root.level
    root.addHandler(handler)
    root.setLevel(logging.DEBUG)
    try:
        responses = [
            client.get("/v1/objects", headers=auth(key)),
            client.get("/v1/objects", headers=auth(key[:-1] + "x")),  # malformed
            client.get("/v1/objects", headers=auth(key[:-1] + ("0" if key[-1] != "0" else "1"))),  # wrong secret
            client.get("/v1/objects", headers=auth(key, "x-api-key")),
            client.get(f"/v1/objects?name={key}", headers=auth(key)),
            client.get(f"/v1/objects/{key}", headers=auth(key)),  # a key pasted into the path: 404
            client.get(f"/v1/jobs/{key}", headers=auth(key)),
            client.get("/v1/objects", headers={**auth(key), "X-Request-ID": key}),  # a key sent as the request id
            client.post("/v1/estimate", headers=auth(key), files={"rgb": ("a.png", b"x"), "depth": ("d.png", b"x")},
                        data={"params": '{"K": [1,0,0,0,1,0,0,0,1], "depth_scale": 1, "object_ids": ["%s"]}' % key}),
            client.post("/v1/objects", headers=auth(key), files={"file": ("m.ply", b"junk")}, data={"options": key}),
            client.get(f"/v1/{key}"),  # no such route
        ]
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
    assert [r.status_code for r in responses][:5] == [200, 401, 401, 200, 200]
    assert all(r.status_code < 500 for r in responses), [r.status_code for r in responses]
    for r in responses:
        assert secret not in r.text, r.text
        assert all(secret not in v for v in r.headers.values()), r.headers
    assert lines and any('"logger": "app.access"' in ln for ln in lines)
    leaked = [ln for ln in lines if secret in ln]
    assert not leaked, leaked


EVIL_NAMES = ["../../../../tmp/evil.ply", "..\\..\\evil.ply", "/etc/cron.d/evil.ply", "sources/../../x.ply",
              "a/b/../../../c.ply", "....//....//evil.ply", "%2e%2e%2fevil.ply", "evil.ply\x00.png", "évil ☃.ply",
              "model.ply/../../../../x", ".ply", "templates/00000000000000000000000000000000.npz"]


@pytest.mark.parametrize("evil", EVIL_NAMES)
def test_uploaded_file_names_cannot_escape_the_blob_folder(app_keys, evil):
    client, keys = app_keys
    services = client.app.state.services
    root = services.blobs.root
    outside_before = {p for p in root.parent.parent.rglob("*") if root not in p.parents}
    r = client.post("/v1/objects", headers=auth(keys["onboard"]),
                    files={"file": (evil, io.BytesIO(box_ply(seed=hash(evil) % 1000)))}, data={"name": "evil"})
    assert r.status_code in (200, 202, 422), r.text
    for f in root.rglob("*"):
        if f.is_file():
            validate_blob_key(f.relative_to(root).as_posix())  # only generated keys live here
    outside_after = {p for p in root.parent.parent.rglob("*") if root not in p.parents}
    new = {p for p in outside_after - outside_before if not p.name.startswith("zeropose.db")}
    assert not new, new
    if r.status_code in (200, 202):
        stored = r.json()["object"]
        assert stored.get("file_name") is None or ("/" not in stored["file_name"] and "\\" not in stored["file_name"]
                                                   or stored["file_name"] == evil.rsplit("/", 1)[-1])
        assert client.delete(f"/v1/objects/{stored['id']}", headers=auth(keys["onboard"])).status_code == 204


@pytest.mark.parametrize("bad_id", ["..", "../..", "..%2F..%2Fetc%2Fpasswd", "%2e%2e", "obj_x%00", "obj_" + "a" * 80])
def test_ids_cannot_reach_the_file_system(app_keys, bad_id):
    client, keys = app_keys
    h = auth(keys["admin"])
    for method, path in (("GET", f"/v1/objects/{bad_id}"), ("DELETE", f"/v1/objects/{bad_id}"),
                         ("GET", f"/v1/objects/{bad_id}/templates/0.png"), ("GET", f"/v1/jobs/{bad_id}"),
                         ("POST", f"/v1/jobs/{bad_id}/retry")):
        r = client.request(method, path, headers=h)
        assert r.status_code in (404, 405, 422), (method, path, r.status_code, r.text)
        assert r.headers["content-type"].startswith("application/problem+json")


def _post_unread(client, path: str, headers: list[tuple[bytes, bytes]]) -> tuple[list, list]:
    """POST ``path`` straight through the ASGI app with a 50 MB multipart body on offer; returns
    (messages sent back, receive calls made): no receive call means not a byte was read."""
    received, sent = [], []

    async def receive():
        received.append(1)
        return {"type": "http.request", "body": b"x" * 65536, "more_body": True}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST", "scheme": "http",
             "path": path, "raw_path": path.encode(), "root_path": "", "query_string": b"",
             "headers": [(b"content-type", b"multipart/form-data; boundary=zp"), (b"content-length", b"50000000"),
                         *headers],
             "client": ("127.0.0.1", 5000), "server": ("127.0.0.1", 80)}
    asyncio.run(client.app(scope, receive, send))
    return sent, received


@pytest.mark.parametrize("path", ["/v1/objects", "/v1/estimate", "/v1/jobs/job_x/retry"])
def test_a_body_without_credentials_is_refused_before_it_is_read(app_keys, path):
    client, _ = app_keys
    sent, received = _post_unread(client, path, [])
    assert sent[0]["type"] == "http.response.start" and sent[0]["status"] == 401
    assert received == []  # not one byte of the 50 MB body was read


@pytest.mark.parametrize("header", [(b"x-api-key", b"zp_000000000000_" + b"0" * 48), (b"authorization", b"Bearer not-a-key")])
def test_a_body_with_a_wrong_key_is_refused_before_it_is_read(app_keys, header):
    client, _ = app_keys
    sent, received = _post_unread(client, "/v1/objects", [header])
    assert sent[0]["type"] == "http.response.start" and sent[0]["status"] == 401
    body = json.loads(b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body"))
    assert body["code"] == "invalid_api_key"
    assert received == []  # the upload was never read

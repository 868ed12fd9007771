"""Schemathesis against ``openapi.yaml``, in process (ASGI), on every operation: schema-valid
and schema-violating requests, with an admin key and without a key. Never a 5xx, every error
an RFC 9457 problem, nothing but a 401 (or no such route) without a key, no request slower
than the request timeout."""

from __future__ import annotations

import collections
import time
from pathlib import Path

import pytest
import schemathesis
import yaml
from hypothesis import HealthCheck, given, settings
from schemathesis.generation.modes import GenerationMode

from rel_app import make_keys, make_settings, running_app

ROOT = Path(__file__).resolve().parents[2]
PUBLIC = {"/healthz", "/readyz", "/metrics"}
EXAMPLES = 25  # per operation, mode and auth
TIMEOUT_S = 30.0
COUNTS: collections.Counter = collections.Counter()


def _without_lifespan(app):
    """The app for schemathesis: the test's own client runs the lifespan (services, keys)."""

    async def asgi(scope, receive, send):
        if scope["type"] == "lifespan":
            raise RuntimeError("lifespan is run by the test client")  # = "no lifespan support"
        await app(scope, receive, send)

    return asgi


@pytest.fixture(scope="module")
def fuzz_app(tmp_path_factory):
    s = make_settings(tmp_path_factory.mktemp("fuzzapi"), job_workers=0, max_upload_mb=2.0, max_faces=20_000,
                      max_image_pixels=640 * 480, request_timeout_s=TIMEOUT_S)
    with running_app(s, raise_server_exceptions=False) as client:
        keys = make_keys(client)
        schema = schemathesis.openapi.from_path(ROOT / "openapi.yaml")
        schema.app = _without_lifespan(client.app)
        yield schema, keys
    print("\nschemathesis responses by (operation, auth, status):")
    for k, v in sorted(COUNTS.items()):
        print(f"  {k}: {v}")


def _cases() -> list:
    """(operation label, mode): schema-violating requests only where there is an input to break."""
    doc = yaml.safe_load((ROOT / "openapi.yaml").read_text())
    out = []
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            label = f"{method.upper()} {path}"
            out.append(pytest.param(label, GenerationMode.POSITIVE, id=f"{label}-valid"))
            if op.get("parameters") or op.get("requestBody"):
                out.append(pytest.param(label, GenerationMode.NEGATIVE, id=f"{label}-invalid"))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("with_key", [True, False], ids=["admin-key", "no-key"])
@pytest.mark.parametrize("label, mode", _cases())
def test_schemathesis_no_5xx(fuzz_app, label, mode, with_key):
    schema, keys = fuzz_app
    op = next(r.ok() for r in schema.get_all_operations() if r.ok().label == label)
    auth = {"Authorization": f"Bearer {keys['admin']}"} if with_key else {}

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(case=op.as_strategy(generation_mode=mode))
    def run(case):
        if case.headers:
            for h in [h for h in case.headers if h.lower() in ("authorization", "x-api-key")]:
                del case.headers[h]
        t0 = time.monotonic()
        r = case.call(headers=auth, timeout=TIMEOUT_S + 5)
        took = time.monotonic() - t0
        COUNTS[(label, "key" if with_key else "no key", r.status_code)] += 1
        assert r.status_code < 500, f"{label}: {r.status_code} {r.text[:500]}"
        assert took < TIMEOUT_S, f"{label}: {took:.1f} s"
        if r.status_code >= 400:
            ctype = r.headers.get("content-type") or [""]
            assert ctype[0].startswith("application/problem+json"), (label, r.headers)
            body = r.json()
            assert body["status"] == r.status_code and body["code"] and body["request_id"]
        if not with_key and op.path not in PUBLIC:
            assert r.status_code in (401, 404, 405, 413), f"{label} without a key: {r.status_code} {r.text[:300]}"

    run()

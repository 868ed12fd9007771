"""openapi.yaml at the repo root must equal what the app generates."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]


def _gen():
    spec = importlib.util.spec_from_file_location("gen_openapi", ROOT / "scripts" / "gen_openapi.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_openapi_yaml_has_not_drifted():
    generated = _gen().render_openapi()
    committed = (ROOT / "openapi.yaml").read_text()
    assert committed == generated, "openapi.yaml is stale: run `python scripts/gen_openapi.py`"


def test_every_error_response_is_a_problem():
    doc = yaml.safe_load((ROOT / "openapi.yaml").read_text())
    assert doc["openapi"].startswith("3.1")
    assert {"/v1/objects", "/v1/objects/{object_id}", "/v1/objects/{object_id}/templates/{k}.png", "/v1/jobs",
            "/v1/jobs/{job_id}", "/v1/jobs/{job_id}/cancel", "/v1/jobs/{job_id}/retry", "/v1/estimate", "/healthz",
            "/readyz", "/metrics"} <= set(doc["paths"])
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            for code, resp in op["responses"].items():
                if code[0] in "45":
                    assert list(resp["content"]) == ["application/problem+json"], (path, method, code)
                    assert resp["content"]["application/problem+json"]["schema"]["$ref"].endswith("/Problem")
    problem = doc["components"]["schemas"]["Problem"]
    assert {"type", "title", "status", "detail", "code", "field", "request_id"} <= set(problem["properties"])
    assert {"bearer", "apiKey"} <= set(doc["components"]["securitySchemes"])

"""A backend raising inside /v1/estimate: a typed 500 problem with the request id, the error
logged with that id, the estimator back in the pool, and the next request served."""

from __future__ import annotations

import json
import logging

import pytest

import zeropose.pipeline
from app.logging import get_request_id
from rel_app import make_keys, make_settings, running_app
from svc_helpers import CRACKER_PLY, POSECNN, assert_problem, box_ply, estimate, upload, wait_job, ycbv_frame


@pytest.fixture(scope="module")
def ready(tmp_path_factory):
    settings = make_settings(tmp_path_factory.mktemp("backend"), pool_size=1, queue_size=1)
    with running_app(settings, raise_server_exceptions=False) as client:
        keys = make_keys(client)
        data = CRACKER_PLY.read_bytes() if CRACKER_PLY.exists() else box_ply()
        r = upload(client, keys["onboard"], data, name="cracker", file_name="obj_000002.ply")
        assert wait_job(client, keys["onboard"], r.json()["job"]["id"])["status"] == "succeeded"
        yield client, keys


@pytest.mark.skipif(not POSECNN.exists(), reason="real YCB-V frames not present")
def test_backend_error_is_a_typed_500_and_the_pool_stays_healthy(ready, monkeypatch, caplog):
    client, keys = ready
    rgb, depth, K = ycbv_frame(1, scale=4)
    params = {"K": K, "depth_scale": 0.1, "options": {"max_instances": 1}}
    pool = client.app.state.services.pool
    original = zeropose.pipeline.Estimator.estimate
    failures = {"left": pool.size + pool.queue_size + 2}  # more failures than the pool admits at once

    def flaky(self, *args, **kwargs):
        if failures["left"] > 0:
            failures["left"] -= 1
            raise RuntimeError("CUDA error: an illegal memory access was encountered (internal detail)")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(zeropose.pipeline.Estimator, "estimate", flaky)
    n = failures["left"]
    seen: list[str | None] = []  # the request id current when each error was logged

    class Ids(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            if record.getMessage().startswith("estimation failed"):
                seen.append(get_request_id())

    ids = Ids()
    logging.getLogger("app.estimate").addHandler(ids)
    with caplog.at_level(logging.ERROR, logger="app.estimate"):
        for i in range(n):
            rid = f"req-fail-{i}"
            r = client.post("/v1/estimate", headers={"Authorization": f"Bearer {keys['estimate']}", "X-Request-ID": rid},
                            files={"rgb": ("rgb.png", rgb), "depth": ("d.png", depth)},
                            data={"params": json.dumps(params)})
            body = assert_problem(r, 500, "estimation_failed")
            assert body["request_id"] == rid and "illegal memory" not in r.text and "Traceback" not in r.text
    logging.getLogger("app.estimate").removeHandler(ids)
    logged = [rec for rec in caplog.records if rec.getMessage().startswith("estimation failed")]
    assert len(logged) == n and all(rec.exc_info for rec in logged)  # the traceback is in the log, not the body
    assert seen == [f"req-fail-{i}" for i in range(n)]
    assert pool.busy == 0 and pool.waiting == 0  # every estimator went back; no admission slot leaked
    ok = estimate(client, keys["estimate"], rgb, depth, params)
    assert ok.status_code == 200, ok.text
    assert client.get("/readyz").status_code == 200

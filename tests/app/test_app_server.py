"""End to end: the real server process (`python -m app.cli serve`) driven over HTTP with httpx,
and the example client run against it."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from svc_helpers import POSECNN, box_ply, ycbv_frame

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def server(tmp_path):
    port = _free_port()
    env = {**os.environ, "ZEROPOSE_DATA_DIR": str(tmp_path / "data"), "ZEROPOSE_DEFAULT_NUM_TEMPLATES": "6",
           "ZEROPOSE_LOG_LEVEL": "INFO", "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "osmesa")}
    out, err = (tmp_path / "stdout.txt").open("w+"), (tmp_path / "stderr.txt").open("w+")
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port)], cwd=tmp_path, env=env,
                            stdout=out, stderr=err)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while True:
        assert proc.poll() is None, (tmp_path / "stderr.txt").read_text()[-3000:]
        try:
            if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                break
        except httpx.TransportError:
            pass
        assert time.monotonic() < deadline, "server did not start"
        time.sleep(0.2)
    m = re.search(r"admin API key \(shown once\): (zp_\S+)", (tmp_path / "stdout.txt").read_text())
    assert m, (tmp_path / "stdout.txt").read_text()
    try:
        yield base, m.group(1), proc, tmp_path
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
        out.close()
        err.close()


@pytest.mark.skipif(not POSECNN.exists(), reason="real YCB-V frames not present")
def test_server_end_to_end(server):
    base, key, proc, tmp = server
    with httpx.Client(base_url=base, timeout=60) as http:
        assert http.get("/readyz").json()["status"] == "ready"
        r = http.get("/v1/objects")
        assert r.status_code == 401 and r.headers["content-type"].startswith("application/problem+json")
        assert r.json()["request_id"] == r.headers["x-request-id"]

    mesh = tmp / "box.ply"
    mesh.write_bytes(box_ply(seed=41))
    rgb, depth, K = ycbv_frame(3, scale=2)
    (tmp / "rgb.png").write_bytes(rgb)
    (tmp / "depth.png").write_bytes(depth)
    overlay = tmp / "overlay.png"
    flatK = ",".join(str(v) for row in K for v in row)
    res = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "client.py"), "--url", base, "--key", key, "--mesh", str(mesh),
         "--num-templates", "6", "--rgb", str(tmp / "rgb.png"), "--depth", str(tmp / "depth.png"), "--K", flatK,
         "--depth-scale", "0.1", "--max-instances", "3", "--out", str(overlay)],
        capture_output=True, text=True, timeout=300,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert "overlay written" in res.stdout and overlay.stat().st_size > 1000
    assert overlay.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    with httpx.Client(base_url=base, timeout=60, headers={"X-API-Key": key}) as http:
        objs = http.get("/v1/objects").json()
        assert objs["total"] == 1 and objs["items"][0]["status"] == "ready"
        metrics = http.get("/metrics").text
        assert 'route="/v1/estimate"' in metrics and "zeropose_pipeline_stage_seconds_bucket" in metrics

    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) in (0, -signal.SIGTERM)  # uvicorn re-raises the signal after a graceful shutdown
    logs = [json.loads(line) for line in (tmp / "stderr.txt").read_text().splitlines() if line.startswith("{")]
    assert any(rec.get("msg") == "service stopped" for rec in logs)  # the lifespan shut down cleanly
    access = [rec for rec in logs if rec.get("logger") == "app.access"]
    assert access and all(rec.get("request_id") for rec in access)
    assert any(rec.get("route") == "/v1/estimate" and rec.get("status") == 200 for rec in access)
    all_output = (tmp / "stderr.txt").read_text() + "".join(json.dumps(rec) for rec in logs)
    assert key not in all_output and key.split("_")[2] not in all_output

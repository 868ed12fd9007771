"""Shared helpers of the service tests (no fixtures here; see conftest.py)."""

from __future__ import annotations

import io
import json
import time
from pathlib import Path

import numpy as np
from PIL import Image

REAL = Path("/work/shared/data/real")
CRACKER_PLY = REAL / "meshes/ycbv/obj_000002.ply"
POSECNN = REAL / "ycbv-frames-no-gt/posecnn"
YCBV_K = [[1066.778, 0.0, 312.9869], [0.0, 1067.487, 241.3109], [0.0, 0.0, 1.0]]
PROBLEM_KEYS = {"type", "title", "status", "detail", "code", "request_id"}


def box_ply(extents=(80.0, 50.0, 30.0), seed: int = 0) -> bytes:
    """A small box PLY (mm) with random vertex colours; ``seed`` changes the colours (and the bytes)."""
    import trimesh

    mesh = trimesh.creation.box(extents=extents)
    rng = np.random.default_rng(seed)
    mesh = mesh.subdivide().subdivide()
    colors = np.concatenate([rng.integers(0, 256, (len(mesh.vertices), 3)), np.full((len(mesh.vertices), 1), 255)], 1)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=colors.astype(np.uint8))
    return mesh.export(file_type="ply")


def png_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


def ycbv_frame(index: int = 1, scale: int = 1) -> tuple[bytes, bytes, list[list[float]]]:
    """A real YCB-V frame (rgb PNG, 16-bit depth PNG in 0.1 mm, K), optionally downsampled by ``scale``."""
    rgb = (POSECNN / f"{index:06d}-color.png").read_bytes()
    depth = (POSECNN / f"{index:06d}-depth.png").read_bytes()
    if scale == 1:
        return rgb, depth, YCBV_K
    a = np.asarray(Image.open(io.BytesIO(rgb)).convert("RGB"))[::scale, ::scale]
    d = np.asarray(Image.open(io.BytesIO(depth)))[::scale, ::scale].astype(np.uint16)
    K = [[YCBV_K[0][0] / scale, 0.0, YCBV_K[0][2] / scale], [0.0, YCBV_K[1][1] / scale, YCBV_K[1][2] / scale],
         [0.0, 0.0, 1.0]]
    return png_bytes(np.ascontiguousarray(a)), png_bytes(np.ascontiguousarray(d)), K


def auth(key: str, header: str = "bearer") -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"} if header == "bearer" else {"X-API-Key": key}


def assert_problem(resp, status: int, code: str | None = None, field: str | None = None) -> dict:
    """The response is an RFC 9457 problem with this status (and code / field)."""
    assert resp.status_code == status, resp.text
    assert resp.headers["content-type"].startswith("application/problem+json"), resp.headers["content-type"]
    body = resp.json()
    assert PROBLEM_KEYS <= set(body), body
    assert body["status"] == status
    assert body["type"] == f"urn:zeropose:problem:{body['code']}"
    assert body["request_id"] == resp.headers["x-request-id"]
    assert "Traceback" not in resp.text
    if code is not None:
        assert body["code"] == code, body
    if field is not None:
        assert body.get("field") == field, body
    return body


def upload(client, key: str, data: bytes, name: str = "obj", file_name: str = "model.ply", **form) -> "object":
    fields = {"name": name}
    for k, v in form.items():
        fields[k] = json.dumps(v) if isinstance(v, dict) else v
    return client.post("/v1/objects", headers=auth(key), files={"file": (file_name, data)}, data=fields)


def wait_job(client, key: str, job_id: str, timeout: float = 120.0, until=("succeeded", "failed", "cancelled")) -> dict:
    t0 = time.monotonic()
    while True:
        r = client.get(f"/v1/jobs/{job_id}", headers=auth(key))
        assert r.status_code == 200, r.text
        job = r.json()
        if job["status"] in until:
            return job
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"job {job_id} still {job['status']} after {timeout} s: {job}")
        time.sleep(0.1)


def estimate(client, key: str, rgb: bytes, depth: bytes, params: dict, overlay: bool = False, depth_name="d.png"):
    url = "/v1/estimate" + ("?overlay=true" if overlay else "")
    return client.post(url, headers=auth(key), files={"rgb": ("rgb.png", rgb), "depth": (depth_name, depth)},
                       data={"params": json.dumps(params)})

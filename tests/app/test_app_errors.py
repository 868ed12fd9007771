"""Every error path answers an RFC 9457 problem naming the code and the field."""

from __future__ import annotations

import io
import json
import struct
import zlib

import numpy as np
import pytest

from svc_helpers import assert_problem, auth, box_ply, estimate, png_bytes, upload

K = [[500.0, 0.0, 160.0], [0.0, 500.0, 120.0], [0.0, 0.0, 1.0]]


def _frame(h: int = 240, w: int = 320) -> tuple[bytes, bytes]:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    depth = np.full((h, w), 8000, np.uint16)  # 800 mm at depth_scale 0.1
    return png_bytes(rgb), png_bytes(depth)


def _estimate_params(**kw) -> dict:
    return {"K": K, "depth_scale": 0.1, **kw}


# -- auth ----------------------------------------------------------------------------------------
def test_missing_and_wrong_keys_are_401(idle_app):
    client, keys = idle_app
    body = assert_problem(client.get("/v1/objects"), 401, "unauthorized")
    assert "key" in body["detail"]
    assert client.get("/v1/objects").headers["www-authenticate"] == "Bearer"
    assert_problem(client.get("/v1/objects", headers=auth("zp_000000000000_" + "0" * 48)), 401, "invalid_api_key")
    assert_problem(client.get("/v1/objects", headers=auth("not-a-key")), 401, "invalid_api_key")
    wrong_secret = keys["onboard"][:-4] + ("0000" if not keys["onboard"].endswith("0000") else "1111")
    assert_problem(client.get("/v1/objects", headers=auth(wrong_secret)), 401, "invalid_api_key")
    assert client.get("/v1/objects", headers=auth(keys["onboard"], "x-api-key")).status_code == 200


def test_roles_are_enforced_with_403(idle_app):
    client, keys = idle_app
    assert_problem(upload(client, keys["estimate"], box_ply()), 403, "forbidden")
    assert_problem(client.get("/v1/jobs", headers=auth(keys["onboard"])), 403, "forbidden")
    assert_problem(estimate(client, keys["onboard"], *_frame(), _estimate_params()), 403, "forbidden")
    assert client.get("/v1/jobs", headers=auth(keys["admin"])).status_code == 200  # admin implies all roles
    assert client.get("/v1/objects", headers=auth(keys["admin"])).status_code == 200


def test_revoked_key_is_401(idle_app):
    client, _ = idle_app
    auth_svc = client.app.state.services.auth
    created = auth_svc.create_key("short-lived", ["onboard"])
    assert client.get("/v1/objects", headers=auth(created.secret_key)).status_code == 200
    assert auth_svc.revoke(created.key_id)
    assert_problem(client.get("/v1/objects", headers=auth(created.secret_key)), 401, "invalid_api_key")


# -- uploads -------------------------------------------------------------------------------------
def _stored_blobs(client) -> list[str]:
    return [k for k, _ in client.app.state.services.blobs.keys()]


def test_bad_mesh_is_422_and_nothing_is_stored(idle_app):
    client, keys = idle_app
    before_blobs = _stored_blobs(client)
    before = client.get("/v1/objects", headers=auth(keys["onboard"])).json()["total"]
    body = assert_problem(upload(client, keys["onboard"], b"ply\nformat ascii 1.0\nelement vertex 3\ngarbage"), 422,
                          field="file")
    assert body["code"] in ("unreadable", "empty", "degenerate")
    assert_problem(upload(client, keys["onboard"], b"\x00" * 100, file_name="model.xyz"), 422, "unknown_format", "file")
    flat = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n" \
           b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    assert_problem(upload(client, keys["onboard"], flat), 422, field="file")
    assert_problem(upload(client, keys["onboard"], b""), 422, "empty_file", "file")
    assert client.get("/v1/objects", headers=auth(keys["onboard"])).json()["total"] == before
    assert _stored_blobs(client) == before_blobs


def test_mesh_over_the_face_limit_is_422_unless_decimated(idle_app):
    import trimesh

    client, keys = idle_app
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=50.0)  # 20480 faces > max_faces 20000
    data = sphere.export(file_type="ply")
    assert_problem(upload(client, keys["onboard"], data, name="sphere"), 422, "too_many_faces", "file")
    r = upload(client, keys["onboard"], data, name="sphere", options={"decimate": True})
    assert r.status_code == 202, r.text
    assert r.json()["object"]["num_faces"] <= 20000


def test_oversize_upload_is_413(idle_app):
    client, keys = idle_app
    big = b"x" * int(2.5 * 1024 * 1024)  # over max_upload_mb=2, under the body limit (+1 MiB)
    assert_problem(upload(client, keys["onboard"], big), 413, "upload_too_large", "file")
    huge = b"x" * int(3.5 * 1024 * 1024)  # over the whole-body limit: refused before parsing
    assert_problem(upload(client, keys["onboard"], huge), 413, "content_too_large")


def test_streamed_oversize_body_is_413(idle_app):
    """No Content-Length (chunked): the limit is enforced while the body streams in."""
    client, keys = idle_app
    boundary = "zpboundary"

    def body():
        yield (f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="a.ply"\r\n'
               "Content-Type: application/octet-stream\r\n\r\n").encode()
        for _ in range(40):
            yield b"x" * 100_000
        yield f"\r\n--{boundary}--\r\n".encode()

    r = client.post("/v1/objects", content=body(), headers={**auth(keys["onboard"]),
                    "Content-Type": f"multipart/form-data; boundary={boundary}"})
    assert_problem(r, 413, "content_too_large")


def test_bad_form_fields_are_422_naming_the_field(idle_app):
    client, keys = idle_app
    data = box_ply(seed=11)
    assert_problem(upload(client, keys["onboard"], data, options={"num_templates": 7}), 422, "invalid_options",
                   "options.num_templates")
    assert_problem(upload(client, keys["onboard"], data, options="{not json"), 422, "invalid_options", "options")
    assert_problem(upload(client, keys["onboard"], data, options={"colour": "red"}), 422, "invalid_options",
                   "options.colour")
    assert_problem(upload(client, keys["onboard"], data, units="furlong"), 422, "validation_error", "units")
    r = client.post("/v1/objects", headers=auth(keys["onboard"]), data={"name": "no file"})
    assert_problem(r, 422, "validation_error", "file")


# -- estimate ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pending_object(idle_app) -> str:
    client, keys = idle_app
    r = upload(client, keys["onboard"], box_ply(seed=3), name="pending box")
    assert r.status_code == 202, r.text
    assert r.json()["object"]["status"] == "pending"
    return r.json()["object"]["id"]


def test_unknown_object_is_404_naming_it(idle_app, pending_object):
    client, keys = idle_app
    body = assert_problem(estimate(client, keys["estimate"], *_frame(), _estimate_params(object_ids=["obj_nope"])),
                          404, "object_not_found", "params.object_ids")
    assert body["objects"] == ["obj_nope"] and "obj_nope" in body["detail"]
    assert_problem(client.get("/v1/objects/obj_nope", headers=auth(keys["onboard"])), 404, "object_not_found")
    assert_problem(client.get("/v1/jobs/job_nope", headers=auth(keys["onboard"])), 404, "job_not_found")


def test_not_ready_object_is_409_naming_it(idle_app, pending_object):
    client, keys = idle_app
    body = assert_problem(estimate(client, keys["estimate"], *_frame(), _estimate_params(object_ids=[pending_object])),
                          409, "object_not_ready", "params.object_ids")
    assert body["objects"] == [pending_object]
    assert_problem(estimate(client, keys["estimate"], *_frame(), _estimate_params()), 409, "no_ready_objects")
    assert_problem(client.get(f"/v1/objects/{pending_object}/templates/0.png", headers=auth(keys["onboard"])), 409,
                   "object_not_ready")


@pytest.mark.parametrize(
    "params, field",
    [
        ({"K": [[5.0, 0, 160], [0, 5.0, 120], [0, 0, 1]], "depth_scale": 0.1}, "params.K"),  # implausible focal length
        ({"K": [[500.0, 0, 900], [0, 500.0, 120], [0, 0, 1]], "depth_scale": 0.1}, "params.K"),  # cx outside image
        ({"K": [500.0, 0, 160, 0, 500.0, 120, 0, 0], "depth_scale": 0.1}, "params.K"),  # 8 values
        ({"K": K, "depth_scale": 100.0}, "params.depth_scale"),  # 80 m median depth
        ({"K": K, "depth_scale": -1}, "params.depth_scale"),
        ({"depth_scale": 0.1}, "params.K"),
        ({"K": K, "options": {"top_k": 0}}, "params.options.top_k"),
        ({"K": K, "options": {"bogus": 1}}, "params.options.bogus"),
        ({"K": K, "options": {"grey_cad_colour": "blue"}}, "params.options.grey_cad_colour"),
        ({"K": K, "options": {"min_depth_fit": 1.5}}, "params.options.min_depth_fit"),
    ],
)
def test_bad_params_are_422_naming_the_field(idle_app, params, field):
    client, keys = idle_app
    assert_problem(estimate(client, keys["estimate"], *_frame(), params), 422, field=field)


def test_params_missing_or_not_json(idle_app):
    client, keys = idle_app
    rgb, depth = _frame()
    h = auth(keys["estimate"])
    r = client.post("/v1/estimate", headers=h, files={"rgb": ("a.png", rgb), "depth": ("d.png", depth)})
    assert_problem(r, 422, "validation_error", "params")
    r = client.post("/v1/estimate", headers=h, files={"rgb": ("a.png", rgb), "depth": ("d.png", depth)},
                    data={"params": "{K: nope"})
    assert_problem(r, 422, "invalid_params", "params")
    r = client.post("/v1/estimate", headers=h, files={"rgb": ("a.png", rgb)}, data={"params": json.dumps(_estimate_params())})
    assert_problem(r, 422, "validation_error", "depth")
    # params as a JSON file part is accepted as well (reaches the object check)
    r = client.post("/v1/estimate", headers=h, files={"rgb": ("a.png", rgb), "depth": ("d.png", depth),
                                                      "params": ("p.json", json.dumps(_estimate_params()).encode(),
                                                                 "application/json")})
    assert r.status_code in (404, 409), r.text


def _bomb_png(w: int, h: int) -> bytes:
    """A tiny PNG declaring w x h grey pixels (all zero): a decompression bomb."""
    raw = zlib.compress(b"".join(b"\x00" + b"\x00" * w for _ in range(h)), 9)

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)) + chunk(b"IDAT", raw) \
        + chunk(b"IEND", b"")


def test_bad_images(idle_app):
    client, keys = idle_app
    rgb, depth = _frame()
    p = _estimate_params()
    e = lambda r, d, **kw: estimate(client, keys["estimate"], r, d, p, **kw)  # noqa: E731
    assert_problem(e(rgb[: len(rgb) // 2], depth), 422, "image_truncated", "rgb")
    assert_problem(e(b"this is not an image", depth), 422, "unsupported_image", "rgb")
    assert_problem(e(rgb, depth[: len(depth) // 2]), 422, "image_truncated", "depth")
    bomb = _bomb_png(3000, 3000)
    assert len(bomb) < 100_000
    assert_problem(e(bomb, depth), 413, "image_too_large", "rgb")
    assert_problem(e(png_bytes(np.zeros((700, 800, 3), np.uint8)), depth), 413, "image_too_large", "rgb")
    assert_problem(e(rgb, png_bytes(np.zeros((240, 320, 3), np.uint8))), 422, "invalid_depth", "depth")
    small_depth = png_bytes(np.full((120, 160), 8000, np.uint16))
    assert_problem(e(rgb, small_depth), 422, "invalid_frame", "depth")
    assert_problem(e(rgb, png_bytes(np.zeros((240, 320), np.uint16))), 422, "invalid_frame", "depth")


def test_bad_npy_depth(idle_app):
    client, keys = idle_app
    rgb, _ = _frame()
    p = _estimate_params()
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    assert_problem(estimate(client, keys["estimate"], rgb, buf.getvalue(), p, depth_name="d.npy"), 422,
                   "invalid_depth", "depth")
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False, "shape": (100000, 100000)})
    bomb = header.getvalue()  # magic + header of a 40 GB array, and no data
    assert bomb[:6] == b"\x93NUMPY" and len(bomb) < 200
    assert_problem(estimate(client, keys["estimate"], rgb, bomb, p, depth_name="d.npy"), 413, "image_too_large", "depth")
    buf = io.BytesIO()
    np.save(buf, np.zeros((240, 320, 2), np.float32))
    assert_problem(estimate(client, keys["estimate"], rgb, buf.getvalue(), p, depth_name="d.npy"), 422,
                   "invalid_depth", "depth")


# -- framework errors ----------------------------------------------------------------------------
def test_framework_errors_are_problems(idle_app):
    client, keys = idle_app
    assert_problem(client.get("/v1/nothing-here"), 404, "not_found")
    assert_problem(client.put("/v1/objects", headers=auth(keys["onboard"])), 405, "method_not_allowed")
    assert_problem(client.get("/v1/objects", headers=auth(keys["onboard"]), params={"limit": 0}), 422,
                   "validation_error", "limit")
    assert_problem(client.get("/v1/jobs", headers=auth(keys["admin"]), params={"status": "weird"}), 422,
                   "validation_error", "status")


def test_unhandled_exception_is_a_500_problem_without_traceback(idle_app):
    client, _ = idle_app

    def boom() -> None:
        raise RuntimeError("secret internal detail")

    if not any(getattr(r, "path", "") == "/test-boom" for r in client.app.routes):
        client.app.add_api_route("/test-boom", boom)
    r = client.get("/test-boom", headers={"X-Request-ID": "req-12345"})
    body = assert_problem(r, 500, "internal_error")
    assert body["request_id"] == "req-12345" and "secret internal detail" not in r.text


def test_request_id_is_echoed_or_generated(idle_app):
    client, _ = idle_app
    assert client.get("/healthz", headers={"X-Request-ID": "abc-1"}).headers["x-request-id"] == "abc-1"
    generated = client.get("/healthz").headers["x-request-id"]
    assert len(generated) == 32 and generated != client.get("/healthz").headers["x-request-id"]
    assert client.get("/healthz", headers={"X-Request-ID": "bad id with spaces"}).headers["x-request-id"] != \
        "bad id with spaces"


def test_readyz_is_a_503_problem_when_not_ready(idle_app, monkeypatch):
    client, _ = idle_app
    assert client.get("/readyz").status_code == 200
    monkeypatch.setattr(client.app.state.services, "started", False)
    body = assert_problem(client.get("/readyz"), 503, "not_ready")
    assert "pool" in body["detail"]


@pytest.mark.parametrize("mode", ["stalled", "trickling"])
def test_a_body_that_does_not_arrive_in_time_is_408(app_factory, mode):
    import asyncio
    import time

    with app_factory(job_workers=0, body_timeout_s=0.3) as (client, keys):
        sent, calls = [], []

        async def receive():
            calls.append(1)
            if len(calls) > 1:
                await asyncio.sleep(3600 if mode == "stalled" else 0.05)
            return {"type": "http.request", "body": b"--zp\r\n" if len(calls) == 1 else b"x" * 100, "more_body": True}

        async def send(message):
            sent.append(message)

        key = keys["onboard"].encode()
        scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST", "scheme": "http",
                 "path": "/v1/objects", "raw_path": b"/v1/objects", "root_path": "", "query_string": b"",
                 "headers": [(b"content-type", b"multipart/form-data; boundary=zp"), (b"content-length", b"100000"),
                             (b"x-api-key", key)],
                 "client": ("127.0.0.1", 5000), "server": ("127.0.0.1", 80)}
        t0 = time.perf_counter()
        asyncio.run(asyncio.wait_for(client.app(scope, receive, send), 10))
        assert time.perf_counter() - t0 < 5
        start = next(m for m in sent if m["type"] == "http.response.start")
        body = json.loads(b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body"))
        assert start["status"] == 408 and body["code"] == "request_timeout" and "body_timeout_s" in body["detail"]
        # a normal request on the same app is unaffected
        assert client.get("/v1/objects", headers=auth(keys["onboard"])).status_code == 200


def test_every_documented_estimate_option_is_a_pipeline_option():
    """Each field of EstimateOptions, at a valid value, is accepted by PipelineConfig (an option
    the API documents but the pipeline does not know would answer 422 to a valid request)."""
    from app.api.schemas import EstimateOptions
    from zeropose.pipeline import PipelineConfig

    valid = {"top_k": 3, "score_threshold": 0.5, "colour_free_threshold": 0.75, "max_instances": 4, "min_depth_fit": 0.6,
             "grey_cad_colour": "match", "id_alternatives": 0}
    assert set(valid) == set(EstimateOptions.model_fields)  # a new option needs a value here
    overrides = EstimateOptions(**valid).overrides()
    cfg = PipelineConfig().with_overrides(**overrides)
    assert {k: getattr(cfg, k) for k in overrides} == valid

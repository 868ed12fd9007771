"""The whole flow on one onboarded object: upload -> job -> object -> templates -> estimate."""

from __future__ import annotations

import base64
import io

import numpy as np
import pytest
from PIL import Image

from svc_helpers import CRACKER_PLY, POSECNN, assert_problem, auth, box_ply, estimate, upload, ycbv_frame


def test_upload_answers_object_and_job(ready_app):
    client, keys, created = ready_app
    obj, job = created["object"], created["job"]
    assert created["created"] is True
    assert obj["id"].startswith("obj_") and job["id"].startswith("job_") and job["object_id"] == obj["id"]
    assert obj["name"] == "cracker" and obj["external_id"] == "PLM-2"
    assert obj["options"]["num_templates"] == 6
    assert obj["units"] == "mm" and obj["diameter_mm"] > 0
    assert obj["models_info"]["diameter"] == pytest.approx(obj["diameter_mm"])


def test_ready_object_has_templates_backend_and_timestamps(ready_app):
    client, keys, created = ready_app
    oid = created["object"]["id"]
    r = client.get(f"/v1/objects/{oid}", headers=auth(keys["estimate"]))
    assert r.status_code == 200, r.text
    obj = r.json()
    assert obj["status"] == "ready" and obj["num_templates"] == 6
    assert obj["visual_backend"]["name"] == "handcrafted" and obj["visual_backend"]["version"]
    assert obj["version"] >= 1 and obj["ready_at"] >= obj["created_at"]
    job = obj["job"]
    assert job["status"] == "succeeded" and job["progress"] == {"done": 6, "total": 6} and job["attempts"] == 1
    assert job["error"] is None and job["timings"]["run_s"] > 0 and job["finished_at"] >= job["started_at"]


def test_same_bytes_and_options_are_idempotent(ready_app):
    client, keys, created = ready_app
    data = CRACKER_PLY.read_bytes() if CRACKER_PLY.exists() else box_ply()
    again = upload(client, keys["onboard"], data, name="other name", file_name="obj_000002.ply",
                   options={"num_templates": 6})
    assert again.status_code == 200, again.text
    body = again.json()
    assert body["created"] is False
    assert body["object"]["id"] == created["object"]["id"] and body["job"]["id"] == created["job"]["id"]
    total = client.get("/v1/objects", headers=auth(keys["onboard"]), params={"external_id": "PLM-2"}).json()["total"]
    assert total == 1


def test_list_filters_and_paging(ready_app):
    client, keys, created = ready_app
    h = auth(keys["onboard"])
    oid = created["object"]["id"]
    assert [o["id"] for o in client.get("/v1/objects", headers=h, params={"name": "cracker"}).json()["items"]] == [oid]
    assert client.get("/v1/objects", headers=h, params={"status": "failed"}).json()["items"] == []
    page = client.get("/v1/objects", headers=h, params={"limit": 1, "offset": 0}).json()
    assert page["limit"] == 1 and len(page["items"]) == 1 and page["total"] >= 1
    assert_problem(client.get("/v1/objects", headers=h, params={"status": "nope"}), 422, "validation_error", "status")


def test_template_png(ready_app):
    client, keys, created = ready_app
    oid = created["object"]["id"]
    r = client.get(f"/v1/objects/{oid}/templates/0.png", headers=auth(keys["onboard"]))
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    im = Image.open(io.BytesIO(r.content))
    assert im.size == (224, 224) and np.asarray(im).std() > 0  # a rendered object, not a blank image
    assert_problem(client.get(f"/v1/objects/{oid}/templates/6.png", headers=auth(keys["onboard"])), 404,
                   "template_not_found")


@pytest.mark.skipif(not POSECNN.exists(), reason="real YCB-V frames not present")
def test_estimate_real_frame_with_overlay(ready_app):
    from zeropose.bop.rle import rle_to_mask

    import zeropose.pipeline as pipeline

    client, keys, created = ready_app
    rgb, depth, K = ycbv_frame(1)
    params = {"K": K, "depth_scale": 0.1, "options": {"max_instances": 5, "top_k": 3}}
    labelled = []
    draw = pipeline.draw_overlay

    def spy(*args, **kwargs):
        labelled.append(kwargs.get("names"))
        return draw(*args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pipeline, "draw_overlay", spy)
        r = estimate(client, keys["estimate"], rgb, depth, params, overlay=True)
    assert labelled == [{created["object"]["id"]: "cracker"}]  # the overlay labels say "cracker", not obj_...
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["object_ids"] == [created["object"]["id"]]  # default: all ready objects
    assert {"discovery", "orientation", "registration", "total", "decode_s", "queue_s"} <= set(body["timings"])
    assert set(body["backends"]) >= {"visual", "proposals"}
    assert len(body["instances"]) <= 5
    for inst in body["instances"]:
        m = rle_to_mask(inst["mask"])
        assert m.shape == (480, 640)
        ys, xs = np.nonzero(m)
        assert inst["bbox"] == [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
        if inst["pose"] is not None:
            T = np.array(inst["pose"]["cam_from_model"])
            R = np.array(inst["pose"]["R"])
            assert np.allclose(T[:3, :3], R) and np.allclose(T[:3, 3], inst["pose"]["t_mm"])
            assert np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) == pytest.approx(1.0, abs=1e-6)
            assert np.allclose(T[3], [0, 0, 0, 1])
            assert 0 <= inst["pose"]["depth_fit"] <= 1 and 0 <= inst["pose"]["template_index"] < 6
    png = base64.b64decode(body["overlay_png_base64"])
    assert Image.open(io.BytesIO(png)).size == (640, 480)

    metrics = client.get("/metrics").text
    assert 'zeropose_pipeline_stage_seconds_count{stage="registration"}' in metrics
    assert 'route="/v1/estimate"' in metrics and "zeropose_pool_size 1.0" in metrics
    assert 'zeropose_jobs{status="succeeded"}' in metrics and "zeropose_job_queue_depth" in metrics


def test_estimate_npy_depth_and_flat_K_give_the_same_frame_checks(ready_app):
    """A float .npy depth in mm and 9 K values are accepted as well (half-size frame for speed)."""
    client, keys, created = ready_app
    if not POSECNN.exists():
        pytest.skip("real YCB-V frames not present")
    rgb, depth_png, K = ycbv_frame(2, scale=2)
    depth_mm = np.asarray(Image.open(io.BytesIO(depth_png)), dtype=np.float32) * 0.1
    buf = io.BytesIO()
    np.save(buf, depth_mm)
    params = {"K": [x for row in K for x in row], "depth_scale": 1.0, "object_ids": [created["object"]["id"]],
              "options": {"max_instances": 2}}
    r = estimate(client, keys["estimate"], rgb, buf.getvalue(), params, depth_name="depth.npy")
    assert r.status_code == 200, r.text
    assert r.json()["overlay_png_base64"] is None
    assert all(i["mask"]["size"] == [240, 320] for i in r.json()["instances"])


def test_readyz_and_healthz(ready_app):
    client, _, _ = ready_app
    assert client.get("/healthz").json() == {"status": "ok"}
    r = client.get("/readyz")
    assert r.status_code == 200 and r.json()["checks"] == {"database": "ok", "blobs": "ok", "pool": "ok"}


def _small_frame() -> tuple[bytes, bytes, list]:
    from svc_helpers import png_bytes

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    depth = np.full((120, 160), 8000, np.uint16)
    return png_bytes(rgb), png_bytes(depth), [[200.0, 0, 80], [0, 200.0, 60], [0, 0, 1]]


def test_full_pool_is_503_with_retry_after(ready_app, monkeypatch):
    client, keys, _ = ready_app
    services = client.app.state.services
    monkeypatch.setattr(services.pool, "queue_size", -services.pool.size)  # no capacity at all
    rgb, depth, K = _small_frame()
    r = estimate(client, keys["estimate"], rgb, depth, {"K": K, "depth_scale": 0.1})
    assert_problem(r, 503, "busy")
    assert r.headers["retry-after"] == str(services.settings.retry_after_s)


def test_slow_estimate_is_504(ready_app, monkeypatch):
    client, keys, _ = ready_app
    services = client.app.state.services
    monkeypatch.setattr(services, "settings", services.settings.model_copy(update={"request_timeout_s": 0.001}))
    rgb, depth, K = _small_frame()
    assert_problem(estimate(client, keys["estimate"], rgb, depth, {"K": K, "depth_scale": 0.1}), 504, "timeout")


def test_untextured_cad_is_flagged_with_the_fix(ready_app):
    import trimesh

    client, keys, _ = ready_app
    grey = trimesh.creation.box(extents=(70.0, 40.0, 25.0)).export(file_type="ply")
    r = upload(client, keys["onboard"], grey, name="grey", file_name="grey.ply", options={"num_templates": 6})
    assert r.status_code == 202, r.text
    obj = r.json()["object"]
    assert obj["has_color"] is False
    assert [w["code"] for w in obj["warnings"]] == ["untextured_cad"]
    assert "dinov2" in obj["warnings"][0]["message"] and "texture" in obj["warnings"][0]["message"]
    coloured = upload(client, keys["onboard"], box_ply(seed=11), name="coloured", file_name="c.ply",
                      options={"num_templates": 6}).json()["object"]
    assert coloured["has_color"] is True and coloured["warnings"] == []
    listed = client.get("/v1/objects", headers=auth(keys["onboard"]), params={"name": "grey"}).json()["items"]
    assert listed[0]["warnings"] == obj["warnings"]

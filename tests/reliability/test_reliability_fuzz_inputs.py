"""Hostile frames and CAD files (rel_inputs): hypothesis-generated and hand-made bombs. Never a
5xx, every error a problem, no request past the timeout, and the process's peak memory stays
bounded (the limits refuse bombs before anything is allocated for them)."""

from __future__ import annotations

import collections
import time

import pytest
from hypothesis import HealthCheck, given, settings

from rel_app import make_keys, make_settings, running_app
from rel_inputs import frames, nasty_meshes, npy_header, png_bomb, png_header_only, random_plys
from rel_memory import peak_mb, reset_peak, rss_mb
from svc_helpers import auth, box_ply, upload, wait_job

TIMEOUT_S = 30.0
PEAK_MB = 300.0  # bound on peak RSS growth over a whole fuzz run
LIMITS = dict(max_upload_mb=2.0, max_faces=20_000, max_image_pixels=640 * 480, request_timeout_s=TIMEOUT_S)
HYP = dict(deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))


def _check(r, took: float, what: str, ok: tuple[int, ...]) -> None:
    assert r.status_code < 500, f"{what}: {r.status_code} {r.text[:400]}"
    assert r.status_code in ok, f"{what}: {r.status_code} {r.text[:400]}"
    assert took < TIMEOUT_S, f"{what}: {took:.1f} s"
    if r.status_code >= 400:
        assert r.headers["content-type"].startswith("application/problem+json"), what
        body = r.json()
        assert body["status"] == r.status_code and body["request_id"] == r.headers["x-request-id"], what


class Memory:
    """Peak RSS growth of this process (which runs the app) over a block."""

    def __enter__(self) -> "Memory":
        self.exact = reset_peak()
        self.before = rss_mb()
        self.peak_before = peak_mb()
        return self

    def __exit__(self, *exc) -> None:
        self.growth = peak_mb() - (self.before if self.exact else self.peak_before)


@pytest.fixture(scope="module")
def frame_app(tmp_path_factory):
    s = make_settings(tmp_path_factory.mktemp("fuzzframes"), **LIMITS)
    with running_app(s, raise_server_exceptions=False) as client:
        keys = make_keys(client)
        r = upload(client, keys["onboard"], box_ply(seed=7), name="target")
        assert wait_job(client, keys["onboard"], r.json()["job"]["id"])["status"] == "succeeded"
        yield client, keys, [r.json()["object"]["id"]]


@pytest.fixture(scope="module")
def mesh_app(tmp_path_factory):
    s = make_settings(tmp_path_factory.mktemp("fuzzmeshes"), job_workers=0, **LIMITS)
    with running_app(s, raise_server_exceptions=False) as client:
        yield client, make_keys(client)


def _post_frame(client, key, rgb, depth, params, depth_name="d.png"):
    t0 = time.monotonic()
    r = client.post("/v1/estimate", headers=auth(key),
                    files={"rgb": ("rgb.png", rgb), "depth": (depth_name, depth)}, data={"params": params})
    return r, time.monotonic() - t0


FRAME_OK = (200, 400, 404, 409, 413, 422)  # 400: a form field over the multipart part limit (1 MB)


def test_frame_bombs_are_refused_without_allocating(frame_app):
    client, keys, ids = frame_app
    import json

    from rel_inputs import encode
    import numpy as np

    good_rgb = encode(np.zeros((48, 64, 3), np.uint8))
    good_depth = encode(np.full((48, 64), 8000, np.uint16))
    params = json.dumps({"K": [64.0, 0, 32, 0, 64.0, 24, 0, 0, 1], "depth_scale": 0.1, "object_ids": ids})
    cases = {
        "rgb 65535x20000 png bomb": (png_bomb(65_535, 20_000, 8, 2), good_depth, "d.png"),
        "rgb header 2^31-1 squared": (png_header_only(2**31 - 1, 2**31 - 1), good_depth, "d.png"),
        "depth 16-bit 20000x20000 bomb": (good_rgb, png_bomb(20_000, 20_000, 16, 0), "d.png"),
        "depth npy header 100000x100000 f4 (40 GB)": (good_rgb, npy_header((100_000, 100_000)), "d.npy"),
        "depth npy header 2^31 x 2^31 f8": (good_rgb, npy_header((2**31, 2**31), "<f8"), "d.npy"),
        "depth npy header 4-D": (good_rgb, npy_header((10**4,) * 4), "d.npy"),
    }
    with Memory() as mem:
        for what, (rgb, depth, name) in cases.items():
            r, took = _post_frame(client, keys["estimate"], rgb, depth, params, name)
            _check(r, took, what, (413, 422))
    assert mem.growth < PEAK_MB, f"peak RSS grew {mem.growth:.0f} MB"


@pytest.mark.slow
def test_hypothesis_frames_never_5xx(frame_app):
    client, keys, ids = frame_app
    counts: collections.Counter = collections.Counter()

    @settings(max_examples=250, **HYP)
    @given(frame=frames(ids))
    def run(frame):
        rgb, depth, params, name = frame
        r, took = _post_frame(client, keys["estimate"], rgb, depth, params, name)
        counts[(r.status_code, r.json().get("code", "ok") if r.status_code >= 400 else "ok")] += 1
        _check(r, took, f"rgb {rgb[:16]!r} depth {depth[:16]!r} params {params[:200]}", FRAME_OK)

    with Memory() as mem:
        run()
    print("\nhypothesis frames by (status, code):", dict(sorted(counts.items())), f"peak +{mem.growth:.0f} MB")
    assert sum(counts.values()) >= 250 and mem.growth < PEAK_MB
    assert counts[(200, "ok")] > 0 and len(counts) > 5  # it reached the pipeline and many distinct errors


MESH_OK = (200, 202, 413, 422)


def test_nasty_meshes_never_5xx(mesh_app):
    client, keys = mesh_app
    statuses = {}
    with Memory() as mem:
        for name, data in nasty_meshes().items():
            t0 = time.monotonic()
            r = upload(client, keys["onboard"], data, name=name, file_name=name)
            _check(r, time.monotonic() - t0, name, MESH_OK)
            statuses[name] = (r.status_code, r.json().get("code") if r.status_code >= 400 else "accepted")
    print("\nnasty meshes:", statuses, f"peak +{mem.growth:.0f} MB")
    assert mem.growth < PEAK_MB, f"peak RSS grew {mem.growth:.0f} MB"
    refused = {"empty.ply", "nan_vertices.ply", "inf_vertices.ply", "out_of_range_faces.ply", "coincident.ply",
               "flat.ply", "huge_coords.ply", "tiny_coords.ply", "zip_bomb.zip", "text_as_glb.glb", "no_extension"}
    assert all(statuses[n][0] == 422 for n in refused), {n: statuses[n] for n in refused}


@pytest.mark.slow
def test_hypothesis_plys_never_5xx(mesh_app):
    client, keys = mesh_app
    counts: collections.Counter = collections.Counter()

    @settings(max_examples=150, **HYP)
    @given(data=random_plys())
    def run(data):
        t0 = time.monotonic()
        r = upload(client, keys["onboard"], data, name="random", file_name="random.ply")
        counts[r.status_code] += 1
        _check(r, time.monotonic() - t0, data[:300].decode(errors="replace"), MESH_OK)

    with Memory() as mem:
        run()
    print("\nhypothesis plys by status:", dict(counts), f"peak +{mem.growth:.0f} MB")
    assert mem.growth < PEAK_MB


@pytest.mark.slow
def test_accepted_junk_meshes_onboard_or_fail_with_a_reason(tmp_path):
    meshes = nasty_meshes()
    with running_app(make_settings(tmp_path / "data", **LIMITS), raise_server_exceptions=False) as client:
        keys = make_keys(client)
        outcomes = {}
        for name in ("triangle_soup.ply", "duplicate_faces.ply", "non_triangles.ply", "obj_junk_indices.obj"):
            r = upload(client, keys["onboard"], meshes[name], name=name, file_name=name)
            if r.status_code != 202:
                outcomes[name] = f"refused {r.json()['code']}"
                continue
            job = wait_job(client, keys["onboard"], r.json()["job"]["id"], timeout=180)
            assert job["status"] in ("succeeded", "failed"), job
            if job["status"] == "failed":
                assert job["error"]["code"] and job["error"]["message"], job
            outcomes[name] = job["status"]
    print("\naccepted junk:", outcomes)
    assert any(v in ("succeeded", "failed") for v in outcomes.values())

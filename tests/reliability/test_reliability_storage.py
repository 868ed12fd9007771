"""Storage that fails for real: the DB's disk full, the blob disk full, the data volume
read-only (see rel_mounts: a size-limited tmpfs and a read-only bind mount; chmod would not
stop root). Every failure is a 503 problem with Retry-After, nothing is half-stored, and the
service recovers on its own when space or write access returns."""

from __future__ import annotations

import pytest
import trimesh

from rel_app import make_keys, make_settings, running_app
from rel_mounts import fill, read_only, tmpfs
from rel_storage import read_db
from svc_helpers import assert_problem, auth, box_ply, upload, wait_job

pytestmark = pytest.mark.slow


def _blob_keys(client) -> set[str]:
    return {k for k, _ in client.app.state.services.blobs.keys()}


def _assert_503(resp, codes: tuple[str, ...]) -> dict:
    body = assert_problem(resp, 503)
    assert body["code"] in codes, body
    assert int(resp.headers["retry-after"]) > 0
    return body


def test_db_disk_full_is_503_then_recovers(tmp_path):
    with tmpfs(tmp_path / "dbfs", 8) as dbfs:
        settings = make_settings(dbfs, blob_dir=tmp_path / "blobs")
        with running_app(settings, raise_server_exceptions=False) as client:
            keys = make_keys(client)
            h = auth(keys["onboard"])
            r = upload(client, keys["onboard"], box_ply(seed=1), name="before")
            a = r.json()["object"]["id"]
            assert wait_job(client, keys["onboard"], r.json()["job"]["id"])["status"] == "succeeded"
            blobs_before = _blob_keys(client)

            filler = fill(dbfs)
            _assert_503(upload(client, keys["onboard"], box_ply(seed=2), name="while full"), ("storage_full",))
            assert _blob_keys(client) == blobs_before  # the blob written before the failed commit is gone
            _assert_503(client.delete(f"/v1/objects/{a}", headers=h), ("storage_full",))
            listed = client.get("/v1/objects", headers=h).json()  # reads keep working
            assert listed["total"] == 1 and listed["items"][0]["status"] == "ready"
            assert client.get(f"/v1/objects/{a}/templates/0.png", headers=h).status_code == 200

            filler.unlink()  # space is back: no restart needed
            r = upload(client, keys["onboard"], box_ply(seed=2), name="after")
            assert r.status_code == 202, r.text
            assert wait_job(client, keys["onboard"], r.json()["job"]["id"])["status"] == "succeeded"
            assert client.delete(f"/v1/objects/{a}", headers=h).status_code == 204
        objs, _ = read_db(dbfs)  # PRAGMA integrity_check is ok
        assert [o.name for o in objs.values()] == ["after"] and all(o.status == "ready" for o in objs.values())


def test_blob_disk_full_fails_the_job_with_the_reason_then_recovers(tmp_path):
    with tmpfs(tmp_path / "blobfs", 4) as blobfs:
        settings = make_settings(tmp_path / "data", blob_dir=blobfs, job_max_attempts=2)
        with running_app(settings, raise_server_exceptions=False) as client:
            keys = make_keys(client)
            filler = fill(blobfs, leave_bytes=96 * 1024)  # room for a small upload, not for templates
            r = upload(client, keys["onboard"], box_ply(seed=3), name="no room for templates")
            assert r.status_code == 202, r.text
            jid = r.json()["job"]["id"]
            job = wait_job(client, keys["onboard"], jid)
            assert job["status"] == "failed" and job["attempts"] == 2, job
            assert job["error"]["code"] == "attempts_exhausted" and "No space left on device" in job["error"]["message"]
            assert not [p for p in blobfs.rglob(".tmp-*")]  # the failed write left nothing behind
            assert {k.split("/")[0] for k in _blob_keys(client)} == {"sources"}
            big = trimesh.creation.icosphere(subdivisions=5, radius=50.0).export(file_type="ply")  # ~390 kB
            _assert_503(upload(client, keys["onboard"], big, name="too big for the space left"), ("storage_full",))
            assert client.get("/v1/objects", headers=auth(keys["onboard"])).json()["total"] == 1

            filler.unlink()
            r = client.post(f"/v1/jobs/{jid}/retry", headers=auth(keys["admin"]))
            assert r.status_code == 202, r.text
            assert wait_job(client, keys["onboard"], jid)["status"] == "succeeded"
            assert upload(client, keys["onboard"], big, name="fits now").status_code == 202


def test_read_only_volume_is_503_then_recovers(tmp_path):
    with tmpfs(tmp_path / "vol", 32) as vol:
        settings = make_settings(vol, job_workers=0)
        with running_app(settings, raise_server_exceptions=False) as client:
            keys = make_keys(client)
            h = auth(keys["onboard"])
            a = upload(client, keys["onboard"], box_ply(seed=4), name="before").json()["object"]["id"]
            # The kernel refuses to make a volume read-only while a file on it is open for
            # writing; close the idle pooled DB connections (the app reopens them on demand).
            client.app.state.services.engine.dispose()
            with read_only(vol):
                codes = ("storage_read_only", "database_unavailable")
                _assert_503(client.get("/v1/objects", headers=h), codes)
                _assert_503(upload(client, keys["onboard"], box_ply(seed=5), name="while ro"), codes)
                _assert_503(client.delete(f"/v1/objects/{a}", headers=h), codes)
                assert client.get("/healthz").status_code == 200
                ready = assert_problem(client.get("/readyz"), 503, "not_ready")
                assert "database" in ready["detail"] or "blobs" in ready["detail"]
            assert client.get("/readyz").status_code == 200  # write access is back: no restart needed
            r = upload(client, keys["onboard"], box_ply(seed=5), name="after")
            assert r.status_code == 202, r.text
            names = {o["name"] for o in client.get("/v1/objects", headers=h).json()["items"]}
            assert names == {"before", "after"}
        objs, _ = read_db(vol)
        assert len(objs) == 2

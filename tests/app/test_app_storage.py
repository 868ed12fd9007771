"""Blob store safety, deletion, and the startup repair of DB <-> blob consistency."""

from __future__ import annotations

import os
import uuid

import pytest

from app.blobs import BlobKeyError, LocalBlobStore, new_blob_key
from app.db.models import CadObject
from svc_helpers import assert_problem, auth, box_ply, upload, wait_job


@pytest.mark.parametrize("key", ["../x.npz", "sources/../../etc/passwd", "/etc/passwd", "sources/abc.npz",
                                 "other/" + "0" * 32 + ".npz", "sources/" + "0" * 32 + ".npz/..", ""])
def test_blob_keys_cannot_escape_the_store(tmp_path, key):
    store = LocalBlobStore(tmp_path / "blobs")
    with pytest.raises(BlobKeyError):
        store.put(key, b"x")
    with pytest.raises(BlobKeyError):
        store.get(key)


def test_blob_round_trip_is_atomic_and_listed(tmp_path):
    store = LocalBlobStore(tmp_path / "blobs")
    keys = [new_blob_key("sources", "ply"), new_blob_key("templates", "npz")]
    for i, k in enumerate(keys):
        store.put(k, bytes([i]) * 1000)
        store.put(k, bytes([i + 1]) * 10)  # overwrite: all or nothing
    assert [store.get(k) for k in keys] == [b"\x01" * 10, b"\x02" * 10]
    assert sorted(k for k, _ in store.keys()) == sorted(keys)
    assert not [p for p in (tmp_path / "blobs").rglob(".tmp-*")]
    assert store.delete(keys[0]) and not store.delete(keys[0]) and not store.exists(keys[0])
    assert new_blob_key("sources", "../../x") .endswith(".bin")  # a bad extension cannot reach the path


def test_delete_removes_blobs_and_invalidates_the_cache(app_factory):
    with app_factory() as (client, keys):
        h = auth(keys["onboard"])
        r = upload(client, keys["onboard"], box_ply(seed=21), name="to delete")
        oid, jid = r.json()["object"]["id"], r.json()["job"]["id"]
        assert wait_job(client, keys["onboard"], jid)["status"] == "succeeded"
        services = client.app.state.services
        stored = [k for k, _ in services.blobs.keys()]
        assert len(stored) == 2 and {k.split("/")[0] for k in stored} == {"sources", "templates"}
        assert client.get(f"/v1/objects/{oid}/templates/1.png", headers=h).status_code == 200
        assert len(services.cache) == 1
        assert client.delete(f"/v1/objects/{oid}", headers=h).status_code == 204
        assert [k for k, _ in services.blobs.keys()] == [] and len(services.cache) == 0
        assert_problem(client.get(f"/v1/objects/{oid}", headers=h), 404, "object_not_found")
        assert_problem(client.get(f"/v1/jobs/{jid}", headers=h), 404, "job_not_found")
        assert_problem(client.delete(f"/v1/objects/{oid}", headers=h), 404, "object_not_found")
        # the same bytes can be uploaded again after a delete: a new object
        again = upload(client, keys["onboard"], box_ply(seed=21), name="to delete")
        assert again.status_code == 202 and again.json()["object"]["id"] != oid


def test_startup_repair(app_factory):
    with app_factory(job_workers=0) as (client, keys):
        a = upload(client, keys["onboard"], box_ply(seed=31), name="templates lost").json()["object"]["id"]
        b = upload(client, keys["onboard"], box_ply(seed=32), name="source lost").json()["object"]["id"]
        services = client.app.state.services
        blob_root = services.blobs.root
        with services.sessions.begin() as s:  # a: "ready" but its template blob is gone
            obj = s.get(CadObject, a)
            obj.status, obj.templates_blob, obj.version = "ready", f"templates/{uuid.uuid4().hex}.npz", 1
            for job in obj.jobs:
                job.status = "succeeded"
            source_b = s.get(CadObject, b).source_blob
    os.remove(blob_root / source_b)
    orphan = new_blob_key("templates", "npz")
    LocalBlobStore(blob_root).put(orphan, b"nobody points at me")
    (blob_root / "sources" / ".tmp-leftover").write_bytes(b"half a write")

    with app_factory(job_workers=1) as (client, keys):
        rep = client.app.state.services.repair
        assert rep.orphan_blobs_removed == [orphan] and rep.temporaries_removed == 1
        assert rep.failed_objects == [b] and len(rep.requeued_jobs) == 1
        h = auth(keys["onboard"])
        job_b = client.get(f"/v1/objects/{b}", headers=h).json()
        assert job_b["status"] == "failed" and job_b["job"]["error"]["code"] == "source_blob_missing"
        job_a = wait_job(client, keys["onboard"], rep.requeued_jobs[0])
        assert job_a["status"] == "succeeded"
        obj_a = client.get(f"/v1/objects/{a}", headers=h).json()
        assert obj_a["status"] == "ready" and obj_a["version"] == 2
        assert client.get(f"/v1/objects/{a}/templates/0.png", headers=h).status_code == 200
        assert not (blob_root / "sources" / ".tmp-leftover").exists()

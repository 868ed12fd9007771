"""kill -9 of the real server in the middle of onboarding (and of an upload), then restart.

One server data folder goes through every crash point in turn (the tests below run in file
order and share it): the server started to recover from one crash is the one armed for the
next (``ZEROPOSE_FAULT_FILE``, see ``app/faults.py``). After each crash, offline: the DB is
intact, the crashed job is still ``running``, nothing half-written is referenced, every ready
object has a complete loadable blob, every earlier object is still there. After the restart:
the startup repair removed what the crash left, the job ran again and the object is ready.
"""

from __future__ import annotations

import signal
import time

import httpx
import pytest

from rel_server import CRASH_ENV, ServerProcess
from rel_storage import blob_files, check_invariants, loads_as_templates, read_db, temporaries
from svc_helpers import box_ply

pytestmark = pytest.mark.slow
KILLED = -signal.SIGKILL


class Lab:
    def __init__(self, tmp) -> None:
        self.fault_file = tmp / "fault-point"
        self.server = ServerProcess(tmp, env={**CRASH_ENV, "ZEROPOSE_FAULT_FILE": str(self.fault_file)})
        self.data = self.server.data_dir
        self.ever_uploaded: set[str] = set()

    def arm(self, point: str) -> None:
        self.fault_file.write_text(point)

    def disarm(self) -> None:
        self.fault_file.unlink(missing_ok=True)

    def http(self) -> httpx.Client:
        return self.server.client(timeout=60)


def _upload(http: httpx.Client, data: bytes, name: str) -> httpx.Response:
    return http.post("/v1/objects", files={"file": ("model.ply", data)}, data={"name": name})


def _wait_job(http: httpx.Client, job_id: str, timeout: float = 180.0) -> dict:
    t0 = time.monotonic()
    while True:
        job = http.get(f"/v1/jobs/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job
        assert time.monotonic() - t0 < timeout, f"job still {job['status']}: {job}"
        time.sleep(0.2)


def _objects(http: httpx.Client) -> dict[str, dict]:
    return {o["id"]: o for o in http.get("/v1/objects", params={"limit": 500}).json()["items"]}


def _repair_record(server: ServerProcess) -> dict:
    recs = [r for r in server.logs() if r.get("msg") == "storage repaired"]
    return recs[0] if recs else {}


def _check_online(lab: Lab) -> dict[str, dict]:
    """Every object ever uploaded is listed; ready ones serve their templates; no temp files,
    no blob that no row points at."""
    with lab.http() as http:
        objs = _objects(http)
        assert lab.ever_uploaded <= set(objs), lab.ever_uploaded - set(objs)
        for oid, o in objs.items():
            if o["status"] == "ready":
                r = http.get(f"/v1/objects/{oid}/templates/0.png")
                assert r.status_code == 200 and r.content[:4] == b"\x89PNG"
    rows = check_invariants(lab.data)
    referenced = {o.source_blob for o in rows.values()} | {o.templates_blob for o in rows.values() if o.templates_blob}
    assert set(blob_files(lab.data)) == referenced
    return objs


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    lab = Lab(tmp_path_factory.mktemp("crash"))
    lab.server.start()
    with lab.http() as http:  # an object that is ready before any crash
        r = _upload(http, box_ply(seed=100), "before-any-crash")
        assert r.status_code == 202, r.text
        assert _wait_job(http, r.json()["job"]["id"])["status"] == "succeeded"
        lab.ever_uploaded.add(r.json()["object"]["id"])
        lab.first_object = r.json()["object"]["id"]
    yield lab
    lab.server.close()


@pytest.mark.parametrize("point", ["render", "embed", "blob_write", "db_commit"])
def test_kill_during_onboarding_then_recover(lab, point):
    seed = {"render": 1, "embed": 2, "blob_write": 3, "db_commit": 4}[point]
    with lab.http() as http:
        lab.arm(point)
        r = _upload(http, box_ply(seed=seed), f"crash-{point}")
        assert r.status_code == 202, r.text
        oid, jid = r.json()["object"]["id"], r.json()["job"]["id"]
        lab.ever_uploaded.add(oid)
    assert lab.server.wait_exit(120) == KILLED
    lab.disarm()

    # -- offline, after the crash ---------------------------------------------------------
    objs, jobs = read_db(lab.data)
    assert objs[oid].status == "onboarding" and objs[oid].templates_blob is None
    assert jobs[jid].status == "running" and jobs[jid].attempts == 1
    assert lab.ever_uploaded <= set(objs)
    check_invariants(lab.data)
    files = blob_files(lab.data)
    referenced = {o.templates_blob for o in objs.values() if o.templates_blob}
    loose = sorted(k for k in files if k.startswith("templates/") and k not in referenced)
    tmps = temporaries(lab.data)
    if point == "blob_write":  # died with half a blob in a temp file, which nobody points at
        assert len(tmps) == 1 and tmps[0].startswith("templates/") and files[tmps[0]].stat().st_size > 0
        assert loose == tmps
    elif point == "db_commit":  # a complete blob was written, the row pointing at it was not
        assert tmps == [] and len(loose) == 1 and loads_as_templates(files[loose[0]]) == 6
    else:  # render, embed: nothing was written yet
        assert tmps == [] and loose == []
    lost_templates = None
    if point == "embed":  # also lose a ready object's templates while the server is down
        lost_templates = objs[lab.first_object].templates_blob
        files[lost_templates].unlink()

    # -- restart ----------------------------------------------------------------------------
    lab.server.start()
    rep = _repair_record(lab.server)
    assert rep.get("temporaries_removed", 0) == (1 if point == "blob_write" else 0)
    assert rep.get("orphan_blobs_removed", 0) == (1 if point == "db_commit" else 0)
    assert rep.get("requeued_jobs", 0) == (1 if lost_templates else 0)
    requeued = [r for r in lab.server.logs() if r.get("msg") == "orphaned job re-queued"]
    assert [r["job_id"] for r in requeued] == [jid]
    with lab.http() as http:
        job = _wait_job(http, jid)
        assert job["status"] == "succeeded" and job["attempts"] == 2, job
        assert http.get(f"/v1/objects/{oid}").json()["status"] == "ready"
        if lost_templates:
            first = http.get(f"/v1/objects/{lab.first_object}").json()
            if first["status"] != "ready":
                _wait_job(http, first["job"]["id"])
                first = http.get(f"/v1/objects/{lab.first_object}").json()
            assert first["status"] == "ready" and first["version"] == 2
    objs_after = _check_online(lab)
    assert all(o["status"] == "ready" for o in objs_after.values())


def test_kill_during_upload_leaves_no_object(lab):
    with lab.http() as http:
        before = set(_objects(http))
        lab.arm("upload_blob_write")
        with pytest.raises(httpx.TransportError):  # the server died mid-request
            _upload(http, box_ply(seed=9), "crash-upload")
    assert lab.server.wait_exit(60) == KILLED
    lab.disarm()
    objs, _ = read_db(lab.data)
    assert set(objs) == before
    tmps = temporaries(lab.data)
    assert len(tmps) == 1 and tmps[0].startswith("sources/")
    lab.server.start()
    assert _repair_record(lab.server).get("temporaries_removed") == 1
    with lab.http() as http:
        r = _upload(http, box_ply(seed=9), "crash-upload")  # the client's retry works
        assert r.status_code == 202, r.text
        lab.ever_uploaded.add(r.json()["object"]["id"])
        assert _wait_job(http, r.json()["job"]["id"])["status"] == "succeeded"
    _check_online(lab)


def test_repeated_crashes_use_bounded_attempts_then_fail_with_the_reason(lab):
    with lab.http() as http:
        lab.arm("render")
        r = _upload(http, box_ply(seed=10), "crashes-every-time")
        oid, jid = r.json()["object"]["id"], r.json()["job"]["id"]
        lab.ever_uploaded.add(oid)
    assert lab.server.wait_exit(120) == KILLED  # attempt 1
    lab.server.start(wait_ready=False)  # still armed: the re-queued job kills it again
    assert lab.server.wait_exit(180) == KILLED  # attempt 2 of 2
    _, jobs = read_db(lab.data)
    assert jobs[jid].status == "running" and jobs[jid].attempts == 2
    lab.disarm()
    lab.server.start()
    with lab.http() as http:
        job = http.get(f"/v1/jobs/{jid}").json()
        assert job["status"] == "failed" and job["attempts"] == 2
        assert job["error"]["code"] == "attempts_exhausted"
        assert "worker lost during attempt 2 of 2" in job["error"]["message"]
        assert http.get(f"/v1/objects/{oid}").json()["status"] == "failed"
    objs = _check_online(lab)
    assert sorted(o["status"] for o in objs.values()).count("ready") == len(objs) - 1
    logs = "".join(lab.server.stderr(n) for n in range(1, lab.server.starts + 1))
    assert lab.server.admin_key.split("_")[2] not in logs  # the key is printed once on stdout, never logged

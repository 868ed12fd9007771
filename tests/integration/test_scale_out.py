"""The scaled-out service as real processes on loopback: two API replicas (job_runner=celery)
and two Celery workers sharing PostgreSQL, Redis and one blob folder.

Upload through replica A, onboard on whichever worker takes it, estimate through replica B; a
template cache in A follows a change made elsewhere; a second delivery of a finished job does
nothing; transient errors are retried with backoff then fail with the reason; a queued job
nobody sent is picked up by a replica's sweeper; a delete through B is a 404 on A; a worker
stopped with SIGTERM mid-job hands it over without using an attempt; a worker killed with
SIGKILL mid-job leaves the job to the other worker (the last two stop workers: they run last).
"""

from __future__ import annotations

import dataclasses
import json
import signal
import socket
import time
import uuid

import httpx
import numpy as np
import pytest

from app.blobs import LocalBlobStore, new_blob_key
from app.db.engine import make_engine, make_sessionmaker
from app.db.migrate import upgrade
from app.db.models import CadObject, Job, JobStatus, utcnow
from app.services.auth import AuthService
from pg_helpers import create_database, drop_database, redis_url
from scale_cluster import Cluster
from svc_helpers import box_ply, png_bytes
from zeropose.onboarding import template_set_from_bytes, template_set_to_bytes

pytestmark = [pytest.mark.integration, pytest.mark.slow]

K = [[250.0, 0.0, 80.0], [0.0, 250.0, 60.0], [0.0, 0.0, 1.0]]


def _frame() -> tuple[bytes, bytes]:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    depth = np.full((120, 160), 8000, np.uint16)  # 800 mm at depth_scale 0.1
    return png_bytes(rgb), png_bytes(depth)


class Api:
    """A tiny client of one replica."""

    def __init__(self, url: str, key: str) -> None:
        self.http = httpx.Client(base_url=url, headers={"X-API-Key": key}, timeout=60)

    def upload(self, data: bytes, name: str, **options) -> dict:
        r = self.http.post("/v1/objects", files={"file": ("m.ply", data)},
                           data={"name": name, "options": json.dumps(options)})
        assert r.status_code in (200, 202), r.text
        return r.json()

    def wait_job(self, job_id: str, until=("succeeded", "failed", "cancelled"), timeout: float = 180.0) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            job = self.http.get(f"/v1/jobs/{job_id}").json()
            if job["status"] in until:
                return job
            assert time.monotonic() < deadline, f"job still {job['status']} after {timeout} s: {job}"
            time.sleep(0.1)

    def estimate(self, object_ids: list[str]) -> httpx.Response:
        rgb, depth = _frame()
        params = {"K": K, "depth_scale": 0.1, "object_ids": object_ids}
        return self.http.post("/v1/estimate", files={"rgb": ("r.png", rgb), "depth": ("d.png", depth)},
                              data={"params": json.dumps(params)})


@pytest.fixture(scope="module")
def cluster(pg_admin, tmp_path_factory):
    from app.jobs.celery_app import make_celery

    redis = redis_url()
    url = create_database(pg_admin)
    root = tmp_path_factory.mktemp("scale")
    c = Cluster(root, url, redis, env_overrides={
        "ZEROPOSE_DEFAULT_NUM_TEMPLATES": "6", "ZEROPOSE_JOB_SWEEP_INTERVAL_S": "1", "ZEROPOSE_JOB_LEASE_S": "10",
        "ZEROPOSE_JOB_REDISPATCH_S": "30", "ZEROPOSE_JOB_RETRY_BACKOFF_S": "0.5", "ZEROPOSE_JOB_MAX_ATTEMPTS": "3",
        "ZEROPOSE_POOL_SIZE": "1", "ZEROPOSE_QUEUE_SIZE": "8"})
    settings = c.settings()
    upgrade(url)
    engine = make_engine(url)
    sessions = make_sessionmaker(engine)
    key = AuthService(sessions).create_key("it-admin", ["admin"]).secret_key
    celery_app = make_celery(settings)
    try:
        a, b = c.start_replica("api-a"), c.start_replica("api-b")
        w1, w2 = c.start_worker("w1"), c.start_worker("w2", pool="threads")  # both kinds of pool
        c.wait_replicas([a, b])
        c.wait_workers(celery_app, [w1, w2])
        yield {"c": c, "a": Api(a.url, key), "b": Api(b.url, key), "sessions": sessions, "settings": settings,
               "celery": celery_app, "blobs": LocalBlobStore(settings.resolved_blob_dir), "workers": [w1, w2]}
    finally:
        c.stop()
        celery_app.close()
        engine.dispose()
        drop_database(pg_admin, url)


def _job_row(sessions, job_id: str) -> Job:
    with sessions() as s:
        return s.get(Job, job_id)


def _insert_job(cl, *, source: bytes | None, name: str) -> tuple[str, str]:
    """A queued object + job written straight into the DB, with no task message sent for it.
    ``source=None`` makes the source blob unreadable (a folder where the file should be)."""
    blobs, sessions = cl["blobs"], cl["sessions"]
    key = new_blob_key("sources", "ply")
    if source is None:
        (blobs.root / key).mkdir(parents=True)
    else:
        blobs.put(key, source)
    now = utcnow()
    oid, jid = f"obj_{uuid.uuid4().hex[:20]}", f"job_{uuid.uuid4().hex[:20]}"
    with sessions.begin() as s:
        s.add(CadObject(id=oid, name=name, status="pending", idempotency_key=uuid.uuid4().hex, file_name="m.ply",
                        file_type="ply", file_sha256="0" * 64, file_size=len(source or b""),
                        options={"num_templates": 6, "decimate": False, "shading": "flat"}, units_requested="mm",
                        units_inferred=False, source_blob=key, version=0, created_at=now, updated_at=now))
        s.flush()
        s.add(Job(id=jid, object_id=oid, kind="onboard", status=JobStatus.QUEUED, progress_done=0, progress_total=6,
                  attempts=0, max_attempts=3, cancel_requested=False, timings={}, created_at=now, updated_at=now))
    return oid, jid


def test_upload_on_a_onboards_on_a_worker_estimate_on_b(cluster):
    a, b, c = cluster["a"], cluster["b"], cluster["c"]
    created = [a.upload(box_ply(seed=100 + i), f"part{i}", num_templates=6) for i in range(3)]
    owners = set()
    for cr in created:
        job = b.wait_job(cr["job"]["id"])  # read through the other replica
        assert job["status"] == "succeeded" and job["attempts"] == 1, job
        worker = c.worker_of(_job_row(cluster["sessions"], job["id"]).worker)
        assert worker in cluster["workers"]
        owners.add(worker.name)
    oids = [cr["object"]["id"] for cr in created]
    r = b.estimate(oids)
    assert r.status_code == 200, r.text
    assert r.json()["object_ids"] == oids
    again = b.upload(box_ply(seed=100), "part0 again", num_templates=6)  # idempotent across replicas
    assert again["created"] is False and again["object"]["id"] == oids[0]


def test_a_template_cache_follows_a_change_made_elsewhere(cluster):
    a, b, sessions, blobs = cluster["a"], cluster["b"], cluster["sessions"], cluster["blobs"]
    x = a.upload(box_ply(extents=(80.0, 50.0, 30.0), seed=200), "x", num_templates=6)
    y = a.upload(box_ply(extents=(30.0, 90.0, 60.0), seed=201), "y", num_templates=6)
    for cr in (x, y):
        assert b.wait_job(cr["job"]["id"])["status"] == "succeeded"
    xid, yid = x["object"]["id"], y["object"]["id"]
    png_x = a.http.get(f"/v1/objects/{xid}/templates/0.png").content
    png_y = b.http.get(f"/v1/objects/{yid}/templates/0.png").content
    assert png_x != png_y and a.estimate([xid]).status_code == 200
    metrics = a.http.get("/metrics").text
    assert "zeropose_template_cache_items" in metrics and "zeropose_template_cache_items 0.0" not in metrics

    # elsewhere (another replica / a worker re-onboarding): new templates of X, version + 1
    with sessions() as s:
        y_blob = s.get(CadObject, yid).templates_blob
    new_key = new_blob_key("templates", "npz")
    y_set = template_set_from_bytes(blobs.get(y_blob))
    blobs.put(new_key, template_set_to_bytes(dataclasses.replace(y_set, object_id=xid)))
    with sessions.begin() as s:
        obj = s.get(CadObject, xid)
        obj.templates_blob, obj.version, obj.updated_at = new_key, obj.version + 1, utcnow()
    assert a.http.get(f"/v1/objects/{xid}/templates/0.png").content == png_y  # A reloaded, not its cached set
    assert a.estimate([xid]).status_code == 200


def test_a_second_delivery_of_a_finished_job_does_nothing(cluster):
    a, sessions = cluster["a"], cluster["sessions"]
    cr = a.upload(box_ply(seed=300), "twice", num_templates=6)
    assert a.wait_job(cr["job"]["id"])["status"] == "succeeded"

    def snapshot():
        j = _job_row(sessions, cr["job"]["id"])
        with sessions() as s:
            o = s.get(CadObject, cr["object"]["id"])
            return j.status, j.attempts, j.worker, j.finished_at, o.version, o.templates_blob

    before = snapshot()
    res = cluster["celery"].send_task("zeropose.onboard_object", args=[cr["job"]["id"]],
                                      queue=cluster["settings"].celery_queue)
    assert res.get(timeout=60) == "skipped"
    assert snapshot() == before


def test_transient_errors_are_retried_with_backoff_then_fail_with_the_reason(cluster):
    from app.jobs.celery_runner import CeleryJobRunner
    from app.jobs.deps import JobDeps

    _, jid = _insert_job(cluster, source=None, name="unreadable")
    deps = JobDeps.from_settings(cluster["settings"])
    t0 = time.monotonic()
    CeleryJobRunner(deps, cluster["celery"]).submit(jid)
    job = cluster["a"].wait_job(jid, timeout=120)
    elapsed = time.monotonic() - t0
    deps.sessions.kw["bind"].dispose()
    assert job["status"] == "failed" and job["attempts"] == 3, job
    assert job["error"]["code"] == "attempts_exhausted" and "IsADirectoryError" in job["error"]["message"]
    assert elapsed >= 0.5 + 1.0  # backoff 0.5 s, then 1 s


def test_a_queued_job_nobody_sent_is_picked_up_by_a_sweeper(cluster):
    _, jid = _insert_job(cluster, source=box_ply(seed=400), name="orphan upload")
    job = cluster["b"].wait_job(jid, timeout=120)
    assert job["status"] == "succeeded" and job["attempts"] == 1
    assert _job_row(cluster["sessions"], jid).dispatched_at is not None


def test_delete_through_b_is_a_404_on_a(cluster):
    a, b, blobs = cluster["a"], cluster["b"], cluster["blobs"]
    cr = a.upload(box_ply(seed=500), "short-lived", num_templates=6)
    oid = cr["object"]["id"]
    assert b.wait_job(cr["job"]["id"])["status"] == "succeeded"
    assert a.http.get(f"/v1/objects/{oid}/templates/0.png").status_code == 200  # cached in A
    assert a.estimate([oid]).status_code == 200
    with cluster["sessions"]() as s:
        obj = s.get(CadObject, oid)
        keys = [obj.source_blob, obj.templates_blob]
    assert b.http.delete(f"/v1/objects/{oid}").status_code == 204
    for path in (f"/v1/objects/{oid}", f"/v1/objects/{oid}/templates/0.png"):
        r = a.http.get(path)
        assert r.status_code == 404 and r.json()["code"] == "object_not_found", r.text
    r = a.estimate([oid])
    assert r.status_code == 404 and r.json()["objects"] == [oid]
    assert not any(blobs.exists(k) for k in keys)


def _consume(cluster, worker, on: bool) -> None:
    """Make ``worker`` stop or resume taking tasks from the queue (Celery remote control)."""
    dest = [f"{worker.name}@{socket.gethostname()}"]
    queue = cluster["settings"].celery_queue
    ctl = cluster["celery"].control
    replies = (ctl.add_consumer(queue, destination=dest, reply=True) if on
               else ctl.cancel_consumer(queue, destination=dest, reply=True))
    assert replies, f"no reply from {dest}"


def _wait_running(sessions, jid: str) -> Job:
    deadline = time.monotonic() + 120
    while True:  # running, with some progress: well inside the work
        row = _job_row(sessions, jid)
        if row.status == JobStatus.RUNNING and row.progress_done > 0:
            return row
        assert row.status in (JobStatus.QUEUED, JobStatus.RUNNING), row.status
        assert time.monotonic() < deadline, "the job never started"
        time.sleep(0.05)


def test_a_worker_stopped_with_sigterm_hands_its_job_over_without_using_an_attempt(cluster):
    a, b, c, sessions = cluster["a"], cluster["b"], cluster["c"], cluster["sessions"]
    w1, w2 = cluster["workers"]  # w2: --pool threads (the running job sees the shutdown)
    _consume(cluster, w1, on=False)
    try:
        cr = a.upload(box_ply(seed=650), "handed over", num_templates=162)
        jid = cr["job"]["id"]
        assert c.worker_of(_wait_running(sessions, jid).worker) is w2
        w2.popen.send_signal(signal.SIGTERM)
        assert w2.popen.wait(60) == 0
        row = _job_row(sessions, jid)
        assert row.status == JobStatus.QUEUED and row.attempts == 0, (row.status, row.attempts)
    finally:
        _consume(cluster, w1, on=True)
    job = b.wait_job(jid, timeout=240)
    assert job["status"] == "succeeded" and job["attempts"] == 1, job
    assert c.worker_of(_job_row(sessions, jid).worker) is w1
    w3 = c.start_worker("w3")
    c.wait_workers(cluster["celery"], [w3])
    cluster["workers"][:] = [w1, w3]


def test_a_worker_killed_mid_job_leaves_it_to_the_other(cluster):
    a, b, c, sessions = cluster["a"], cluster["b"], cluster["c"], cluster["sessions"]
    cr = a.upload(box_ply(seed=600), "slow", num_templates=162)
    jid = cr["job"]["id"]
    row = _wait_running(sessions, jid)
    victim = c.worker_of(row.worker)
    assert victim in cluster["workers"]
    survivor = next(w for w in cluster["workers"] if w is not victim)
    victim.kill9()
    job = b.wait_job(jid, timeout=240)
    assert job["status"] == "succeeded" and job["attempts"] == 2, job
    assert job["progress"] == {"done": 162, "total": 162}
    assert c.worker_of(_job_row(sessions, jid).worker) is survivor
    assert a.http.get(f"/v1/objects/{cr['object']['id']}").json()["num_templates"] == 162
    assert [k for k, _ in cluster["blobs"].keys() if k.startswith("templates/")]

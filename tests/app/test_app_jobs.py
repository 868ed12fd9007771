"""Background jobs: cancel, retry, bounded attempts, restart recovery, shutdown re-queue."""

from __future__ import annotations

import datetime as dt

import zeropose.onboarding
from app.db.models import Job, ObjectStatus
from svc_helpers import assert_problem, auth, box_ply, upload, wait_job


def test_cancel_retry_then_a_restarted_app_finishes_queued_and_orphaned_jobs(app_factory):
    # Phase 1: an app that runs no jobs. Uploads stay queued; cancel, retry, and fake an orphan.
    with app_factory(job_workers=0) as (client, keys):
        a = upload(client, keys["onboard"], box_ply(seed=1), name="a").json()
        b = upload(client, keys["onboard"], box_ply(seed=2), name="b").json()
        c = upload(client, keys["onboard"], box_ply(seed=4), name="c").json()
        ja, jb, jc = a["job"]["id"], b["job"]["id"], c["job"]["id"]
        admin = auth(keys["admin"])

        assert_problem(client.post(f"/v1/jobs/{ja}/cancel", headers=auth(keys["onboard"])), 403, "forbidden")
        r = client.post(f"/v1/jobs/{ja}/cancel", headers=admin)
        assert r.status_code == 202 and r.json()["status"] == "cancelled"
        assert client.get(f"/v1/objects/{a['object']['id']}", headers=admin).json()["status"] == "cancelled"
        assert_problem(client.post(f"/v1/jobs/{ja}/cancel", headers=admin), 409, "job_not_cancellable")
        assert [j["id"] for j in client.get("/v1/jobs", headers=admin, params={"status": "cancelled"}).json()["items"]] == [ja]
        r = client.post(f"/v1/jobs/{ja}/retry", headers=admin)
        assert r.status_code == 202 and r.json()["status"] == "queued" and r.json()["attempts"] == 0
        assert_problem(client.post(f"/v1/jobs/{ja}/retry", headers=admin), 409, "job_not_retryable")

        # b: "running" on a worker that died an hour ago (1 attempt used); c: same, attempts used up
        old = dt.datetime.now(dt.timezone.utc) - dt.timedelta(hours=1)
        with client.app.state.services.sessions.begin() as s:
            for jid, attempts in ((jb, 1), (jc, 3)):
                job = s.get(Job, jid)
                job.status, job.attempts, job.worker = "running", attempts, "elsewhere:1:dead"
                job.started_at = job.heartbeat_at = old
                job.object.status = ObjectStatus.ONBOARDING
        counts = client.get("/v1/jobs", headers=admin, params={"status": "queued"}).json()
        assert [j["id"] for j in counts["items"]] == [ja]

    # Phase 2: a new app on the same DB runs them: a finishes, b is re-queued and finishes, c fails.
    with app_factory(job_workers=1, job_lease_s=60) as (client, keys):
        done_a = wait_job(client, keys["onboard"], ja)
        done_b = wait_job(client, keys["onboard"], jb)
        done_c = wait_job(client, keys["onboard"], jc)
        assert done_a["status"] == "succeeded" and done_a["attempts"] == 1
        assert done_b["status"] == "succeeded" and done_b["attempts"] == 2
        assert done_c["status"] == "failed" and done_c["error"]["code"] == "attempts_exhausted"
        objs = {o["name"]: o["status"] for o in client.get("/v1/objects", headers=auth(keys["onboard"])).json()["items"]}
        assert objs == {"a": "ready", "b": "ready", "c": "failed"}


def test_cancel_a_running_job(app_factory):
    with app_factory() as (client, keys):
        r = upload(client, keys["onboard"], box_ply(seed=5), name="slow", options={"num_templates": 642})
        jid = r.json()["job"]["id"]
        wait_job(client, keys["onboard"], jid, until=("running", "succeeded", "failed"))
        r = client.post(f"/v1/jobs/{jid}/cancel", headers=auth(keys["admin"]))
        assert r.status_code == 202 and r.json()["status"] in ("running", "cancelled")
        job = wait_job(client, keys["onboard"], jid, timeout=60)
        assert job["status"] == "cancelled" and job["error"]["code"] == "cancelled"
        obj = client.get(f"/v1/objects/{r.json()['object_id']}", headers=auth(keys["onboard"])).json()
        assert obj["status"] == "cancelled" and obj["num_templates"] is None
        assert [k for k, _ in client.app.state.services.blobs.keys() if k.startswith("templates/")] == []


def test_shutdown_requeues_a_running_job_without_using_an_attempt(app_factory):
    with app_factory() as (client, keys):
        r = upload(client, keys["onboard"], box_ply(seed=6), name="interrupted", options={"num_templates": 642})
        jid = r.json()["job"]["id"]
        wait_job(client, keys["onboard"], jid, until=("running", "succeeded", "failed"))
        sessions = client.app.state.services.sessions
    with sessions() as s:  # the app has stopped; the DB is still there
        job = s.get(Job, jid)
        assert job.status == "queued" and job.attempts == 0 and job.object.status == "pending"


def test_transient_failures_use_bounded_attempts(app_factory, monkeypatch):
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        raise RuntimeError("GL context lost")

    monkeypatch.setattr(zeropose.onboarding, "onboard_timed", flaky)
    with app_factory(job_max_attempts=3) as (client, keys):
        jid = upload(client, keys["onboard"], box_ply(seed=7), name="flaky").json()["job"]["id"]
        job = wait_job(client, keys["onboard"], jid, until=("succeeded", "failed", "cancelled"))
        assert job["status"] == "failed" and job["attempts"] == 3 and len(calls) == 3
        assert job["error"]["code"] == "attempts_exhausted" and "GL context lost" in job["error"]["message"]


def test_deterministic_failures_fail_at_once(app_factory, monkeypatch):
    def hopeless(*args, **kwargs):
        raise zeropose.onboarding.OnboardingError("template 0 shows nothing")

    monkeypatch.setattr(zeropose.onboarding, "onboard_timed", hopeless)
    with app_factory() as (client, keys):
        jid = upload(client, keys["onboard"], box_ply(seed=8), name="hopeless").json()["job"]["id"]
        job = wait_job(client, keys["onboard"], jid)
        assert job["status"] == "failed" and job["attempts"] == 1
        assert job["error"] == {"code": "onboarding_error", "message": "template 0 shows nothing"}
        obj = client.get(f"/v1/objects/{job['object_id']}", headers=auth(keys["onboard"])).json()
        assert obj["status"] == "failed"

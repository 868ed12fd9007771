"""One delivery of the Celery task, without a broker, on PostgreSQL: idempotent by job id,
takes back jobs of dead workers, leaves live ones alone, retries with exponential backoff,
and fails with the reason once the attempts are used up."""

from __future__ import annotations

import datetime as dt
import socket
import subprocess
import sys
import time

import pytest

import zeropose.onboarding
from app.db.models import Job, JobStatus, ObjectStatus, utcnow
from app.jobs.celery_task import Delivery, backoff_s, handle_delivery
from app.jobs.work import JobOutcome
from svc_helpers import box_ply, upload

pytestmark = pytest.mark.integration


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _snapshot(services, job_id: str) -> tuple:
    with services.sessions() as s:
        j = s.get(Job, job_id)
        return (j.status, j.attempts, j.worker, j.finished_at, j.heartbeat_at, j.object.status, j.object.version,
                j.object.templates_blob)


def _set_running(services, job_id: str, worker: str, heartbeat: dt.datetime, attempts: int = 1) -> None:
    with services.sessions.begin() as s:
        j = s.get(Job, job_id)
        j.status, j.worker, j.attempts, j.started_at, j.heartbeat_at = JobStatus.RUNNING, worker, attempts, heartbeat, heartbeat
        j.object.status = ObjectStatus.ONBOARDING


@pytest.fixture
def idle(app_factory):
    """An app on PostgreSQL that runs no jobs itself; its JobDeps play the Celery worker."""
    with app_factory(job_workers=0, job_lease_s=30, job_retry_backoff_s=0.25, job_max_attempts=3) as (client, keys):
        yield client, keys, client.app.state.services


def _upload(client, keys, seed: int) -> str:
    r = upload(client, keys["onboard"], box_ply(seed=seed), name=f"o{seed}")
    assert r.status_code == 202, r.text
    return r.json()["job"]["id"]


def test_deliveries_are_idempotent_and_take_back_only_dead_workers_jobs(idle):
    client, keys, services = idle
    deps = services.job_deps
    assert services.engine.dialect.name == "postgresql"
    assert handle_delivery("job_nope", deps) == Delivery("gone")

    # a worker on another host with a fresh heartbeat: alive, leave it alone
    jid = _upload(client, keys, 51)
    _set_running(services, jid, "elsewhere:4242:abcd1234", utcnow())
    before = _snapshot(services, jid)
    assert handle_delivery(jid, deps).outcome == JobOutcome.SKIPPED.value
    assert _snapshot(services, jid) == before

    # a dead process on this host: taken back at once and run here (a second attempt)
    _set_running(services, jid, f"{socket.gethostname()}:{_dead_pid()}:abcd1234", utcnow())
    d = handle_delivery(jid, deps)
    assert d.outcome == JobOutcome.SUCCEEDED.value and d.retry_in_s is None
    done = _snapshot(services, jid)
    assert done[0] == JobStatus.SUCCEEDED and done[1] == 2 and done[2] == deps.worker and done[5] == ObjectStatus.READY

    # a second delivery of the finished job does nothing
    assert handle_delivery(jid, deps).outcome == JobOutcome.SKIPPED.value
    assert _snapshot(services, jid) == done

    # another host whose heartbeat is older than the lease: taken back too
    jid2 = _upload(client, keys, 52)
    _set_running(services, jid2, "gone-host:1:abcd1234", utcnow() - dt.timedelta(seconds=31))
    assert handle_delivery(jid2, deps).outcome == JobOutcome.SUCCEEDED.value
    assert _snapshot(services, jid2)[:3] == (JobStatus.SUCCEEDED, 2, deps.worker)


def test_transient_failures_back_off_exponentially_then_fail_with_the_reason(idle, monkeypatch):
    client, keys, services = idle
    deps = services.job_deps
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        raise RuntimeError("GL context lost")

    monkeypatch.setattr(zeropose.onboarding, "onboard_timed", flaky)
    jid = _upload(client, keys, 53)
    delays = []
    for _ in range(10):  # bounded: the job must end within max_attempts deliveries
        d = handle_delivery(jid, deps)
        if d.retry_in_s is None:
            break
        assert d.outcome == JobOutcome.RETRY.value
        assert _snapshot(services, jid)[0] == JobStatus.QUEUED
        delays.append(d.retry_in_s)
    assert d.outcome == JobOutcome.FAILED.value and len(calls) == 3
    assert delays == [0.25, 0.5] == [backoff_s(deps.settings, n) for n in (1, 2)]
    r = client.get(f"/v1/jobs/{jid}", headers={"X-API-Key": keys["onboard"]}).json()
    assert r["status"] == "failed" and r["attempts"] == 3 and r["error"]["code"] == "attempts_exhausted"
    assert "GL context lost" in r["error"]["message"]
    assert handle_delivery(jid, deps).outcome == JobOutcome.SKIPPED.value and len(calls) == 3


def test_backoff_doubles_and_is_capped(idle):
    settings = idle[2].settings
    seq = [backoff_s(settings, n) for n in range(1, 16)]
    assert all(b == min(2 * a, 600.0) for a, b in zip(seq, seq[1:])) and seq[-1] == 600.0


class _Broker:
    """Stands in for the Celery app on the sending side: records sends, or fails like a dead Redis."""

    def __init__(self, fail: bool = False) -> None:
        self.fail = fail
        self.sent: list[str] = []

    def send_task(self, name, args, queue, countdown=None):
        assert name == "zeropose.onboard_object" and countdown is None
        if self.fail:
            raise ConnectionError("Redis is down")
        self.sent.append(args[0])

    def close(self) -> None:
        pass


def test_the_sweeper_sends_what_could_not_be_sent_and_takes_back_dead_workers_jobs(idle):
    from app.jobs.celery_runner import CeleryJobRunner

    client, keys, services = idle
    deps = services.job_deps
    queued, stuck = _upload(client, keys, 54), _upload(client, keys, 55)
    runner = CeleryJobRunner(deps, _Broker(fail=True))
    runner.submit(queued)  # the broker is down: no error for the uploader, nothing recorded
    with services.sessions() as s:
        assert s.get(Job, queued).dispatched_at is None
    _set_running(services, stuck, f"{socket.gethostname()}:{_dead_pid()}:abcd1234", utcnow())

    runner.celery = broker = _Broker()
    time.sleep(services.settings.job_sweep_interval_s + 0.1)  # queued long enough that nobody is sending it now
    runner.sweep()
    assert sorted(broker.sent) == sorted([queued, stuck])
    with services.sessions() as s:
        assert s.get(Job, stuck).status == JobStatus.QUEUED and s.get(Job, stuck).error_code == "worker_lost"
    runner.sweep()  # both were sent just now: not again before job_redispatch_s
    assert sorted(broker.sent) == sorted([queued, stuck])

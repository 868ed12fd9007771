"""PostgreSQL specifics: the same Alembic migrations, types and time zones, and the atomic
job claim / dispatch / mutex under real concurrency (threads with their own connections)."""

from __future__ import annotations

import datetime as dt
import subprocess
import sys
import threading
import uuid
from pathlib import Path

import pytest
from sqlalchemy import inspect, select
from sqlalchemy.exc import StatementError

from app.db.engine import make_engine, make_sessionmaker
from app.db.locks import db_mutex
from app.db.migrate import alembic_config, check_at_head, upgrade
from app.db.models import Base, CadObject, Job, JobStatus, utcnow
from app.jobs.dispatch import mark_dispatched, needing_dispatch
from app.repositories.jobs import JobRepository

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


def _race(n: int, fn) -> list:
    """Run ``fn(i)`` in ``n`` threads released together; returns the results in thread order."""
    barrier = threading.Barrier(n)
    out: list = [None] * n
    errors: list = []

    def run(i: int) -> None:
        try:
            barrier.wait()
            out[i] = fn(i)
        except BaseException as exc:  # surfaced below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors, errors
    return out


def _object(now: dt.datetime, **kw) -> CadObject:
    oid = "obj_" + uuid.uuid4().hex[:20]
    fields = dict(id=oid, name="n", status="pending", idempotency_key=uuid.uuid4().hex, file_sha256="0" * 64,
                  file_size=1, options={"num_templates": 6, "nested": {"a": [1, 2.5, None]}}, units_requested="mm",
                  units_inferred=False, source_blob=f"sources/{uuid.uuid4().hex}.ply", version=0, created_at=now,
                  updated_at=now)
    return CadObject(**{**fields, **kw})


def _queued_jobs(sessions, n: int) -> list[str]:
    now = utcnow()
    ids = []
    with sessions.begin() as s:
        for i in range(n):
            obj = _object(now)
            s.add(obj)
            s.flush()
            jid = "job_" + uuid.uuid4().hex[:20]
            s.add(Job(id=jid, object_id=obj.id, kind="onboard", status=JobStatus.QUEUED, progress_done=0,
                      progress_total=6, attempts=0, max_attempts=3, cancel_requested=False, timings={},
                      created_at=now + dt.timedelta(microseconds=i), updated_at=now))
            ids.append(jid)
    return ids


@pytest.fixture
def sessions(pg_url):
    upgrade(pg_url)
    engine = make_engine(pg_url)
    yield make_sessionmaker(engine)
    engine.dispose()


def test_migrations_run_on_postgres_match_the_models_and_round_trip(pg_url):
    from alembic import command
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    upgrade(pg_url)
    engine = make_engine(pg_url)
    assert engine.dialect.name == "postgresql"
    check_at_head(engine)
    with engine.connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
    cols = {c["name"]: c["type"] for c in inspect(engine).get_columns("jobs")}
    assert type(cols["cancel_requested"]).__name__ == "BOOLEAN" and type(cols["timings"]).__name__ == "JSON"
    assert type(cols["dispatched_at"]).__name__ == "TIMESTAMP"
    command.downgrade(alembic_config(pg_url), "base")
    assert set(inspect(engine).get_table_names()) <= {"alembic_version"}
    with pytest.raises(RuntimeError, match="migrate"):
        check_at_head(engine)
    command.upgrade(alembic_config(pg_url), "0001")  # the old schema, then the new migration on top
    assert "dispatched_at" not in {c["name"] for c in inspect(engine).get_columns("jobs")}
    upgrade(pg_url)
    check_at_head(engine)
    engine.dispose()


def test_replicas_migrating_at_once_take_turns(pg_url):
    # separate processes, as replicas are (Alembic's op/context proxies are per process)
    # started together: each imports everything, says "ready", waits for "go" (without the lock
    # this fails: duplicate-table errors)
    code = ("import sys, psycopg, sqlalchemy.dialects.postgresql, app.db.models; from app.db.migrate import upgrade; "
            "print('ready', flush=True); sys.stdin.readline(); upgrade(sys.argv[1])")
    procs = [subprocess.Popen([sys.executable, "-c", code, pg_url], cwd=ROOT, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(3)]
    assert [p.stdout.readline().strip() for p in procs] == ["ready"] * 3
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    outs = [p.communicate(timeout=120)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], outs
    engine = make_engine(pg_url)
    check_at_head(engine)
    assert {"objects", "jobs", "api_keys"} <= set(inspect(engine).get_table_names())
    engine.dispose()


def test_values_round_trip_json_booleans_and_utc_under_any_session_time_zone(sessions):
    when = dt.datetime(2024, 3, 31, 1, 30, 15, 123456, tzinfo=dt.timezone(dt.timedelta(hours=5, minutes=30)))
    obj = _object(utcnow(), units_inferred=True, ready_at=when)
    with sessions.begin() as s:
        s.add(obj)
    for tz in ("UTC", "America/Los_Angeles", "Asia/Kathmandu"):
        with sessions() as s:
            s.execute(select(1))
            s.connection().exec_driver_sql(f"SET TIME ZONE '{tz}'")
            back = s.get(CadObject, obj.id)
            assert back.ready_at == when and back.ready_at.tzinfo is dt.timezone.utc
            assert back.units_inferred is True and back.options == obj.options
    with pytest.raises(StatementError, match="naive"):
        with sessions.begin() as s:
            s.add(_object(utcnow(), ready_at=dt.datetime(2024, 1, 1)))


def test_claim_is_atomic_under_concurrency(sessions):
    (jid,) = _queued_jobs(sessions, 1)

    def claim(i: int) -> bool:
        with sessions.begin() as s:
            return JobRepository(s).claim(jid, f"w{i}", utcnow())

    wins = _race(8, claim)
    assert sum(wins) == 1
    with sessions() as s:
        job = s.get(Job, jid)
        assert job.status == JobStatus.RUNNING and job.attempts == 1 and job.worker == f"w{wins.index(True)}"


def test_workers_racing_over_many_jobs_claim_each_exactly_once(sessions):
    ids = _queued_jobs(sessions, 30)

    def worker(i: int) -> list[str]:
        mine = []
        for jid in ids[i % 3:] + ids[: i % 3]:  # different orders
            with sessions.begin() as s:
                if JobRepository(s).claim(jid, f"w{i}", utcnow()):
                    mine.append(jid)
        return mine

    claimed = _race(6, worker)
    flat = [j for m in claimed for j in m]
    assert sorted(flat) == sorted(ids)  # every job once, none twice
    with sessions() as s:
        assert {j.attempts for j in s.scalars(select(Job))} == {1}


def test_one_sender_wins_a_dispatch_and_a_recent_one_is_not_repeated(sessions):
    ids = _queued_jobs(sessions, 2)
    now = utcnow()
    horizon = now - dt.timedelta(seconds=60)
    wins = _race(8, lambda i: mark_dispatched(sessions, ids[0], utcnow(), unless_since=horizon))
    assert sum(wins) == 1
    assert not mark_dispatched(sessions, ids[0], utcnow(), unless_since=horizon)  # sent just now
    later = utcnow() + dt.timedelta(seconds=1)
    assert needing_dispatch(sessions, sent_before=horizon, queued_before=later) == [ids[1]]
    assert needing_dispatch(sessions, sent_before=later + dt.timedelta(seconds=1), queued_before=later) == ids
    with sessions.begin() as s:  # a running job is never (re)dispatched
        assert JobRepository(s).claim(ids[1], "w", utcnow())
    assert not mark_dispatched(sessions, ids[1], utcnow())
    assert needing_dispatch(sessions, sent_before=horizon, queued_before=later) == []
    assert needing_dispatch(sessions, sent_before=later, queued_before=later) == [ids[0]]


def test_db_mutex_excludes_other_connections(sessions):
    inside = threading.Event()
    release = threading.Event()

    def holder() -> None:
        with db_mutex(sessions, "t") as got:
            assert got
            inside.set()
            release.wait(10)

    t = threading.Thread(target=holder)
    t.start()
    assert inside.wait(10)
    with db_mutex(sessions, "t", wait=False) as got:
        assert got is False
    with db_mutex(sessions, "other", wait=False) as got:
        assert got is True
    release.set()
    t.join(10)
    with db_mutex(sessions, "t", wait=False) as got:
        assert got is True


def test_orphan_recovery_skips_a_job_whose_worker_is_writing_its_result(sessions):
    """A worker's final transaction holds its job row (FOR UPDATE); another replica's orphan
    recovery must not re-queue the job underneath it (lost update) nor wait for it."""
    from types import SimpleNamespace

    from app.jobs.work import recover_orphaned_jobs

    (jid,) = _queued_jobs(sessions, 1)
    long_ago = utcnow() - dt.timedelta(hours=1)
    with sessions.begin() as s:
        job = s.get(Job, jid)
        job.status, job.worker, job.attempts = JobStatus.RUNNING, "elsewhere:1:w", 1
        job.started_at = job.heartbeat_at = long_ago  # looks orphaned by its heartbeat
    deps = SimpleNamespace(sessions=sessions, settings=SimpleNamespace(job_lease_s=120.0), worker="recoverer:2:w")
    with sessions.begin() as s:
        s.get(Job, jid, with_for_update=True)  # the worker, mid-way through writing its result
        out: list = []
        t = threading.Thread(target=lambda: out.append(recover_orphaned_jobs(deps)))
        t.start()
        t.join(20)
        assert not t.is_alive(), "orphan recovery blocked on a row a live worker holds"
        assert out == [[]]
    with sessions() as s:
        assert s.get(Job, jid).status == JobStatus.RUNNING
    assert recover_orphaned_jobs(deps) == [jid]  # no one holds it any more: now it is re-queued

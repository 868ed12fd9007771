"""Fixtures: settings on a temp data dir migrated with Alembic, keys per role, running apps.

Every app fixture runs on each database of ``database`` (SQLite, and PostgreSQL when
scripts/test.sh started one: those runs carry the ``integration`` mark), so the service tests
here are the PostgreSQL tests too."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Callable, Iterator

import pytest
from fastapi.testclient import TestClient

from app.db.migrate import upgrade
from app.main import create_app
from app.settings import Settings

from svc_helpers import CRACKER_PLY, box_ply, upload, wait_job

BASE = dict(default_num_templates=6, job_workers=1, pool_size=1, queue_size=2, job_sweep_interval_s=0.5,
            job_retry_backoff_s=0.0, orphan_blob_grace_s=0.0, log_level="WARNING")


def make_settings(data_dir: Path, database_url: str = "", **overrides) -> Settings:
    """Settings on ``data_dir``; the DB (its SQLite file, or ``database_url``) migrated to head by Alembic."""
    s = Settings(_env_file=None, data_dir=data_dir, database_url=database_url, **{**BASE, **overrides})
    upgrade(s.resolved_database_url)
    return s


@pytest.fixture(scope="session", params=["sqlite", pytest.param("postgresql", marks=pytest.mark.integration)])
def database(request) -> Callable[[], contextlib.AbstractContextManager[str]]:
    """A factory of fresh databases of one kind: each ``with database() as url:`` block gets an
    empty one ("" = SQLite in the data dir). PostgreSQL is skipped when no server was started."""
    if request.param == "sqlite":
        return lambda: contextlib.nullcontext("")
    from pg_helpers import admin_pg_url, fresh_database

    admin = admin_pg_url()
    return lambda: fresh_database(admin)


@contextlib.contextmanager
def running_app(settings: Settings, **client_kw) -> Iterator[TestClient]:
    with TestClient(create_app(settings), **client_kw) as client:
        yield client


def make_keys(client: TestClient) -> dict[str, str]:
    auth = client.app.state.services.auth
    return {role: auth.create_key(f"test-{role}", [role]).secret_key for role in ("onboard", "estimate", "admin")}


@pytest.fixture
def settings_factory(tmp_path: Path, database) -> Iterator[Callable[..., Settings]]:
    with database() as url:
        def factory(**overrides) -> Settings:
            return make_settings(tmp_path / "data", url, **overrides)

        yield factory


@pytest.fixture
def app_factory(settings_factory):
    """``with app_factory(**settings) as (client, keys):`` a started app on this test's temp data dir."""

    @contextlib.contextmanager
    def factory(client_kw: dict | None = None, **overrides):
        with running_app(settings_factory(**overrides), **(client_kw or {})) as client:
            yield client, make_keys(client)

    return factory


@pytest.fixture(scope="module")
def idle_app(tmp_path_factory, database) -> Iterator[tuple[TestClient, dict[str, str]]]:
    """An app that runs no jobs (job_workers=0): uploads stay pending. Module scoped, for error paths."""
    with database() as url:
        settings = make_settings(tmp_path_factory.mktemp("idle"), url, job_workers=0, max_upload_mb=2.0,
                                 max_faces=20_000, max_image_pixels=800 * 600)
        with running_app(settings, raise_server_exceptions=False) as client:
            yield client, make_keys(client)


@pytest.fixture(scope="session")
def ready_app(tmp_path_factory, database) -> Iterator[tuple[TestClient, dict[str, str], dict]]:
    """An app with one object onboarded (6 templates): the YCB-V cracker box if present, else a box."""
    with database() as url, running_app(make_settings(tmp_path_factory.mktemp("ready"), url)) as client:
        keys = make_keys(client)
        data = CRACKER_PLY.read_bytes() if CRACKER_PLY.exists() else box_ply()
        r = upload(client, keys["onboard"], data, name="cracker", file_name="obj_000002.ply", external_id="PLM-2",
                   options={"num_templates": 6})
        assert r.status_code == 202, r.text
        job = wait_job(client, keys["onboard"], r.json()["job"]["id"])
        assert job["status"] == "succeeded", job
        yield client, keys, r.json()

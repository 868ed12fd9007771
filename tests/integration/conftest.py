"""Integration fixtures: a fresh PostgreSQL database per test (or per module), and the service
fixtures of tests/app (``settings_factory``, ``app_factory``, ``idle_app``, ``ready_app``) on
PostgreSQL instead of SQLite, so the tests/app suites can run here unchanged."""

from __future__ import annotations

import contextlib
import importlib.util
import sys
from pathlib import Path
from typing import Callable, Iterator

import pytest

APP_TESTS = Path(__file__).resolve().parents[1] / "app"
if str(APP_TESTS) not in sys.path:
    sys.path.insert(0, str(APP_TESTS))  # svc_helpers and the tests/app modules

from pg_helpers import admin_pg_url, create_database, drop_database  # noqa: E402


def _app_conftest():
    """tests/app/conftest.py as a plain module (its BASE settings and helpers; not as fixtures)."""
    name = "_tests_app_conftest"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, APP_TESTS / "conftest.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


@pytest.fixture(scope="session")
def pg_admin() -> str:
    return admin_pg_url()


@contextlib.contextmanager
def fresh_database(admin: str) -> Iterator[str]:
    url = create_database(admin)
    try:
        yield url
    finally:
        drop_database(admin, url)


@pytest.fixture
def pg_url(pg_admin) -> Iterator[str]:
    """A new, empty (unmigrated) database for this test."""
    with fresh_database(pg_admin) as url:
        yield url


def pg_settings(data_dir: Path, url: str, **overrides):
    """tests/app's settings (BASE) on PostgreSQL ``url``, migrated to head with Alembic."""
    from app.db.migrate import upgrade
    from app.settings import Settings

    base = _app_conftest().BASE
    s = Settings(_env_file=None, data_dir=data_dir, database_url=url, **{**base, **overrides})
    upgrade(s.resolved_database_url)
    return s


# -- the tests/app fixtures, on PostgreSQL -------------------------------------------------------
@pytest.fixture
def settings_factory(tmp_path: Path, pg_url: str) -> Callable:
    def factory(**overrides):
        return pg_settings(tmp_path / "data", pg_url, **overrides)

    return factory


@pytest.fixture
def app_factory(settings_factory):
    c = _app_conftest()

    @contextlib.contextmanager
    def factory(client_kw: dict | None = None, **overrides):
        with c.running_app(settings_factory(**overrides), **(client_kw or {})) as client:
            yield client, c.make_keys(client)

    return factory


@pytest.fixture(scope="module")
def idle_app(pg_admin, tmp_path_factory):
    c = _app_conftest()
    with fresh_database(pg_admin) as url:
        settings = pg_settings(tmp_path_factory.mktemp("idle"), url, job_workers=0, max_upload_mb=2.0,
                               max_faces=20_000, max_image_pixels=800 * 600)
        with c.running_app(settings, raise_server_exceptions=False) as client:
            yield client, c.make_keys(client)


@pytest.fixture(scope="module")
def ready_app(pg_admin, tmp_path_factory):
    from svc_helpers import CRACKER_PLY, box_ply, upload, wait_job

    c = _app_conftest()
    with fresh_database(pg_admin) as url:
        settings = pg_settings(tmp_path_factory.mktemp("ready"), url)
        with c.running_app(settings) as client:
            keys = c.make_keys(client)
            data = CRACKER_PLY.read_bytes() if CRACKER_PLY.exists() else box_ply()
            r = upload(client, keys["onboard"], data, name="cracker", file_name="obj_000002.ply",
                       external_id="PLM-2", options={"num_templates": 6})
            assert r.status_code == 202, r.text
            job = wait_job(client, keys["onboard"], r.json()["job"]["id"])
            assert job["status"] == "succeeded", job
            yield client, keys, r.json()

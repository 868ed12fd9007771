"""PostgreSQL / Redis helpers of the integration tests (no fixtures here; see conftest.py).

The servers are started by scripts/services.sh (``.ci/run`` -> scripts/test.sh) and named by
``ZEROPOSE_TEST_POSTGRES_URL`` (a database we may create databases from) and
``ZEROPOSE_TEST_REDIS_URL``; without them every test here is skipped.
"""

from __future__ import annotations

import os
import uuid

import pytest

PG_ENV = "ZEROPOSE_TEST_POSTGRES_URL"
REDIS_ENV = "ZEROPOSE_TEST_REDIS_URL"


def admin_pg_url() -> str:
    url = os.environ.get(PG_ENV)
    if not url:
        pytest.skip(f"{PG_ENV} not set (scripts/test.sh starts PostgreSQL and sets it)")
    pytest.importorskip("psycopg", reason="the scale extra is not installed")
    return url


def redis_url() -> str:
    url = os.environ.get(REDIS_ENV)
    if not url:
        pytest.skip(f"{REDIS_ENV} not set (scripts/test.sh starts Redis and sets it)")
    pytest.importorskip("celery", reason="the scale extra is not installed")
    return url


def _admin_engine(admin_url: str):
    from sqlalchemy import create_engine
    from sqlalchemy.pool import NullPool

    return create_engine(admin_url, isolation_level="AUTOCOMMIT", poolclass=NullPool)


def create_database(admin_url: str) -> str:
    """A new empty database on the test server; returns its URL."""
    from sqlalchemy.engine import make_url

    name = f"zp_{uuid.uuid4().hex[:16]}"
    engine = _admin_engine(admin_url)
    with engine.connect() as conn:
        conn.exec_driver_sql(f'CREATE DATABASE "{name}"')
    engine.dispose()
    return make_url(admin_url).set(database=name).render_as_string(hide_password=False)


def drop_database(admin_url: str, url: str) -> None:
    from sqlalchemy.engine import make_url

    name = make_url(url).database
    engine = _admin_engine(admin_url)
    with engine.connect() as conn:
        conn.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
    engine.dispose()

"""PostgreSQL / Redis helpers of the tests (no fixtures here; see tests/app and tests/integration conftest).

The servers are started by scripts/services.sh (``.ci/run`` -> scripts/test.sh) and named by
``ZEROPOSE_TEST_POSTGRES_URL`` (a database we may create databases from) and
``ZEROPOSE_TEST_REDIS_URL``; without them every test here is skipped.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from typing import Iterator

import pytest

PG_ENV = "ZEROPOSE_TEST_POSTGRES_URL"
REDIS_ENV = "ZEROPOSE_TEST_REDIS_URL"


def _server_url(env: str, server: str, client_module: str) -> str:
    """The test server URL in ``env``, or skip (no server, or the scale extra missing)."""
    url = os.environ.get(env)
    if not url:
        pytest.skip(f"{env} not set (scripts/test.sh starts {server} and sets it)")
    pytest.importorskip(client_module, reason="the scale extra is not installed")
    return url


def admin_pg_url() -> str:
    return _server_url(PG_ENV, "PostgreSQL", "psycopg")


def redis_url() -> str:
    return _server_url(REDIS_ENV, "Redis", "celery")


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


@contextlib.contextmanager
def fresh_database(admin_url: str) -> Iterator[str]:
    """A new, empty (unmigrated) database for the block; dropped after it."""
    url = create_database(admin_url)
    try:
        yield url
    finally:
        drop_database(admin_url, url)

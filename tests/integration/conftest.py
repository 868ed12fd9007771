"""Integration fixtures: a fresh PostgreSQL database per test, and a started app on one (for the
Celery task tests). The service tests of tests/app run on PostgreSQL through that folder's
``database`` fixture; they are not repeated here."""

from __future__ import annotations

import contextlib
import importlib.util
import sys
from pathlib import Path
from typing import Callable, Iterator

import pytest

APP_TESTS = Path(__file__).resolve().parents[1] / "app"
if str(APP_TESTS) not in sys.path:
    sys.path.insert(0, str(APP_TESTS))  # svc_helpers

from pg_helpers import admin_pg_url, fresh_database  # noqa: E402


def _app_conftest():
    """tests/app/conftest.py as a plain module (its settings and app helpers; not as fixtures)."""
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


@pytest.fixture
def pg_url(pg_admin) -> Iterator[str]:
    """A new, empty (unmigrated) database for this test."""
    with fresh_database(pg_admin) as url:
        yield url


@pytest.fixture
def app_factory(tmp_path: Path, pg_url: str) -> Callable:
    """``with app_factory(**settings) as (client, keys):`` tests/app's app on this test's PostgreSQL database."""
    c = _app_conftest()

    @contextlib.contextmanager
    def factory(client_kw: dict | None = None, **overrides):
        with c.running_app(c.make_settings(tmp_path / "data", pg_url, **overrides), **(client_kw or {})) as client:
            yield client, c.make_keys(client)

    return factory

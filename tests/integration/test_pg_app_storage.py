"""tests/app/test_app_storage.py, unchanged, on PostgreSQL (the fixtures of this folder's conftest)."""

import pytest

from test_app_storage import *  # noqa: F401,F403  (the tests and their module fixtures)

pytestmark = pytest.mark.integration

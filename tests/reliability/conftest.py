"""Reliability tests: helpers in rel_*.py; the service tests' helpers are reused (rel_app)."""

from __future__ import annotations

import rel_app  # noqa: F401  (puts tests/app on sys.path for svc_helpers)

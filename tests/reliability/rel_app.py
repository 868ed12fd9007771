"""The service tests' app factories (tests/app/conftest.py, loaded under another module name
so that it does not clash with this folder's conftest) and helpers (tests/app/svc_helpers.py)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

_APP_TESTS = Path(__file__).resolve().parents[1] / "app"
if str(_APP_TESTS) not in sys.path:
    sys.path.insert(0, str(_APP_TESTS))


def _load_app_conftest():
    name = "tests_app_conftest_for_reliability"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, _APP_TESTS / "conftest.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


_m = _load_app_conftest()
BASE = _m.BASE
make_settings = _m.make_settings
running_app = _m.running_app
make_keys = _m.make_keys

"""backend_status and the shared weight-file helpers (no torch needed)."""

from __future__ import annotations

import hashlib
import importlib.util
import os
from types import SimpleNamespace

import pytest

from zeropose import backends_report
from zeropose.backends_report import (
    BackendStatus,
    backend_status,
    import_optional,
    require_weights_file,
    set_offline_env,
    sha256_file,
)
from zeropose.errors import BackendLoadError, NeuralDependencyError

NEURAL = {"dinov2": ("torch", "timm"), "fastsam": ("torch", "torchvision", "ultralytics"),
          "sam": ("torch", "segment_anything")}


def installed(name: str) -> bool:
    return all(importlib.util.find_spec(m) is not None for m in NEURAL[name])


def by_name(statuses: list[BackendStatus]) -> dict[str, BackendStatus]:
    return {s.name: s for s in statuses}


def test_lists_every_builtin_backend_with_its_kind(tmp_path):
    statuses = backend_status({})
    assert all(isinstance(s, BackendStatus) for s in statuses)
    assert {(s.kind, s.name) for s in statuses} == {
        ("visual", "handcrafted"), ("visual", "dinov2"),
        ("proposal", "rgbd"), ("proposal", "fastsam"), ("proposal", "sam"),
    }
    assert all(s.reason for s in statuses)


@pytest.mark.parametrize("name", sorted(NEURAL))
def test_weights_not_set_not_found_and_found(name, tmp_path):
    setting = backends_report.WEIGHT_SETTINGS[name]
    unset = by_name(backend_status({}))[name]
    missing = by_name(backend_status({setting: str(tmp_path / "nope.pt")}))[name]
    weights = tmp_path / "w.pt"
    weights.write_bytes(b"x" * 10)
    found = by_name(backend_status({setting: str(weights)}))[name]
    assert not unset.usable and not missing.usable
    if installed(name):
        assert setting in unset.reason and "not set" in unset.reason
        assert "not found" in missing.reason and "nope.pt" in missing.reason
        assert found.usable and str(weights) in found.reason
    else:
        assert not found.usable and "not installed" in found.reason and ".[neural]" in found.reason


def test_settings_by_short_name_or_attribute(tmp_path):
    weights = tmp_path / "w.pt"
    weights.write_bytes(b"x")
    a = by_name(backend_status({"dinov2_weights": str(weights)}))["dinov2"]
    b = by_name(backend_status(SimpleNamespace(dinov2_weights=str(weights))))["dinov2"]
    c = by_name(backend_status({"ZEROPOSE_DINOV2_WEIGHTS": str(weights)}))["dinov2"]
    assert a == b == c
    assert (a.usable and str(weights) in a.reason) or (not installed("dinov2") and "not installed" in a.reason)


def test_reads_environment_when_no_settings(tmp_path, monkeypatch):
    weights = tmp_path / "sam.pth"
    weights.write_bytes(b"x")
    monkeypatch.setenv("ZEROPOSE_SAM_WEIGHTS", str(weights))
    s = by_name(backend_status())["sam"]
    assert s.usable == installed("sam")


def test_missing_package_is_reported(tmp_path, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None if n == "timm" else real(n, *a))
    weights = tmp_path / "w.pth"
    weights.write_bytes(b"x")
    s = by_name(backend_status({"ZEROPOSE_DINOV2_WEIGHTS": str(weights)}))["dinov2"]
    assert not s.usable and "timm" in s.reason and 'pip install -e ".[neural]"' in s.reason


def test_require_weights_file(tmp_path):
    f = tmp_path / "w.bin"
    f.write_bytes(b"abc")
    assert require_weights_file(f, setting="S", expected="E") == f.resolve()
    for bad, problem in ((None, "no weights file"), ("  ", "no weights file"), (tmp_path / "x", "not found"),
                         (tmp_path, "not a regular file")):
        with pytest.raises(BackendLoadError) as info:
            require_weights_file(bad, setting="MY_SETTING", expected="a thing")
        assert problem in str(info.value) and "MY_SETTING" in str(info.value) and "a thing" in str(info.value)
        assert isinstance(info.value, RuntimeError) and info.value.setting == "MY_SETTING"


def test_sha256_file_matches_hashlib(tmp_path):
    data = bytes(range(256)) * 5000
    f = tmp_path / "blob"
    f.write_bytes(data)
    assert sha256_file(f, chunk_size=1000) == hashlib.sha256(data).hexdigest()


def test_import_optional_names_the_extra():
    with pytest.raises(NeuralDependencyError) as info:
        import_optional("zeropose_surely_missing_pkg", "dinov2")
    assert isinstance(info.value, ImportError)
    assert 'pip install -e ".[neural]"' in str(info.value) and "dinov2" in str(info.value)
    assert import_optional("json", "x").__name__ == "json"


def test_offline_env_defaults_do_not_override(monkeypatch):
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    monkeypatch.delenv("YOLO_AUTOINSTALL", raising=False)
    monkeypatch.setenv("YOLO_OFFLINE", "0")
    set_offline_env()
    assert os.environ["YOLO_AUTOINSTALL"] == "0"
    assert os.environ["HF_HUB_OFFLINE"] == "1" and os.environ["YOLO_OFFLINE"] == "0"

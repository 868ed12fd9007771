"""Which visual / proposal backends can run here, and the weight-file checks they share.

:func:`backend_status` answers, without importing torch or loading any weights, whether each
built-in backend is usable on this machine and if not why (package missing, weights path not
set, weights file not found). ``zeropose backends`` prints it.

The helpers below are used by the neural backends themselves: :func:`set_offline_env` (before
importing timm / ultralytics, so that neither tries the network), :func:`import_optional`,
:func:`require_weights_file` and :func:`sha256_file` (backend versions hash the weights, so
templates record which weights made them).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from zeropose.errors import BackendLoadError, NeuralDependencyError

#: Setting / environment variable naming each backend's weight file.
WEIGHT_SETTINGS: dict[str, str] = {
    "dinov2": "ZEROPOSE_DINOV2_WEIGHTS",
    "fastsam": "ZEROPOSE_FASTSAM_WEIGHTS",
    "sam": "ZEROPOSE_SAM_WEIGHTS",
}

# (kind, name, python modules it needs, module implementing it, needs weights)
_BACKENDS: tuple[tuple[str, str, tuple[str, ...], str, bool], ...] = (
    ("visual", "handcrafted", (), "zeropose.visual.handcrafted", False),
    ("visual", "dinov2", ("torch", "timm"), "zeropose.visual.dinov2", True),
    ("proposal", "rgbd", (), "zeropose.discovery.rgbd_segmenter", False),
    ("proposal", "fastsam", ("torch", "torchvision", "ultralytics"), "zeropose.discovery.fastsam", True),
    ("proposal", "sam", ("torch", "segment_anything"), "zeropose.discovery.sam", True),
)

_PIP_NAMES = {"segment_anything": "segment-anything"}


@dataclass(frozen=True)
class BackendStatus:
    """Whether one backend can be built here; ``reason`` says why not (or what it will use)."""

    kind: str  # "visual" | "proposal"
    name: str
    usable: bool
    reason: str


def set_offline_env() -> None:
    """Tell huggingface_hub / timm / ultralytics never to go online (unless the user said otherwise)."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_AUTOINSTALL", "0")


def import_optional(module: str, backend: str):
    """Import ``module`` or raise :class:`NeuralDependencyError` naming the ``[neural]`` extra."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise NeuralDependencyError(backend, _PIP_NAMES.get(module.split(".")[0], module.split(".")[0]), exc) from exc


def torch_device(torch, device: str, backend: str):
    """``torch.device(device)``, refusing (ValueError) a CUDA device on a machine without one."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ValueError(f"{backend}: invalid device {device!r} ({exc})") from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"{backend}: device {device!r} asked for, but torch sees no CUDA device here; use 'cpu'")
    return dev


def require_weights_file(path: str | Path | None, *, setting: str, expected: str) -> Path:
    """Return ``path`` resolved, or raise :class:`BackendLoadError` if it is unset, missing or unreadable."""
    if path is None or str(path).strip() == "":
        raise BackendLoadError(setting=setting, path=path, expected=expected, problem="no weights file given")
    p = Path(path).expanduser()
    if not p.exists():
        raise BackendLoadError(setting=setting, path=path, expected=expected, problem="file not found")
    if not p.is_file():
        raise BackendLoadError(setting=setting, path=path, expected=expected, problem="not a regular file")
    if not os.access(p, os.R_OK):
        raise BackendLoadError(setting=setting, path=path, expected=expected, problem="file is not readable")
    return p.resolve()


def sha256_file(path: str | Path, chunk_size: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(chunk_size):
            h.update(chunk)
    return h.hexdigest()


def _setting(settings: Any, name: str) -> str | None:
    """Look ``name`` (e.g. ZEROPOSE_DINOV2_WEIGHTS) up as given, lower-case, or without the prefix."""
    short = name.lower().removeprefix("zeropose_")
    candidates = (name, name.lower(), short)
    for key in candidates:
        if isinstance(settings, Mapping):
            value = settings.get(key)
        else:
            value = getattr(settings, key, None)
        if value is not None and str(value).strip() != "":
            return str(value)
    return None


def _has_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):  # a parent package missing, or a module without a spec
        return False


def backend_status(settings: Mapping[str, Any] | Any | None = None) -> list[BackendStatus]:
    """Status of every built-in visual and proposal backend.

    ``settings`` is a mapping (or an object with attributes, e.g. pydantic settings) holding the
    weight paths under the names of :data:`WEIGHT_SETTINGS` (``ZEROPOSE_DINOV2_WEIGHTS``, also
    accepted lower-case or without the ``ZEROPOSE_`` prefix: ``dinov2_weights``); ``None`` reads
    the environment. Nothing is imported or loaded: a listed-usable neural backend can still
    fail to load a weight file of the wrong architecture (with a :class:`BackendLoadError`).
    """
    if settings is None:
        settings = os.environ
    out: list[BackendStatus] = []
    for kind, name, modules, impl, needs_weights in _BACKENDS:
        missing = [m for m in modules if not _has_module(m)]
        if missing:
            pkgs = ", ".join(_PIP_NAMES.get(m, m) for m in missing)
            reason = f"package(s) not installed: {pkgs} (install: pip install -e \".[neural]\")"
            out.append(BackendStatus(kind, name, False, reason))
            continue
        if not _has_module(impl):
            out.append(BackendStatus(kind, name, False, f"module {impl} is not present in this install"))
            continue
        if not needs_weights:
            out.append(BackendStatus(kind, name, True, "no weights needed"))
            continue
        setting = WEIGHT_SETTINGS[name]
        path = _setting(settings, setting)
        if path is None:
            out.append(BackendStatus(kind, name, False, f"weights path not set ({setting})"))
            continue
        p = Path(path).expanduser()
        if not p.is_file():
            out.append(BackendStatus(kind, name, False, f"weights file not found: {setting}={path}"))
        elif not os.access(p, os.R_OK):
            out.append(BackendStatus(kind, name, False, f"weights file not readable: {setting}={path}"))
        else:
            out.append(BackendStatus(kind, name, True, f"weights {p} ({p.stat().st_size / 2**20:.1f} MiB)"))
    return out

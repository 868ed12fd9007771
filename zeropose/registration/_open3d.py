"""Lazy import of open3d (about 1 s to import), with an install hint when it is missing."""

from __future__ import annotations

from types import ModuleType


def require_open3d() -> ModuleType:
    """Import and return ``open3d``; raise ``ImportError`` saying what to install if absent."""
    try:
        import open3d  # noqa: PLC0415
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "zeropose.registration needs open3d for FPFH features and the baseline: "
            "pip install open3d-cpu==0.20.0"
        ) from exc
    return open3d

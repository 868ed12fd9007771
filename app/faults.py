"""TEST-ONLY fault injection: make this process die by SIGKILL (like a power cut or the OOM
killer) when it reaches a named point, to test crash recovery.

Inactive unless one of these environment variables is set (never set them in production):

* ``ZEROPOSE_FAULT_POINT=<point>``: the point, for the whole life of the process;
* ``ZEROPOSE_FAULT_FILE=<path>``: the point is read from that file at every hit (missing or
  empty file: inactive), so a test can arm a running server.

Points (see the ``hit`` calls): ``render`` (an onboarding job's first template render),
``embed`` (its visual embedding of the templates), ``blob_write`` (half of a template blob
written and fsynced to its temp file), ``db_commit`` (the job's final transaction flushed but
not committed), ``upload_blob_write`` (half of an uploaded CAD file written to its temp file).
"""

from __future__ import annotations

import os
import signal
from typing import Any

POINTS = ("render", "embed", "blob_write", "db_commit", "upload_blob_write")
_ENV_POINT = "ZEROPOSE_FAULT_POINT"
_ENV_FILE = "ZEROPOSE_FAULT_FILE"


def armed_point() -> str | None:
    """The armed point, or None (the normal case: no variable set)."""
    point = os.environ.get(_ENV_POINT)
    if point:
        return point.strip()
    path = os.environ.get(_ENV_FILE)
    if not path:
        return None
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.read().strip() or None
    except OSError:
        return None


def armed(point: str) -> bool:
    return armed_point() == point


def hit(point: str) -> None:
    """Die here (SIGKILL: no cleanup, no atexit, no flush) when ``point`` is armed."""
    if point not in POINTS:
        raise ValueError(f"unknown fault point {point!r}; known: {', '.join(POINTS)}")
    if armed(point):
        os.kill(os.getpid(), signal.SIGKILL)


class _Tripwire:
    """Forwards every attribute to ``inner``; calling ``method`` first passes ``hit(point)``."""

    def __init__(self, inner: Any, point: str, method: str) -> None:
        self._inner, self._point, self._method = inner, point, method

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._inner, name)
        if name != self._method:
            return attr

        def wrapped(*args: Any, **kwargs: Any) -> Any:
            hit(self._point)
            return attr(*args, **kwargs)

        return wrapped


def wrap(obj: Any, point: str, method: str) -> Any:
    """``obj`` itself when no fault is configured, else a proxy whose ``method`` hits ``point``."""
    if not (os.environ.get(_ENV_POINT) or os.environ.get(_ENV_FILE)):
        return obj
    return _Tripwire(obj, point, method)

"""What a job needs, buildable in any process from settings alone."""

from __future__ import annotations

import os
import socket
import threading
import uuid
from dataclasses import dataclass, field
from typing import Any, Callable

from sqlalchemy.orm import Session, sessionmaker

from app.blobs import BlobStore, LocalBlobStore
from app.metrics import Metrics
from app.settings import Settings


class Lazy:
    """A thread-safe lazily built singleton (a renderer, a visual backend)."""

    def __init__(self, factory: Callable[[], Any]) -> None:
        self._factory = factory
        self._value: Any = None
        self._built = False
        self._lock = threading.Lock()

    def __call__(self) -> Any:
        if not self._built:
            with self._lock:
                if not self._built:
                    self._value = self._factory()
                    self._built = True
        return self._value

    @property
    def built(self) -> bool:
        return self._built

    def close(self) -> None:
        with self._lock:
            if self._built and hasattr(self._value, "close"):
                try:
                    self._value.close()
                except Exception:
                    pass
            self._value, self._built = None, False


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


def _renderer() -> Any:
    from zeropose.render import Renderer

    return Renderer()


@dataclass
class JobDeps:
    """Settings, DB sessions, blob store, and lazily built heavy things shared by the job workers."""

    settings: Settings
    sessions: sessionmaker[Session]
    blobs: BlobStore
    visual: Lazy
    renderer: Lazy = field(default_factory=lambda: Lazy(_renderer))
    on_object_changed: Callable[[str], None] | None = None  # e.g. template cache invalidation
    metrics: Metrics | None = None
    worker: str = field(default_factory=worker_name)

    @classmethod
    def from_settings(cls, settings: Settings, **kw: Any) -> "JobDeps":
        """For a worker process (e.g. Celery): its own engine, blob store and backends."""
        from app.db.engine import make_engine, make_sessionmaker
        from app.services.pool import build_visual_backend

        sessions = make_sessionmaker(make_engine(settings.resolved_database_url))
        blobs = LocalBlobStore(settings.resolved_blob_dir)
        return cls(settings, sessions, blobs, visual=Lazy(lambda: build_visual_backend(settings)), **kw)

    def close(self) -> None:
        self.renderer.close()

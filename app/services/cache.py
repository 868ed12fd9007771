"""In-memory LRU of loaded template sets, bounded by count and bytes, keyed by (object id, version)."""

from __future__ import annotations

import dataclasses
import threading
from collections import OrderedDict
from typing import Any, Callable

import numpy as np


def approx_nbytes(obj: Any, _depth: int = 0) -> int:
    """Bytes of the numpy arrays reachable from ``obj`` (dataclasses, dicts, lists, tuples)."""
    if _depth > 4:
        return 0
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return sum(approx_nbytes(getattr(obj, f.name), _depth + 1) for f in dataclasses.fields(obj))
    if isinstance(obj, dict):
        return sum(approx_nbytes(v, _depth + 1) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(approx_nbytes(v, _depth + 1) for v in obj)
    return 0


class TemplateCache:
    """Thread-safe LRU. ``get(id, version, loader)`` reloads when the stored version differs."""

    def __init__(self, max_items: int, max_bytes: int, on_change: Callable[[int, int], None] | None = None) -> None:
        self.max_items = max_items
        self.max_bytes = max_bytes
        self._items: OrderedDict[str, tuple[int, Any, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self._on_change = on_change
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._items)

    @property
    def nbytes(self) -> int:
        return self._bytes

    def get(self, object_id: str, version: int, loader: Callable[[], Any]) -> Any:
        with self._lock:
            hit = self._items.get(object_id)
            if hit is not None and hit[0] == version:
                self._items.move_to_end(object_id)
                self.hits += 1
                return hit[1]
            self.misses += 1
        value = loader()  # outside the lock: loading can take a while
        size = approx_nbytes(value)
        with self._lock:
            old = self._items.pop(object_id, None)
            if old is not None:
                self._bytes -= old[2]
            if size <= self.max_bytes:
                self._items[object_id] = (version, value, size)
                self._bytes += size
                while len(self._items) > self.max_items or self._bytes > self.max_bytes:
                    _, (_, _, s) = self._items.popitem(last=False)
                    self._bytes -= s
            self._changed()
        return value

    def invalidate(self, object_id: str) -> None:
        with self._lock:
            old = self._items.pop(object_id, None)
            if old is not None:
                self._bytes -= old[2]
            self._changed()

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0
            self._changed()

    def _changed(self) -> None:
        if self._on_change is not None:
            self._on_change(len(self._items), self._bytes)

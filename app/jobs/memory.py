"""Give the memory a finished job freed back to the operating system.

A job renders and embeds in a thread of its own; glibc's allocator keeps what such a thread
freed in that thread's arena, so a service process that has run a few onboarding jobs sits
hundreds of MB above what it uses (measured: ~600 MB against ~390 MB after a trim, 42 lit
templates per job, benchmarks/RELIABILITY.md). ``malloc_trim(0)`` returns the free pages of
every arena. Elsewhere than glibc this is a no-op.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import logging

log = logging.getLogger(__name__)


@functools.lru_cache(maxsize=1)
def _malloc_trim():
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        fn = ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError):  # not glibc (musl, macOS)
        return None
    fn.argtypes, fn.restype = [ctypes.c_size_t], ctypes.c_int
    return fn


def release_free_memory() -> bool:
    """Return freed heap pages to the OS; True if the allocator released any, False otherwise
    (nothing to release, or an allocator without ``malloc_trim``)."""
    fn = _malloc_trim()
    if fn is None:
        return False
    try:
        return bool(fn(0))
    except Exception:  # never let housekeeping fail a job
        log.debug("malloc_trim failed", exc_info=True)
        return False

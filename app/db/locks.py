"""Cross-process mutexes for the few read-then-write sweeps that several replicas run.

On PostgreSQL a transaction-scoped advisory lock (``pg_advisory_xact_lock``) serialises the
holders across every process using the database; elsewhere (SQLite: one host, writes already
serialised by the database) a process-local lock stands in.
"""

from __future__ import annotations

import contextlib
import threading
import zlib
from typing import Iterator

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

_local_locks: dict[str, threading.Lock] = {}
_local_guard = threading.Lock()


def lock_key(name: str) -> int:
    """A stable signed 64-bit advisory-lock key for ``name``."""
    v = zlib.crc32(b"zeropose:" + name.encode())
    return v - (1 << 32) if v >= (1 << 31) else v


@contextlib.contextmanager
def db_mutex(sessions: sessionmaker[Session], name: str, *, wait: bool = True) -> Iterator[bool]:
    """Hold the mutex ``name`` for the ``with`` block; yields False (without holding it) when
    ``wait`` is False and another holder has it. The body uses its own sessions."""
    with sessions() as s:
        if s.get_bind().dialect.name == "postgresql":
            key = lock_key(name)
            if wait:
                s.execute(select(func.pg_advisory_xact_lock(key)))
                got = True
            else:
                got = bool(s.execute(select(func.pg_try_advisory_xact_lock(key))).scalar())
            try:
                yield got
            finally:
                s.rollback()  # ends the transaction: releases the lock
            return
    with _local_guard:
        lock = _local_locks.setdefault(name, threading.Lock())
    got = lock.acquire(blocking=wait)
    try:
        yield got
    finally:
        if got:
            lock.release()

"""Engine and session factory, per dialect.

* SQLite (one host): WAL, foreign keys, a busy timeout; the default pool.
* PostgreSQL (several replicas and workers): a bounded connection pool per process with
  pre-ping (a restarted server or a dropped connection is replaced, not handed out) and
  recycling, a connect timeout, and the process named in ``pg_stat_activity``.
"""

from __future__ import annotations

import os
from pathlib import Path

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

# Per process. An API replica holds a connection only for the length of one repository call;
# a worker uses up to three at once (the job, its heartbeat, a progress update).
PG_POOL_SIZE = 5
PG_MAX_OVERFLOW = 10
PG_POOL_RECYCLE_S = 1800
PG_CONNECT_TIMEOUT_S = 10


def make_engine(url: str) -> Engine:
    """Create the engine for ``url``; for a file SQLite DB the parent folder is created."""
    u = make_url(url)
    backend = u.get_backend_name()
    if backend == "sqlite":
        if u.database and u.database != ":memory:":
            Path(u.database).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn, _record) -> None:  # pragma: no cover - trivial
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.close()

        return engine
    if backend == "postgresql":
        connect_args = {"connect_timeout": PG_CONNECT_TIMEOUT_S, "application_name": f"zeropose-{os.getpid()}"}
        return create_engine(url, pool_pre_ping=True, pool_size=PG_POOL_SIZE, max_overflow=PG_MAX_OVERFLOW,
                             pool_recycle=PG_POOL_RECYCLE_S, pool_use_lifo=True, connect_args=connect_args)
    return create_engine(url, pool_pre_ping=True)


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)

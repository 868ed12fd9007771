"""Alembic from code: upgrade to head, and check that a DB is at head."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine

REPO_ROOT = Path(__file__).resolve().parents[2]
MIGRATIONS_DIR = REPO_ROOT / "migrations"


def alembic_config(url: str) -> Config:
    """An Alembic config for ``url`` that works from any working directory."""
    ini = REPO_ROOT / "alembic.ini"
    cfg = Config(str(ini)) if ini.exists() else Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    cfg.attributes["configure_logging"] = False
    return cfg


# Several API replicas may start at once and all run ``upgrade``: on PostgreSQL they take turns
# under this session-level advisory lock (the later ones then find the schema at head).
MIGRATION_LOCK_KEY = 0x7A65_726F_706F_7365  # "zeropose"


def upgrade(url: str, revision: str = "head") -> None:
    """Migrate the database at ``url`` (creating an SQLite file's folder first)."""
    from app.db.engine import make_engine

    engine = make_engine(url)  # creates the SQLite folder, sets WAL
    try:
        with engine.connect() as conn:
            if conn.dialect.name != "postgresql":
                conn.close()
                command.upgrade(alembic_config(url), revision)
                return
            conn.exec_driver_sql(f"SELECT pg_advisory_lock({MIGRATION_LOCK_KEY})")
            conn.commit()
            try:
                command.upgrade(alembic_config(url), revision)
            finally:
                conn.exec_driver_sql(f"SELECT pg_advisory_unlock({MIGRATION_LOCK_KEY})")
                conn.commit()
    finally:
        engine.dispose()


def head_revision(url: str) -> str | None:
    return ScriptDirectory.from_config(alembic_config(url)).get_current_head()


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def check_at_head(engine: Engine) -> None:
    """Raise RuntimeError when the DB is not migrated to head (the app never creates tables)."""
    head = head_revision(str(engine.url.render_as_string(hide_password=False)))
    cur = current_revision(engine)
    if cur != head:
        raise RuntimeError(
            f"database {engine.url.render_as_string(hide_password=True)} is at revision {cur}, expected {head}; "
            "run `python -m app.cli migrate`"
        )

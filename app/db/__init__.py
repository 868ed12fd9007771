"""Database: engine/session factory, ORM models, Alembic helpers."""

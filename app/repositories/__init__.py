"""Data access (SQLAlchemy 2). Repositories take a Session; the caller owns the transaction."""

from app.repositories.jobs import JobRepository
from app.repositories.keys import ApiKeyRepository
from app.repositories.objects import ObjectRepository

__all__ = ["ApiKeyRepository", "JobRepository", "ObjectRepository"]

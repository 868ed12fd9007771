"""API keys table access."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.models import ApiKey


class ApiKeyRepository:
    def __init__(self, session: Session) -> None:
        self.s = session

    def get(self, key_id: str) -> ApiKey | None:
        return self.s.get(ApiKey, key_id)

    def add(self, key: ApiKey) -> None:
        self.s.add(key)

    def list(self) -> list[ApiKey]:
        return list(self.s.scalars(select(ApiKey).order_by(ApiKey.created_at, ApiKey.id)))

    def count_active(self) -> int:
        return int(self.s.scalar(select(func.count()).select_from(ApiKey).where(ApiKey.revoked_at.is_(None))) or 0)

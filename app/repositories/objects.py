"""Objects table access."""

from __future__ import annotations

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from app.db.models import CadObject, ObjectStatus


class ObjectRepository:
    def __init__(self, session: Session) -> None:
        self.s = session

    def get(self, object_id: str) -> CadObject | None:
        return self.s.get(CadObject, object_id)

    def get_many(self, ids: list[str]) -> dict[str, CadObject]:
        if not ids:
            return {}
        rows = self.s.scalars(select(CadObject).where(CadObject.id.in_(ids)))
        return {o.id: o for o in rows}

    def by_idempotency_key(self, key: str) -> CadObject | None:
        return self.s.scalar(select(CadObject).where(CadObject.idempotency_key == key))

    def add(self, obj: CadObject) -> None:
        self.s.add(obj)

    def delete(self, obj: CadObject) -> None:
        self.s.delete(obj)

    def list(
        self,
        *,
        name: str | None = None,
        external_id: str | None = None,
        status: str | None = None,
        limit: int = 50,
        offset: int = 0,
    ) -> tuple[list[CadObject], int]:
        q = select(CadObject)
        if name is not None:
            q = q.where(CadObject.name == name)
        if external_id is not None:
            q = q.where(CadObject.external_id == external_id)
        if status is not None:
            q = q.where(CadObject.status == status)
        total = self.s.scalar(select(func.count()).select_from(q.subquery())) or 0
        rows = self.s.scalars(q.order_by(CadObject.created_at.desc(), CadObject.id).limit(limit).offset(offset))
        return list(rows), int(total)

    def ready(self) -> list[CadObject]:
        q = select(CadObject).where(CadObject.status == ObjectStatus.READY).order_by(CadObject.created_at, CadObject.id)
        return list(self.s.scalars(q))

    def all(self) -> list[CadObject]:
        return list(self.s.scalars(select(CadObject)))

    def referenced_blob_keys(self) -> set[str]:
        keys: set[str] = set()
        for src, tpl in self.s.execute(select(CadObject.source_blob, CadObject.templates_blob)):
            keys.add(src)
            if tpl:
                keys.add(tpl)
        return keys

    def with_blob(self, key: str) -> CadObject | None:
        return self.s.scalar(select(CadObject).where(or_(CadObject.source_blob == key, CadObject.templates_blob == key)))

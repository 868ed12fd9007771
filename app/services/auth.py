"""API keys: ``zp_<id>_<secret>``; the DB keeps ``id``, a random salt and HMAC-SHA256(salt, secret).

Lookup is by the public ``id`` prefix, the secret is compared in constant time. Roles:
``onboard`` (objects), ``estimate``, ``admin`` (jobs, keys; implies all roles).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import hmac
import re
import secrets
from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from app.db.models import ApiKey, utcnow
from app.repositories.keys import ApiKeyRepository

ROLES = ("onboard", "estimate", "admin")
_KEY_RE = re.compile(r"^zp_([0-9a-f]{12})_([0-9a-f]{48})$")
_DUMMY_SALT = secrets.token_hex(16)
_LAST_USED_EVERY = dt.timedelta(seconds=60)


@dataclass(frozen=True)
class Principal:
    """Who is calling: the key's id, name and roles."""

    key_id: str
    name: str
    roles: frozenset[str]

    def has(self, role: str) -> bool:
        return "admin" in self.roles or role in self.roles


@dataclass(frozen=True)
class CreatedKey:
    key_id: str
    name: str
    roles: tuple[str, ...]
    secret_key: str  # the full key, shown once


def parse_roles(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    items = text.split(",") if isinstance(text, str) else list(text)
    roles = tuple(sorted({r.strip() for r in items if r.strip()}))
    bad = [r for r in roles if r not in ROLES]
    if bad or not roles:
        raise ValueError(f"roles must be a non-empty subset of {', '.join(ROLES)}; got {items}")
    return roles


def _digest(salt: str, secret: str) -> str:
    return hmac.new(bytes.fromhex(salt), secret.encode(), hashlib.sha256).hexdigest()


class AuthService:
    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self.sessions = sessions

    def create_key(self, name: str, roles: str | list[str] | tuple[str, ...]) -> CreatedKey:
        parsed = parse_roles(roles)
        key_id = secrets.token_hex(6)
        secret = secrets.token_hex(24)
        salt = secrets.token_hex(16)
        with self.sessions.begin() as s:
            ApiKeyRepository(s).add(
                ApiKey(id=key_id, name=name, roles=",".join(parsed), salt=salt, secret_hash=_digest(salt, secret),
                       created_at=utcnow())
            )
        return CreatedKey(key_id, name, parsed, f"zp_{key_id}_{secret}")

    def list_keys(self) -> list[ApiKey]:
        with self.sessions() as s:
            return ApiKeyRepository(s).list()

    def revoke(self, key_id: str) -> bool:
        with self.sessions.begin() as s:
            key = ApiKeyRepository(s).get(key_id)
            if key is None or key.revoked_at is not None:
                return False
            key.revoked_at = utcnow()
            return True

    def count_active(self) -> int:
        with self.sessions() as s:
            return ApiKeyRepository(s).count_active()

    def authenticate(self, presented: str | None) -> Principal | None:
        """The principal of a presented key, or None (malformed, unknown, revoked or wrong secret)."""
        if not presented:
            return None
        m = _KEY_RE.match(presented.strip())
        if not m:
            return None
        key_id, secret = m.groups()
        with self.sessions() as s:
            row = ApiKeyRepository(s).get(key_id)
            salt, expected = (row.salt, row.secret_hash) if row is not None else (_DUMMY_SALT, "0" * 64)
            ok = hmac.compare_digest(_digest(salt, secret), expected)  # same work whether the id exists or not
            if row is None or not ok or row.revoked_at is not None:
                return None
            principal = Principal(row.id, row.name, frozenset(row.roles.split(",")))
            now = utcnow()
            if row.last_used_at is None or now - row.last_used_at > _LAST_USED_EVERY:
                row.last_used_at = now
                try:
                    s.commit()
                except Exception:  # a busy DB must not fail authentication
                    s.rollback()
            return principal

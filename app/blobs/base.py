"""The blob store interface. Keys are generated ids (``<kind>/<32 hex>.<ext>``), never user input."""

from __future__ import annotations

import datetime as dt
import re
import uuid
from typing import Iterator, Protocol, runtime_checkable

_KEY_RE = re.compile(r"^(sources|templates)/[0-9a-f]{32}\.[a-z0-9]{1,8}$")
_EXT_RE = re.compile(r"^[a-z0-9]{1,8}$")


class BlobKeyError(ValueError):
    """A key that is not a generated blob key (so it can never name a path outside the store)."""


class BlobNotFound(KeyError):
    """No blob under this key."""


def validate_blob_key(key: str) -> str:
    if not isinstance(key, str) or not _KEY_RE.match(key):
        raise BlobKeyError(f"invalid blob key {key!r}")
    return key


def new_blob_key(kind: str, ext: str) -> str:
    """A fresh key ``<kind>/<uuid hex>.<ext>``; kind is ``sources`` or ``templates``."""
    ext = ext.lower()
    if not _EXT_RE.match(ext):
        ext = "bin"
    return validate_blob_key(f"{kind}/{uuid.uuid4().hex}.{ext}")


@runtime_checkable
class BlobStore(Protocol):
    """Whole-object blob storage. ``put`` is atomic: a reader sees the old blob, or all of the new one."""

    def put(self, key: str, data: bytes) -> None: ...

    def get(self, key: str) -> bytes: ...

    def exists(self, key: str) -> bool: ...

    def delete(self, key: str) -> bool:
        """Remove the blob; False when it did not exist."""
        ...

    def keys(self) -> Iterator[tuple[str, dt.datetime]]:
        """All stored keys with their modification time (UTC)."""
        ...

    def cleanup_temporaries(self) -> int:
        """Remove leftovers of interrupted puts; returns how many."""
        ...

    def ping(self) -> None:
        """Raise when the store is unreachable (used by /readyz)."""
        ...

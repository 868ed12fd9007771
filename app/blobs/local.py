"""Blobs as files under one root folder; writes go to a temp file then ``os.replace``."""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path
from typing import Iterator

from app import faults
from app.blobs.base import BlobKeyError, BlobNotFound, validate_blob_key
from zeropose.onboarding.store import atomic_write_bytes

_TMP_PREFIX = ".tmp-"


class LocalBlobStore:
    """A :class:`~app.blobs.base.BlobStore` in a local folder."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root).resolve()
        self.root.mkdir(parents=True, exist_ok=True)

    def _path(self, key: str) -> Path:
        validate_blob_key(key)
        path = (self.root / key).resolve()
        if self.root not in path.parents:  # belt and braces: the key regex already forbids this
            raise BlobKeyError(f"blob key {key!r} escapes the store")
        return path

    def put(self, key: str, data: bytes) -> None:
        point = "blob_write" if key.startswith("templates/") else "upload_blob_write"

        def crash_point(fh, data: bytes) -> None:
            if faults.armed(point):  # test-only crash point: half the bytes on disk
                fh.write(data[: len(data) // 2])
                fh.flush()
                os.fsync(fh.fileno())
                faults.hit(point)

        atomic_write_bytes(self._path(key), data, tmp_prefix=_TMP_PREFIX, before_write=crash_point)

    def get(self, key: str) -> bytes:
        try:
            return self._path(key).read_bytes()
        except FileNotFoundError:
            raise BlobNotFound(key) from None

    def exists(self, key: str) -> bool:
        return self._path(key).is_file()

    def delete(self, key: str) -> bool:
        try:
            self._path(key).unlink()
            return True
        except FileNotFoundError:
            return False

    def keys(self) -> Iterator[tuple[str, dt.datetime]]:
        for kind_dir in sorted(p for p in self.root.iterdir() if p.is_dir()):
            for f in sorted(kind_dir.iterdir()):
                key = f"{kind_dir.name}/{f.name}"
                try:
                    validate_blob_key(key)
                except BlobKeyError:
                    continue
                mtime = dt.datetime.fromtimestamp(f.stat().st_mtime, dt.timezone.utc)
                yield key, mtime

    def cleanup_temporaries(self) -> int:
        n = 0
        for f in self.root.glob(f"*/{_TMP_PREFIX}*"):
            f.unlink(missing_ok=True)
            n += 1
        return n

    def ping(self) -> None:
        if not self.root.is_dir() or not os.access(self.root, os.W_OK):
            raise OSError(f"blob folder {self.root} is not a writable folder")

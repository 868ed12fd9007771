"""Real storage failures for tests, which run as root (root ignores file permissions, so
``chmod`` proves nothing): a size-limited tmpfs that really fills up (ENOSPC), and a
read-only bind mount over a folder (EROFS, even for root). Needs CAP_SYS_ADMIN; the tests
skip when ``mount`` is not permitted."""

from __future__ import annotations

import contextlib
import errno
import os
import subprocess
from pathlib import Path
from typing import Iterator

import pytest


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(list(args), capture_output=True, text=True)


@contextlib.contextmanager
def tmpfs(path: Path, size_mb: float) -> Iterator[Path]:
    """A fresh tmpfs of ``size_mb`` MiB mounted on ``path`` (skips the test if not permitted)."""
    path.mkdir(parents=True, exist_ok=True)
    r = _run("mount", "-t", "tmpfs", "-o", f"size={int(size_mb * 1024)}k", "tmpfs", str(path))
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root with CAP_SYS_ADMIN): {r.stderr.strip()}")
    try:
        yield path
    finally:
        _run("umount", "-l", str(path))


def fill(path: Path, leave_bytes: int = 0) -> Path:
    """Write a filler file until the file system holds less than ``leave_bytes`` free (ENOSPC
    when 0). Returns the filler (delete it to free the space)."""
    filler = path / "filler.bin"
    chunk = b"\0" * (64 * 1024)
    with open(filler, "wb") as fh:
        while True:
            st = os.statvfs(path)
            free = st.f_bavail * st.f_frsize
            if leave_bytes and free <= leave_bytes + len(chunk):
                break
            try:
                fh.write(chunk)
                fh.flush()
            except OSError as exc:
                assert exc.errno == errno.ENOSPC, exc
                break
    return filler


@contextlib.contextmanager
def read_only(path: Path) -> Iterator[Path]:
    """``path`` read-only for everyone, root included, until the block ends (a read-only bind
    mount of the folder over itself; needs no file of it to be open for writing)."""
    r = _run("mount", "--bind", str(path), str(path))
    if r.returncode != 0:
        pytest.skip(f"cannot bind-mount here: {r.stderr.strip()}")
    r = _run("mount", "-o", "remount,bind,ro", str(path))
    if r.returncode != 0:
        _run("umount", "-l", str(path))
        raise AssertionError(f"remount read-only failed: {r.stderr.strip()}")
    try:
        yield path
    finally:
        _run("umount", "-l", str(path))

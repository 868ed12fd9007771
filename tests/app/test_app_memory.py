"""release_free_memory gives a thread's freed heap back to the OS (glibc), and is a harmless
no-op where the allocator has no malloc_trim."""

from __future__ import annotations

import platform
import threading
from pathlib import Path

import pytest

from app.jobs import memory
from app.jobs.memory import release_free_memory


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise KeyError("VmRSS")


def _churn() -> None:
    # 1 KB blocks go to malloc (pymalloc takes <= 512 B); keeping every 50th pins the arena's
    # top, so glibc cannot shrink the heap by itself when the rest is freed
    blocks = [bytes(1024) for _ in range(150_000)]
    keep = blocks[::50]
    del blocks
    _churn.kept = keep


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's malloc_trim, /proc")
def test_freed_thread_memory_goes_back_to_the_os():
    t = threading.Thread(target=_churn)
    t.start()
    t.join()
    before = rss_mb()
    assert release_free_memory() is True
    after = rss_mb()
    assert before - after > 50, (before, after)  # ~150 MB were freed in the thread's arena
    del _churn.kept


def test_without_malloc_trim_it_is_a_no_op(monkeypatch):
    monkeypatch.setattr(memory, "_malloc_trim", lambda: None)
    assert release_free_memory() is False

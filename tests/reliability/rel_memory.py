"""Resident memory of a process from /proc (Linux): current RSS, and the peak since a reset."""

from __future__ import annotations

from pathlib import Path


def _status_kb(pid: int | str, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def rss_mb(pid: int | str = "self") -> float:
    return _status_kb(pid, "VmRSS") / 1024


def peak_mb(pid: int | str = "self") -> float:
    """VmHWM: the largest RSS since the process started or since :func:`reset_peak`."""
    return _status_kb(pid, "VmHWM") / 1024


def reset_peak(pid: int | str = "self") -> bool:
    """Reset VmHWM to the current RSS (``clear_refs`` 5); False where the kernel refuses."""
    try:
        Path(f"/proc/{pid}/clear_refs").write_text("5")
        return True
    except OSError:
        return False

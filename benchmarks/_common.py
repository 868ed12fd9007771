"""Shared helpers of the benchmark scripts (paths to the shared data, timing, memory)."""

from __future__ import annotations

import os
import re
import resource
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("ZEROPOSE_SHARED", ROOT.parent / "shared"))
REAL = SHARED / "data" / "real"

SHARED_MESHES = {
    "ycbv_obj_000001": (REAL / "meshes/ycbv/obj_000001.ply", "mm"),
    "ycbv_obj_000002": (REAL / "meshes/ycbv/obj_000002.ply", "mm"),
    "hope_000002": (REAL / "meshes/hope/hope_000002.ply", "mm"),
    "tyol_obj_000019": (REAL / "tyol-scene19-frame10/models/obj_000019.ply", "mm"),
    "ycbv_sugar_box_m": (REAL / "ycbv-frames-no-gt/sugar_box/mesh.obj", "m"),
}

YCBV_K = [[1066.778, 0.0, 312.9869], [0.0, 1067.487, 241.3109], [0.0, 0.0, 1.0]]


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def cpu_seconds(pids=()) -> float:
    """CPU time (user + system, s) of this process plus the processes ``pids`` (Linux: read
    from /proc; a process that has gone counts 0). Steadier than wall time on a shared VM."""
    total = time.process_time()
    tick = os.sysconf("SC_CLK_TCK")
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick  # utime, stime (fields 14, 15)
    return total


@contextmanager
def timer(out: dict, key: str):
    t0 = time.perf_counter()
    yield
    out[key] = out.get(key, 0.0) + time.perf_counter() - t0


def table(rows: list[dict], cols: list[str]) -> str:
    """A plain fixed-width table."""
    widths = [max(len(c), *(len(_fmt(r.get(c))) for r in rows)) for c in cols]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths))]
    for r in rows:
        lines.append("  ".join(_fmt(r.get(c)).ljust(w) for c, w in zip(cols, widths)))
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3f}"
    return "" if v is None else str(v)


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """``python -m app.cli serve --dev-key`` on a free loopback port, data under ``workdir``.

    ``env`` adds settings (``ZEROPOSE_*``); ``.url``, ``.key`` (the printed admin key), ``.pid``.
    """

    def __init__(self, workdir: Path, env: dict[str, str], ready_timeout_s: float = 180.0) -> None:
        import httpx

        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.workdir = workdir
        full_env = {**os.environ, "ZEROPOSE_DATA_DIR": str(workdir / "data"), "ZEROPOSE_LOG_LEVEL": "WARNING",
                    "ZEROPOSE_JOB_WORKERS": "1", "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "osmesa"), **env}
        self._out = (workdir / "server-stdout.txt").open("w+")
        self._err = (workdir / "server-stderr.txt").open("w+")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(self.port), "--dev-key"],
            cwd=ROOT, env=full_env, stdout=self._out, stderr=self._err)
        deadline = time.monotonic() + ready_timeout_s
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited: {(workdir / 'server-stderr.txt').read_text()[-2000:]}")
            try:
                if httpx.get(f"{self.url}/readyz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"server not ready after {ready_timeout_s:.0f} s")
            time.sleep(0.2)
        m = re.search(r"admin API key \(shown once\): (zp_\S+)", (workdir / "server-stdout.txt").read_text())
        if not m:
            raise RuntimeError("the server printed no admin key")
        self.key = m.group(1)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def stop(self) -> int | None:
        """SIGTERM, wait up to 60 s, then kill; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._out.close()
        self._err.close()
        return self.proc.returncode

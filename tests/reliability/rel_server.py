"""A real server process (``python -m app.cli serve``) on a free loopback port, restartable on
the same data folder, with its JSON logs kept per start."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]

# Fast jobs, immediate orphan-blob removal, two attempts: what the crash tests rely on.
CRASH_ENV = {
    "ZEROPOSE_DEFAULT_NUM_TEMPLATES": "6",
    "ZEROPOSE_JOB_MAX_ATTEMPTS": "2",
    "ZEROPOSE_JOB_SWEEP_INTERVAL_S": "0.5",
    "ZEROPOSE_JOB_RETRY_BACKOFF_S": "0",
    "ZEROPOSE_ORPHAN_BLOB_GRACE_S": "0",
    "ZEROPOSE_LOG_LEVEL": "INFO",
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """``start()`` / ``kill()`` / ``stop()`` a server on ``data_dir``; ``admin_key`` is the key
    printed by the first start; ``logs(n)`` are the JSON log records of start ``n``."""

    def __init__(self, workdir: Path, env: dict[str, str] | None = None) -> None:
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.data_dir = self.workdir / "data"
        self.env = {**os.environ, "ZEROPOSE_DATA_DIR": str(self.data_dir),
                    "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "osmesa"), **(env or {})}
        self.proc: subprocess.Popen | None = None
        self.port = 0
        self.starts = 0
        self.admin_key: str | None = None
        self._files: list = []

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def client(self, key: str | None = None, timeout: float = 60.0) -> httpx.Client:
        headers = {"Authorization": f"Bearer {key or self.admin_key}"} if (key or self.admin_key) else {}
        return httpx.Client(base_url=self.base, timeout=timeout, headers=headers)

    def start(self, timeout: float = 180.0, env: dict[str, str] | None = None, wait_ready: bool = True
              ) -> "ServerProcess":
        assert self.proc is None or self.proc.poll() is not None, "already running"
        self.starts += 1
        self.port = free_port()
        out = (self.workdir / f"stdout-{self.starts}.txt").open("w+")
        err = (self.workdir / f"stderr-{self.starts}.txt").open("w+")
        self._files += [out, err]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port)], cwd=self.workdir,
            env={**self.env, **(env or {})}, stdout=out, stderr=err,
        )
        deadline = time.monotonic() + timeout
        while wait_ready:
            if self.proc.poll() is not None:
                raise AssertionError(f"server exited with {self.proc.returncode}:\n{self.stderr()[-3000:]}")
            try:
                if httpx.get(f"{self.base}/readyz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise AssertionError(f"server did not become ready in {timeout} s:\n{self.stderr()[-3000:]}")
            time.sleep(0.2)
        if self.admin_key is None and wait_ready:
            m = re.search(r"admin API key \(shown once\): (zp_\S+)", self.stdout())
            assert m, self.stdout()
            self.admin_key = m.group(1)
        return self

    def stdout(self, n: int | None = None) -> str:
        return (self.workdir / f"stdout-{n or self.starts}.txt").read_text()

    def stderr(self, n: int | None = None) -> str:
        return (self.workdir / f"stderr-{n or self.starts}.txt").read_text()

    def all_output(self) -> str:
        return "".join(self.stdout(i) + self.stderr(i) for i in range(1, self.starts + 1))

    def logs(self, n: int | None = None) -> list[dict]:
        out = []
        for line in self.stderr(n).splitlines():
            if line.startswith("{"):
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    pass
        return out

    def wait_exit(self, timeout: float = 120.0) -> int:
        assert self.proc is not None
        return self.proc.wait(timeout)

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def stop(self, timeout: float = 30.0) -> int | None:
        """SIGTERM (graceful), SIGKILL if it does not go."""
        if self.proc is None or self.proc.poll() is not None:
            return None if self.proc is None else self.proc.returncode
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait(10)

    def close(self) -> None:
        self.stop()
        for f in self._files:
            f.close()
        self._files = []

"""A scaled-out service on loopback, as real processes: API replicas (``python -m app.cli serve``)
and Celery workers (``celery -A app.jobs.celery_app worker``) sharing one PostgreSQL database,
one Redis and one blob folder. Used by tests/integration and benchmarks/scale.py."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log: Path
    url: str | None = None  # replicas

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def tail(self, n: int = 3000) -> str:
        try:
            return self.log.read_text(errors="replace")[-n:]
        except OSError:
            return ""

    def kill9(self) -> None:
        """SIGKILL the whole process group (a Celery worker: its main process and pool children)."""
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.popen.wait(30)

    def stop(self, timeout: float = 20.0) -> None:
        if not self.alive():
            return
        try:
            os.killpg(self.popen.pid, signal.SIGTERM)
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill9()
        except ProcessLookupError:
            pass


def parent_pid(pid: int) -> int | None:
    """The parent of ``pid`` (Linux /proc), None when it is gone."""
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return None


@dataclass
class Cluster:
    """Processes sharing ``database_url``, ``redis_url`` and ``root/blobs``. ``env`` holds the
    ZEROPOSE_* settings every process gets (add overrides per process)."""

    root: Path
    database_url: str
    redis_url: str
    env_overrides: dict[str, str] = field(default_factory=dict)
    procs: list[Proc] = field(default_factory=list)
    queue: str = field(default_factory=lambda: f"zp-test-{uuid.uuid4().hex[:8]}")

    def __post_init__(self) -> None:
        self.root.mkdir(parents=True, exist_ok=True)

    @property
    def env(self) -> dict[str, str]:
        base = {
            "ZEROPOSE_DATA_DIR": str(self.root / "data"),
            "ZEROPOSE_BLOB_DIR": str(self.root / "blobs"),
            "ZEROPOSE_DATABASE_URL": self.database_url,
            "ZEROPOSE_REDIS_URL": self.redis_url,
            "ZEROPOSE_CELERY_QUEUE": self.queue,
            "ZEROPOSE_JOB_RUNNER": "celery",
            "ZEROPOSE_LOG_LEVEL": "INFO",
            "ZEROPOSE_LOG_JSON": "true",
            "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "osmesa"),
        }
        return {**base, **self.env_overrides}

    def settings(self, **overrides):
        """Settings equal to what the processes see (for the test's own DB / Celery access)."""
        from app.settings import Settings

        kw = {k[len("ZEROPOSE_"):].lower(): v for k, v in self.env.items() if k.startswith("ZEROPOSE_")}
        return Settings(_env_file=None, **{**kw, **overrides})

    def _spawn(self, name: str, argv: list[str], env: dict[str, str]) -> Proc:
        log = self.root / f"{name}.log"
        fh = log.open("wb")
        popen = subprocess.Popen(argv, cwd=self.root, env={**os.environ, **self.env, **env}, stdout=fh,
                                 stderr=subprocess.STDOUT, start_new_session=True)
        fh.close()
        proc = Proc(name, popen, log)
        self.procs.append(proc)
        return proc

    def start_replica(self, name: str, **env: str) -> Proc:
        port = free_port()
        proc = self._spawn(name, [sys.executable, "-m", "app.cli", "serve", "--port", str(port)], env)
        proc.url = f"http://127.0.0.1:{port}"
        return proc

    def start_worker(self, name: str, *, concurrency: int = 1, pool: str = "prefork", **env: str) -> Proc:
        argv = [sys.executable, "-m", "celery", "-A", "app.jobs.celery_app", "worker", "--pool", pool,
                "--concurrency", str(concurrency), "-n", f"{name}@%h", "-Q", self.queue, "--without-gossip",
                "--without-mingle", "--loglevel", "INFO"]
        return self._spawn(name, argv, env)

    def wait_replicas(self, replicas: list[Proc], timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        for r in replicas:
            while True:
                assert r.alive(), f"replica {r.name} exited:\n{r.tail()}"
                try:
                    if httpx.get(f"{r.url}/readyz", timeout=2).status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                assert time.monotonic() < deadline, f"replica {r.name} not ready:\n{r.tail()}"
                time.sleep(0.2)

    def wait_workers(self, celery_app, workers: list[Proc], timeout: float = 120.0) -> None:
        """Until every worker answers a Celery ping."""
        want = {f"{w.name}@{socket.gethostname()}" for w in workers}
        deadline = time.monotonic() + timeout
        while True:
            for w in workers:
                assert w.alive(), f"worker {w.name} exited:\n{w.tail()}"
            replies = celery_app.control.ping(timeout=1.0) or []
            if want <= {k for r in replies for k in r}:
                return
            assert time.monotonic() < deadline, f"workers not ready: {replies}\n" + "\n".join(w.tail() for w in workers)

    def worker_of(self, job_worker: str | None) -> Proc | None:
        """Which of our worker processes a job's ``worker`` ("host:pid:tag") is (pid or its parent)."""
        if not job_worker:
            return None
        pid = int(job_worker.split(":")[1])
        for p in self.procs:
            if p.pid == pid or p.pid == parent_pid(pid):
                return p
        return None

    def stop(self) -> None:
        for p in reversed(self.procs):
            p.stop()

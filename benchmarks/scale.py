"""Scale-out throughput on loopback, in one run, as ratios:

* estimate throughput: 1 vs 2 API replicas (PostgreSQL, job_runner=celery, pool_size=1 each),
  beside the single-process SQLite setup (job_runner=inprocess);
* onboarding throughput: 1 vs 2 Celery workers (concurrency 1 each), beside the single-process
  SQLite setup (one in-process job thread).

Real processes (``python -m app.cli serve``, ``celery -A app.jobs.celery_app worker``), loopback
only, bounded loops. PostgreSQL and Redis: ``ZEROPOSE_TEST_POSTGRES_URL`` / ``ZEROPOSE_TEST_REDIS_URL``
when set, else private ones started here with scripts/services.sh (and stopped at the end).
The frame is a real YCB-V frame (downsampled by --scale) with the cracker box when shared/ has them,
else a synthetic frame and a box.

Usage: python benchmarks/scale.py [--requests 24] [--clients 4] [--objects 4] [--templates 42] [--scale 4]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import ROOT, table

sys.path.insert(0, str(ROOT / "tests" / "integration"))
sys.path.insert(0, str(ROOT / "tests"))  # pg_helpers
sys.path.insert(0, str(ROOT / "tests" / "app"))

import httpx  # noqa: E402
import numpy as np  # noqa: E402


def _services() -> tuple[str, str, dict | None]:
    """(postgres admin URL, redis URL, handle to stop what we started or None)."""
    pg, redis = os.environ.get("ZEROPOSE_TEST_POSTGRES_URL"), os.environ.get("ZEROPOSE_TEST_REDIS_URL")
    if pg and redis:
        return pg, redis, None
    out = subprocess.run(["bash", "-c", "source scripts/services.sh && services_start >&2 && env"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    env = dict(line.split("=", 1) for line in out.splitlines() if re.match(r"^(ZP_|ZEROPOSE_TEST_)\w+=", line))
    return env["ZEROPOSE_TEST_POSTGRES_URL"], env["ZEROPOSE_TEST_REDIS_URL"], env


def _stop_services(handle: dict | None) -> None:
    if handle:
        subprocess.run(["bash", "-c", "source scripts/services.sh && services_stop"], cwd=ROOT,
                       env={**os.environ, **handle}, check=False)


def _inputs(scale: int) -> tuple[bytes, bytes, bytes, list, str]:
    """(mesh, rgb png, depth png, K, description); the frame downsampled by ``scale``."""
    from svc_helpers import CRACKER_PLY, POSECNN, box_ply, png_bytes, ycbv_frame

    if CRACKER_PLY.exists() and POSECNN.exists():
        rgb, depth, K = ycbv_frame(1, scale=scale)
        return CRACKER_PLY.read_bytes(), rgb, depth, K, f"YCB-V frame 1 at {640 // scale}x{480 // scale}, cracker box"
    h, w = 480 // scale, 640 // scale
    rng = np.random.default_rng(0)
    rgb = png_bytes(rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
    depth = png_bytes(np.full((h, w), 8000, np.uint16))
    f = 1000.0 / scale
    return box_ply(), rgb, depth, [[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]], f"synthetic {w}x{h} frame, box"


class Setup:
    """One deployment: a Cluster plus an admin key and a client per replica."""

    def __init__(self, root: Path, db_url: str, redis: str, *, single: bool, templates: int) -> None:
        from scale_cluster import Cluster

        overrides = {"ZEROPOSE_DEFAULT_NUM_TEMPLATES": str(templates), "ZEROPOSE_POOL_SIZE": "1",
                     "ZEROPOSE_QUEUE_SIZE": "64", "ZEROPOSE_LOG_LEVEL": "WARNING", "ZEROPOSE_JOB_SWEEP_INTERVAL_S": "2"}
        if single:
            overrides.update({"ZEROPOSE_JOB_RUNNER": "inprocess", "ZEROPOSE_DATABASE_URL": "", "ZEROPOSE_JOB_WORKERS": "1"})
        self.cluster = Cluster(root, db_url, redis, env_overrides=overrides)
        self.settings = self.cluster.settings()
        from app.db.engine import make_engine, make_sessionmaker
        from app.db.migrate import upgrade
        from app.services.auth import AuthService

        upgrade(self.settings.resolved_database_url)
        engine = make_engine(self.settings.resolved_database_url)
        self.key = AuthService(make_sessionmaker(engine)).create_key("bench", ["admin"]).secret_key
        engine.dispose()
        self.celery = None
        if not single:
            from app.jobs.celery_app import make_celery

            self.celery = make_celery(self.settings)
        self.replicas: list = []
        self.workers: list = []

    def add_replicas(self, n: int) -> None:
        print(f"  starting {n} replica(s)", file=sys.stderr, flush=True)
        new = [self.cluster.start_replica(f"api{len(self.replicas) + i}") for i in range(n)]
        self.cluster.wait_replicas(new, timeout=180)
        self.replicas += new

    def add_workers(self, n: int) -> None:
        new = [self.cluster.start_worker(f"w{len(self.workers) + i}") for i in range(n)]
        self.cluster.wait_workers(self.celery, new, timeout=180)
        self.workers += new

    def client(self, i: int = 0) -> httpx.Client:
        return httpx.Client(base_url=self.replicas[i % len(self.replicas)].url, headers={"X-API-Key": self.key},
                            timeout=300)

    def close(self) -> None:
        self.cluster.stop()
        if self.celery is not None:
            self.celery.close()


def _upload(http: httpx.Client, data: bytes, name: str, templates: int) -> dict:
    r = http.post("/v1/objects", files={"file": ("m.ply", data)},
                  data={"name": name, "options": json.dumps({"num_templates": templates})})
    assert r.status_code in (200, 202), r.text
    return r.json()


def _wait(http: httpx.Client, job_ids: list[str], timeout: float = 900.0) -> None:
    deadline = time.monotonic() + timeout
    pending = set(job_ids)
    while pending:
        for jid in list(pending):
            job = http.get(f"/v1/jobs/{jid}").json()
            if job["status"] in ("succeeded", "failed", "cancelled"):
                assert job["status"] == "succeeded", job
                pending.discard(jid)
        assert time.monotonic() < deadline, f"jobs not done: {pending}"
        time.sleep(0.1)


def _box(seed: int) -> bytes:
    from svc_helpers import box_ply

    return box_ply(seed=seed)


def estimate_throughput(setup: Setup, oid: str, frame: tuple, requests: int, clients: int) -> dict:
    print(f"  estimates on {len(setup.replicas)} replica(s)", file=sys.stderr, flush=True)
    rgb, depth, K = frame
    params = json.dumps({"K": K, "depth_scale": 0.1, "object_ids": [oid]})
    http = [setup.client(i) for i in range(len(setup.replicas))]
    for h in http:  # warm: templates cached, estimator touched
        for _ in range(2):
            r = h.post("/v1/estimate", files={"rgb": ("r.png", rgb), "depth": ("d.png", depth)}, data={"params": params})
            assert r.status_code == 200, r.text

    def one(i: int) -> float:
        t = time.perf_counter()
        r = http[i % len(http)].post("/v1/estimate", files={"rgb": ("r.png", rgb), "depth": ("d.png", depth)},
                                     data={"params": params})
        assert r.status_code == 200, r.text
        return time.perf_counter() - t

    t0 = time.perf_counter()
    with cf.ThreadPoolExecutor(clients) as ex:
        lat = sorted(ex.map(one, range(requests)))
    wall = time.perf_counter() - t0
    for h in http:
        h.close()
    return {"req_per_s": requests / wall, "p50_s": lat[len(lat) // 2], "wall_s": wall}


def onboarding_throughput(setup: Setup, objects: int, templates: int, seed0: int) -> dict:
    print(f"  onboarding with {len(setup.workers) or 1} worker(s)", file=sys.stderr, flush=True)
    http = setup.client(0)
    n_warm = max(1, len(setup.workers))  # every worker renders once before the clock starts
    warm = [_upload(http, _box(seed0 + 900 + i), f"warm{i}", 6)["job"]["id"] for i in range(n_warm)]
    _wait(http, warm)
    t0 = time.perf_counter()
    jobs = [_upload(http, _box(seed0 + i), f"bench{i}", templates)["job"]["id"] for i in range(objects)]
    _wait(http, jobs)
    wall = time.perf_counter() - t0
    http.close()
    return {"objects_per_min": 60.0 * objects / wall, "wall_s": wall, "ran_on": _ran_on(setup, jobs)}


def _ran_on(setup: Setup, job_ids: list[str]) -> int:
    """How many distinct worker processes ran these jobs."""
    from sqlalchemy import select

    from app.db.engine import make_engine
    from app.db.models import Job

    engine = make_engine(setup.settings.resolved_database_url)
    with engine.connect() as conn:
        workers = set(conn.scalars(select(Job.worker).where(Job.id.in_(job_ids))))
    engine.dispose()
    return len(workers)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--requests", type=int, default=24, help="estimate requests per setup")
    ap.add_argument("--clients", type=int, default=4, help="concurrent estimate clients")
    ap.add_argument("--objects", type=int, default=4, help="objects onboarded per setup")
    ap.add_argument("--templates", type=int, default=42, help="templates per onboarded object")
    ap.add_argument("--scale", type=int, default=4, choices=(1, 2, 4), help="frame downsampling")
    args = ap.parse_args()
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    from pg_helpers import create_database, drop_database

    pg, redis, handle = _services()
    mesh, rgb, depth, K, what = _inputs(args.scale)
    frame = (rgb, depth, K)
    rows: list[dict] = []
    load0 = os.getloadavg()[0]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            # -- single process, SQLite, in-process jobs --------------------------------------------
            single = Setup(Path(tmp) / "single", "", redis, single=True, templates=6)
            try:
                single.add_replicas(1)
                http = single.client()
                cr = _upload(http, mesh, "target", 6)
                _wait(http, [cr["job"]["id"]])
                est = estimate_throughput(single, cr["object"]["id"], frame, args.requests, args.clients)
                rows.append({"setup": "sqlite, 1 process", "what": "estimate", **est})
                onb = onboarding_throughput(single, args.objects, args.templates, 1000)
                rows.append({"setup": "sqlite, 1 process (1 job thread)", "what": "onboard", **onb})
            finally:
                single.close()

            # -- PostgreSQL + Redis + Celery ----------------------------------------------------------
            url = create_database(pg)
            scaled = Setup(Path(tmp) / "scaled", url, redis, single=False, templates=6)
            try:
                scaled.add_replicas(1)
                scaled.add_workers(1)
                http = scaled.client()
                cr = _upload(http, mesh, "target", 6)
                _wait(http, [cr["job"]["id"]])
                oid = cr["object"]["id"]
                onb1 = onboarding_throughput(scaled, args.objects, args.templates, 2000)
                rows.append({"setup": "postgres+celery, 1 worker", "what": "onboard", **onb1})
                scaled.add_workers(1)
                onb2 = onboarding_throughput(scaled, args.objects, args.templates, 3000)
                rows.append({"setup": "postgres+celery, 2 workers", "what": "onboard", **onb2})
                for w in scaled.workers:  # estimates only from here on
                    w.stop()
                est1 = estimate_throughput(scaled, oid, frame, args.requests, args.clients)
                rows.append({"setup": "postgres, 1 replica", "what": "estimate", **est1})
                scaled.add_replicas(1)
                est2 = estimate_throughput(scaled, oid, frame, args.requests, args.clients)
                rows.append({"setup": "postgres, 2 replicas", "what": "estimate", **est2})
            finally:
                scaled.close()
                drop_database(pg, url)
    finally:
        _stop_services(handle)
    print(table(rows, ["setup", "what", "req_per_s", "p50_s", "objects_per_min", "ran_on", "wall_s"]))
    print(f"estimate throughput, 2 replicas / 1 replica: {est2['req_per_s'] / est1['req_per_s']:.2f}x; "
          f"1 replica / single-process sqlite: {est1['req_per_s'] / est['req_per_s']:.2f}x")
    print(f"onboarding throughput, 2 workers / 1 worker: {onb2['objects_per_min'] / onb1['objects_per_min']:.2f}x; "
          f"1 worker / single-process sqlite: {onb1['objects_per_min'] / onb['objects_per_min']:.2f}x")
    print(f"({os.cpu_count()} CPUs; load average {load0:.1f} at start, {os.getloadavg()[0]:.1f} at end; "
          f"{args.requests} estimates from {args.clients} clients on a {what}; "
          f"{args.objects} objects x {args.templates} templates)")


if __name__ == "__main__":
    main()

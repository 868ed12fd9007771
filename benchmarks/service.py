"""Overhead and throughput of the HTTP service against the library called in-process.

Starts ``python -m app.cli serve --dev-key`` on a free loopback port with a temporary
``ZEROPOSE_DATA_DIR``, uploads the YCB-V cracker box (obj_000002, mm, 42 templates), waits for
its onboarding job, then posts the real YCB-V posecnn frames 000001..000005 (depth 0.1 mm) to
``POST /v1/estimate``: first with 1 client (for the overhead figure), then with ``--clients``
concurrent clients (throughput, latency percentiles, per-stage split, errors by status).
Baseline in the same run: the same frames, ``Estimator().estimate(Frame.create(...), [ts])``
called sequentially in this process on templates from ``onboard(load_mesh(...))``. The
library time excludes PNG decoding; the service latency includes it (and HTTP, multipart,
auth, DB lookups, the pool), so decoding counts as service overhead.

    python benchmarks/service.py [--clients 2] [--requests 20] [--pool-size 1]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import shutil
import tempfile
import time
from collections import Counter
from pathlib import Path

import httpx
import numpy as np

from _common import REAL, YCBV_K, ServerProcess, peak_rss_mb, table

MESH = REAL / "meshes/ycbv/obj_000002.ply"
POSECNN = REAL / "ycbv-frames-no-gt/posecnn"
FRAMES = [(POSECNN / f"{i:06d}-color.png", POSECNN / f"{i:06d}-depth.png") for i in range(1, 6)]
DEPTH_SCALE = 0.1
NUM_TEMPLATES = 42
TIMEOUT = httpx.Timeout(300.0, connect=10.0)
STAGES = ["discovery", "proposals", "embedding", "orientation", "registration", "total",
          "decode_s", "templates_s", "queue_s", "request_s"]


def start_server(workdir: Path, pool_size: int, queue_size: int) -> ServerProcess:
    return ServerProcess(workdir, {"ZEROPOSE_POOL_SIZE": str(pool_size), "ZEROPOSE_QUEUE_SIZE": str(queue_size),
                                   "ZEROPOSE_REQUEST_TIMEOUT_S": "240"}, ready_timeout_s=240.0)


def _client(url: str, key: str, n: int) -> httpx.AsyncClient:
    limits = httpx.Limits(max_connections=n + 2, max_keepalive_connections=n + 2)
    return httpx.AsyncClient(base_url=url, headers={"Authorization": f"Bearer {key}"}, limits=limits,
                             timeout=TIMEOUT, trust_env=False)


async def onboard_via_http(url: str, key: str) -> tuple[str, dict]:
    async with _client(url, key, 1) as http:
        r = await http.post("/v1/objects", files={"file": (MESH.name, MESH.read_bytes())},
                            data={"name": MESH.stem, "units": "mm", "options": json.dumps({"num_templates": NUM_TEMPLATES})})
        r.raise_for_status()
        body = r.json()
        job_id, deadline = body["job"]["id"], time.monotonic() + 1800
        while True:
            job = (await http.get(f"/v1/jobs/{job_id}")).json()
            if job["status"] == "succeeded":
                return body["object"]["id"], job
            if job["status"] in ("failed", "cancelled"):
                raise RuntimeError(f"onboarding job {job['status']}: {job.get('error')}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"onboarding job still {job['status']}")
            await asyncio.sleep(0.5)


async def run_clients(url: str, key: str, object_id: str, frames: list[tuple[bytes, bytes]], clients: int,
                      requests: int) -> dict:
    """``requests`` estimates spread over ``clients`` closed-loop clients; returns samples and wall time."""
    params = json.dumps({"K": [v for row in YCBV_K for v in row], "depth_scale": DEPTH_SCALE,
                         "object_ids": [object_id]})
    counter = iter(range(requests))
    samples: list[dict] = []

    async def one_client(http: httpx.AsyncClient) -> None:
        for i in counter:
            rgb, depth = frames[i % len(frames)]
            t0 = time.perf_counter()
            try:
                r = await http.post("/v1/estimate", files={"rgb": ("rgb.png", rgb, "image/png"),
                                                           "depth": ("depth.png", depth, "image/png")},
                                    data={"params": params})
                status, timings = r.status_code, (r.json().get("timings", {}) if r.status_code == 200 else {})
            except httpx.HTTPError as exc:
                status, timings = 0, {"error": type(exc).__name__}
            samples.append({"latency_s": time.perf_counter() - t0, "status": status, "timings": timings})

    async with _client(url, key, clients) as http:
        t0 = time.perf_counter()
        await asyncio.gather(*(one_client(http) for _ in range(clients)))
        wall = time.perf_counter() - t0
    return {"samples": samples, "wall_s": wall, "clients": clients}


async def warm_service(url: str, key: str, object_id: str, frames: list[tuple[bytes, bytes]]) -> None:
    await run_clients(url, key, object_id, frames[:1], 1, 1)


def library_baseline(frames: list[tuple[Path, Path]], requests: int) -> dict:
    from zeropose.io import read_depth, read_rgb
    from zeropose.mesh import load_mesh
    from zeropose.onboarding import OnboardingConfig, onboard
    from zeropose.pipeline import Estimator, Frame

    t0 = time.perf_counter()
    ts = onboard(load_mesh(MESH, units="mm"), OnboardingConfig(num_templates=NUM_TEMPLATES), object_id=MESH.stem)
    t_onboard = time.perf_counter() - t0
    arrays = [(read_rgb(c), read_depth(d)) for c, d in frames]
    K = np.array(YCBV_K, dtype=np.float64)
    est = Estimator()
    est.estimate(Frame.create(*arrays[0], K, DEPTH_SCALE), [ts])  # warm: imports, caches
    times = []
    for i in range(requests):
        rgb, depth = arrays[i % len(arrays)]
        t = time.perf_counter()
        est.estimate(Frame.create(rgb, depth, K, DEPTH_SCALE), [ts])
        times.append(time.perf_counter() - t)
    return {"times": times, "onboard_s": t_onboard}


def summarize(name: str, run: dict) -> dict:
    ok = [s for s in run["samples"] if s["status"] == 200]
    lat = np.array([s["latency_s"] for s in run["samples"]]) * 1000
    errors = Counter(s["status"] for s in run["samples"] if s["status"] != 200)
    return {"run": name, "clients": run["clients"], "requests": len(run["samples"]), "ok": len(ok),
            "req_per_s": len(ok) / run["wall_s"], "mean_ms": float(lat.mean()),
            "p50_ms": float(np.percentile(lat, 50)), "p95_ms": float(np.percentile(lat, 95)),
            "p99_ms": float(np.percentile(lat, 99)),
            "errors": ", ".join(f"{k}x{v}" for k, v in sorted(errors.items())) or "none"}


def stage_rows(runs: list[tuple[str, dict]]) -> list[dict]:
    rows = []
    for name, run in runs:
        ok = [s["timings"] for s in run["samples"] if s["status"] == 200]
        row = {"run": name}
        for k in STAGES:
            vals = [t[k] for t in ok if k in t]
            row[k.removesuffix("_s")] = float(np.mean(vals)) * 1000 if vals else None
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clients", type=int, default=2)
    ap.add_argument("--requests", type=int, default=20)
    ap.add_argument("--pool-size", type=int, default=1)
    ap.add_argument("--queue-size", type=int, default=8)
    args = ap.parse_args()
    if args.clients < 1 or args.requests < 1:
        raise SystemExit("--clients and --requests must be >= 1")
    frame_bytes = [(c.read_bytes(), d.read_bytes()) for c, d in FRAMES]
    workdir = Path(tempfile.mkdtemp(prefix="zeropose-service-bench-"))
    server = None
    try:
        t0 = time.perf_counter()
        server = start_server(workdir, args.pool_size, args.queue_size)
        print(f"server ready on {server.url} in {time.perf_counter() - t0:.1f} s (pid {server.proc.pid})")
        t0 = time.perf_counter()
        object_id, job = asyncio.run(onboard_via_http(server.url, server.key))
        print(f"onboarded {object_id} over HTTP in {time.perf_counter() - t0:.1f} s "
              f"(job run_s {job['timings'].get('run_s', float('nan')):.1f})")

        base = library_baseline(FRAMES, args.requests)
        lib_ms = np.array(base["times"]) * 1000
        print(f"library onboarding in-process: {base['onboard_s']:.1f} s")

        asyncio.run(warm_service(server.url, server.key, object_id, frame_bytes))
        one = asyncio.run(run_clients(server.url, server.key, object_id, frame_bytes, 1, args.requests))
        many = asyncio.run(run_clients(server.url, server.key, object_id, frame_bytes, args.clients, args.requests))
    finally:
        rc = server.stop() if server is not None else None
        shutil.rmtree(workdir, ignore_errors=True)
    print(f"server stopped (exit code {rc}); temp dir removed")

    lib_row = {"run": "library (in-process)", "clients": 1, "requests": len(lib_ms), "ok": len(lib_ms),
               "req_per_s": len(lib_ms) / (lib_ms.sum() / 1000), "mean_ms": float(lib_ms.mean()),
               "p50_ms": float(np.percentile(lib_ms, 50)), "p95_ms": float(np.percentile(lib_ms, 95)),
               "p99_ms": float(np.percentile(lib_ms, 99)), "errors": "none"}
    rows = [lib_row, summarize("service 1 client", one), summarize(f"service {args.clients} clients", many)]
    print()
    print(table(rows, ["run", "clients", "requests", "ok", "req_per_s", "mean_ms", "p50_ms", "p95_ms", "p99_ms",
                       "errors"]))
    print("\nper-stage mean, ms (from the response's timings; request = server-side request time)")
    print(table(stage_rows([("service 1 client", one), (f"service {args.clients} clients", many)]),
                ["run", *[k.removesuffix("_s") for k in STAGES]]))
    overhead = (rows[1]["mean_ms"] - lib_row["mean_ms"]) / lib_row["mean_ms"]
    n_err = sum(1 for s in one["samples"] + many["samples"] if s["status"] != 200)
    print(f"\nservice overhead at 1 client: {overhead * 100:+.1f}% "
          f"(service mean {rows[1]['mean_ms']:.1f} ms vs library mean {lib_row['mean_ms']:.1f} ms); errors: {n_err}")
    print("target: <= 10% overhead, zero errors")
    print(f"client+library process peak RSS: {peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main()

"""Load test of the HTTP service on loopback, with a bounded asyncio client (httpx).

Phase ``sustain``: closed-loop /v1/estimate traffic at the pool's capacity (as many requests
in flight as warm estimators) while onboarding jobs run one after another. Phase
``overload``: open-loop arrivals at ``overload_factor`` x the throughput measured in
``sustain``; what the pool cannot admit must come back as fast 503s with Retry-After, not as
timeouts. Recorded: throughput, latency p50/p95/p99, errors by status, the server's RSS over
time (/proc/<pid>/status), onboarding jobs finished.

    python benchmarks/load.py                              # 3 min at capacity, then 1 min at 3x
    python benchmarks/load.py --sustain-s 30 --overload-s 15 --scale 2 --json load.json
    python benchmarks/load.py --url http://127.0.0.1:8000 --key zp_... --server-pid 1234

Frame: YCB-V posecnn 000001 (depth 0.1 mm units), object: the YCB-V cracker box (mm).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import io
import json
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # also when loaded from a file path (tests)
from _common import REAL, YCBV_K, ServerProcess  # noqa: E402

POSECNN = REAL / "ycbv-frames-no-gt" / "posecnn"
MESHES = REAL / "meshes" / "ycbv"


@dataclass(frozen=True)
class LoadConfig:
    """What to run. Durations in seconds; ``scale`` downsamples the frame (2: 320x240)."""

    sustain_s: float = 180.0
    overload_s: float = 60.0
    overload_factor: float = 3.0
    scale: int = 1
    frame_index: int = 1
    pool_size: int = 1
    queue_size: int = 4
    request_timeout_s: float = 60.0
    onboarding_jobs: bool = True  # keep one onboarding job running during ``sustain``
    num_templates: int = 42
    max_instances: int | None = 1  # estimate option (None: the service's default)
    max_in_flight: int = 64  # the client's own bound during overload
    rss_interval_s: float = 0.5
    url: str | None = None  # an existing server (then key and server_pid too)
    key: str | None = None
    server_pid: int | None = None


@dataclass
class Sample:
    phase: str
    t: float  # start, s since the run began
    latency_s: float
    status: int  # 0: no response (timeout / transport error)
    error: str = ""
    retry_after: str | None = None


@dataclass
class Run:
    config: LoadConfig
    samples: list[Sample] = field(default_factory=list)
    rss: list[tuple[float, str, float]] = field(default_factory=list)  # (t, phase, MB)
    jobs: list[dict] = field(default_factory=list)
    info: dict = field(default_factory=dict)


# -- the frame and the server -------------------------------------------------------------------


def load_frame(index: int, scale: int) -> tuple[bytes, bytes, list[list[float]]]:
    from PIL import Image

    rgb = (POSECNN / f"{index:06d}-color.png").read_bytes()
    depth = (POSECNN / f"{index:06d}-depth.png").read_bytes()
    if scale == 1:
        return rgb, depth, YCBV_K

    def png(a: np.ndarray) -> bytes:
        buf = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(a)).save(buf, format="PNG")
        return buf.getvalue()

    a = np.asarray(Image.open(io.BytesIO(rgb)).convert("RGB"))[::scale, ::scale]
    d = np.asarray(Image.open(io.BytesIO(depth)))[::scale, ::scale].astype(np.uint16)
    K = [[YCBV_K[0][0] / scale, 0.0, YCBV_K[0][2] / scale], [0.0, YCBV_K[1][1] / scale, YCBV_K[1][2] / scale],
         [0.0, 0.0, 1.0]]
    return png(a), png(d), K


def start_server(cfg: LoadConfig, workdir: Path) -> ServerProcess:
    """The service with this run's pool, queue, timeout and template settings."""
    return ServerProcess(workdir, {
        "ZEROPOSE_POOL_SIZE": str(cfg.pool_size), "ZEROPOSE_QUEUE_SIZE": str(cfg.queue_size),
        "ZEROPOSE_REQUEST_TIMEOUT_S": str(cfg.request_timeout_s), "ZEROPOSE_DEFAULT_NUM_TEMPLATES": str(cfg.num_templates),
    })


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


# -- the client ---------------------------------------------------------------------------------


class Client:
    def __init__(self, url: str, key: str, cfg: LoadConfig, run: Run) -> None:
        limits = httpx.Limits(max_connections=cfg.max_in_flight + 8, max_keepalive_connections=cfg.max_in_flight + 8)
        self.http = httpx.AsyncClient(base_url=url, headers={"Authorization": f"Bearer {key}"}, limits=limits,
                                      timeout=httpx.Timeout(cfg.request_timeout_s + 10, connect=10))
        self.cfg, self.run = cfg, run
        self.t0 = time.monotonic()
        self.phase = "setup"

    def now(self) -> float:
        return time.monotonic() - self.t0

    async def upload(self, path: Path, options: dict) -> dict:
        r = await self.http.post("/v1/objects", files={"file": (path.name, path.read_bytes())},
                                 data={"name": path.stem, "units": "mm", "options": json.dumps(options)})
        r.raise_for_status()
        return r.json()

    async def wait_job(self, job_id: str, timeout: float = 1800) -> dict:
        t0 = time.monotonic()
        while True:
            job = (await self.http.get(f"/v1/jobs/{job_id}")).json()
            if job["status"] in ("succeeded", "failed", "cancelled"):
                return job
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"job {job_id} still {job['status']}")
            await asyncio.sleep(0.5)

    async def estimate(self, files: dict, params: str) -> Sample:
        t = self.now()
        t0 = time.perf_counter()
        try:
            r = await self.http.post("/v1/estimate", files=files, data={"params": params})
            s = Sample(self.phase, t, time.perf_counter() - t0, r.status_code, retry_after=r.headers.get("retry-after"))
            if r.status_code != 200:
                s.error = r.json().get("code", "") if r.headers.get("content-type", "").startswith(
                    "application/problem+json") else r.text[:80]
        except httpx.TimeoutException as exc:
            s = Sample(self.phase, t, time.perf_counter() - t0, 0, f"timeout: {type(exc).__name__}")
        except httpx.TransportError as exc:
            s = Sample(self.phase, t, time.perf_counter() - t0, 0, f"transport: {type(exc).__name__}")
        self.run.samples.append(s)
        return s


async def _sample_rss(client: Client, pid: int | None, stop: asyncio.Event) -> None:
    while not stop.is_set() and pid:
        try:
            client.run.rss.append((round(client.now(), 2), client.phase, rss_mb(pid)))
        except OSError:
            return
        try:
            await asyncio.wait_for(stop.wait(), client.cfg.rss_interval_s)
        except asyncio.TimeoutError:
            pass


async def _onboarding_loop(client: Client, stop: asyncio.Event) -> None:
    """One onboarding job at a time until ``stop``: both meshes, 42 and 162 templates, lit and
    flat, each upload a new object (trailing newlines make new bytes)."""
    variants = [(MESHES / name, {"num_templates": n, "shading": sh})
                for n in (42, 162) for sh in ("lit", "flat") for name in ("obj_000001.ply", "obj_000002.ply")]
    i = 0
    while not stop.is_set():
        path, options = variants[i % len(variants)]
        i += 1
        r = await client.http.post("/v1/objects", files={"file": (path.name, path.read_bytes() + b"\n" * i)},
                                   data={"name": f"{path.stem}-{i}", "units": "mm", "options": json.dumps(options)})
        r.raise_for_status()
        job = r.json()["job"]
        t0 = time.monotonic()
        while not stop.is_set():
            job = (await client.http.get(f"/v1/jobs/{job['id']}")).json()
            if job["status"] in ("succeeded", "failed", "cancelled"):
                break
            await asyncio.sleep(0.5)
        client.run.jobs.append({"mesh": path.name, **options, "status": job["status"],
                                "wall_s": round(time.monotonic() - t0, 1)})


async def run_load(cfg: LoadConfig) -> Run:
    run = Run(cfg)
    server = None
    tmp = tempfile.TemporaryDirectory(prefix="zeropose-load-")
    try:
        if cfg.url:
            url, key, pid = cfg.url, cfg.key, cfg.server_pid
        else:
            server = start_server(cfg, Path(tmp.name))
            url, key, pid = server.url, server.key, server.pid
        client = Client(url, key, cfg, run)
        stop_rss = asyncio.Event()
        rss_task = asyncio.create_task(_sample_rss(client, pid, stop_rss))
        try:
            await _run_phases(client, cfg, run)
        finally:
            stop_rss.set()
            await rss_task
            await client.http.aclose()
    finally:
        if server is not None:
            run.info["server_exit"] = server.stop()
        tmp.cleanup()
    return run


async def _run_phases(client: Client, cfg: LoadConfig, run: Run) -> None:
    rgb, depth, K = load_frame(cfg.frame_index, cfg.scale)
    t0 = time.monotonic()
    created = await client.upload(MESHES / "obj_000002.ply", {"num_templates": cfg.num_templates})
    job = await client.wait_job(created["job"]["id"])
    if job["status"] != "succeeded":
        raise RuntimeError(f"onboarding the cracker box failed: {job}")
    run.info["onboard_s"] = round(time.monotonic() - t0, 2)
    oid = created["object"]["id"]
    files = {"rgb": ("rgb.png", rgb, "image/png"), "depth": ("depth.png", depth, "image/png")}
    options = {"max_instances": cfg.max_instances} if cfg.max_instances else {}
    params = json.dumps({"K": K, "depth_scale": 0.1, "object_ids": [oid], "options": options})
    run.info["frame"] = f"posecnn {cfg.frame_index:06d}, {640 // cfg.scale}x{480 // cfg.scale}"

    client.phase = "warmup"
    warm = [await client.estimate(files, params) for _ in range(3)]
    if any(s.status != 200 for s in warm):
        raise RuntimeError(f"warm-up failed: {[(s.status, s.error) for s in warm]}")
    run.info["service_s"] = round(float(np.median([s.latency_s for s in warm])), 3)

    # sustain: exactly pool_size requests in flight, all the time
    client.phase = "sustain"
    stop_jobs = asyncio.Event()
    jobs_task = asyncio.create_task(_onboarding_loop(client, stop_jobs)) if cfg.onboarding_jobs else None
    end = time.monotonic() + cfg.sustain_s

    async def closed_loop() -> None:
        while time.monotonic() < end:
            await client.estimate(files, params)

    t_sustain = time.monotonic()
    await asyncio.gather(*(closed_loop() for _ in range(cfg.pool_size)))
    sustain_wall = time.monotonic() - t_sustain
    stop_jobs.set()
    if jobs_task is not None:
        await jobs_task
    ok = sum(1 for s in run.samples if s.phase == "sustain" and s.status == 200)
    run.info["sustain_rps"] = round(ok / sustain_wall, 3)
    # capacity: the better of what sustain achieved (onboarding competing) and the idle pool
    capacity = max(ok / sustain_wall, cfg.pool_size / run.info["service_s"], 1e-3)
    run.info["capacity_rps"] = round(capacity, 3)

    # overload: open loop at factor x capacity, bounded in flight by the client
    client.phase = "overload"
    rate = cfg.overload_factor * capacity
    run.info["overload_rps"] = round(rate, 3)
    gate = asyncio.Semaphore(cfg.max_in_flight)
    tasks: list[asyncio.Task] = []
    throttled = 0

    async def one() -> None:
        try:
            await client.estimate(files, params)
        finally:
            gate.release()

    start = time.monotonic()
    n = 0
    while True:
        due = start + n / rate
        if due - start >= cfg.overload_s:
            break
        delay = due - time.monotonic()
        if delay > 0:
            await asyncio.sleep(delay)
        if gate.locked():
            throttled += 1
        await gate.acquire()
        tasks.append(asyncio.create_task(one()))
        n += 1
    await asyncio.gather(*tasks)
    run.info["overload_client_throttled"] = throttled
    client.phase = "done"


# -- the report -----------------------------------------------------------------------------------


def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 3) if values else None


def summarize(run: Run) -> dict:
    out: dict = {"config": dataclasses.asdict(run.config), "info": run.info, "phases": {}, "jobs": run.jobs}
    for phase in ("warmup", "sustain", "overload"):
        ss = [s for s in run.samples if s.phase == phase]
        if not ss:
            continue
        span = (max(s.t + s.latency_s for s in ss) - min(s.t for s in ss)) or 1e-9
        ok = [s.latency_s for s in ss if s.status == 200]
        busy = [s for s in ss if s.status == 503]
        by_status: dict[str, int] = {}
        for s in ss:
            k = str(s.status) if s.status else s.error.split(":")[0]
            by_status[k] = by_status.get(k, 0) + 1
        out["phases"][phase] = {
            "requests": len(ss), "wall_s": round(span, 1), "ok_per_s": round(len(ok) / span, 3),
            "by_status": by_status, "error_rate": round(1 - len(ok) / len(ss), 4),
            "ok_p50_s": _pct(ok, 50), "ok_p95_s": _pct(ok, 95), "ok_p99_s": _pct(ok, 99),
            "ok_max_s": round(max(ok), 3) if ok else None,
            "busy_503_p50_s": _pct([s.latency_s for s in busy], 50),
            "busy_503_p99_s": _pct([s.latency_s for s in busy], 99),
            "busy_503_with_retry_after": sum(1 for s in busy if s.retry_after),
            "codes": sorted({s.error for s in ss if s.error}),
        }
    if run.rss:
        out["rss_mb"] = {"start": round(run.rss[0][2], 1), "max": round(max(r[2] for r in run.rss), 1),
                         "end": round(run.rss[-1][2], 1)}
        step = max(1, len(run.rss) // 24)
        out["rss_curve"] = [{"t_s": t, "phase": p, "rss_mb": round(m, 1)} for t, p, m in run.rss[::step]]
    return out


def markdown(summary: dict) -> str:
    lines = ["| phase | requests | ok/s | p50 s | p95 s | p99 s | by status | 503 p99 s | 503 with Retry-After |",
             "|---|---|---|---|---|---|---|---|---|"]
    for phase, p in summary["phases"].items():
        lines.append(f"| {phase} | {p['requests']} | {p['ok_per_s']} | {p['ok_p50_s']} | {p['ok_p95_s']} | "
                     f"{p['ok_p99_s']} | {p['by_status']} | {p['busy_503_p99_s']} | {p['busy_503_with_retry_after']} |")
    if "rss_curve" in summary:
        lines += ["", "| t (s) | phase | server RSS (MB) |", "|---|---|---|"]
        lines += [f"| {r['t_s']} | {r['phase']} | {r['rss_mb']} |" for r in summary["rss_curve"]]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    d = LoadConfig()
    p.add_argument("--sustain-s", type=float, default=d.sustain_s)
    p.add_argument("--overload-s", type=float, default=d.overload_s)
    p.add_argument("--overload-factor", type=float, default=d.overload_factor)
    p.add_argument("--scale", type=int, default=d.scale, help="downsample the frame by this (1: 640x480)")
    p.add_argument("--pool-size", type=int, default=d.pool_size)
    p.add_argument("--queue-size", type=int, default=d.queue_size)
    p.add_argument("--num-templates", type=int, default=d.num_templates)
    p.add_argument("--max-instances", type=int, default=d.max_instances, help="estimate option; 0: service default")
    p.add_argument("--request-timeout-s", type=float, default=d.request_timeout_s)
    p.add_argument("--no-jobs", action="store_true", help="no onboarding jobs during the sustained phase")
    p.add_argument("--url")
    p.add_argument("--key")
    p.add_argument("--server-pid", type=int)
    p.add_argument("--json", type=Path, help="write the summary (and every sample) here")
    a = p.parse_args(argv)
    cfg = LoadConfig(sustain_s=a.sustain_s, overload_s=a.overload_s, overload_factor=a.overload_factor, scale=a.scale,
                     pool_size=a.pool_size, queue_size=a.queue_size, num_templates=a.num_templates,
                     max_instances=a.max_instances or None, request_timeout_s=a.request_timeout_s,
                     onboarding_jobs=not a.no_jobs, url=a.url, key=a.key, server_pid=a.server_pid)
    run = asyncio.run(run_load(cfg))
    summary = summarize(run)
    print(json.dumps({k: v for k, v in summary.items() if k != "rss_curve"}, indent=1))
    print(markdown(summary))
    if a.json:
        a.json.write_text(json.dumps({**summary, "samples": [dataclasses.asdict(s) for s in run.samples]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A short run of benchmarks/load.py against a real server: at capacity every request is
served; at 3x over capacity the excess gets fast 503s with Retry-After, never a timeout or
another 5xx; the server's memory stays bounded."""

from __future__ import annotations

import asyncio
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _load_module():
    spec = importlib.util.spec_from_file_location("zeropose_load_benchmark", ROOT / "benchmarks" / "load.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules[spec.name] = mod  # dataclasses look their module up while the class is made
    spec.loader.exec_module(mod)
    return mod


def test_capacity_then_overload_gives_fast_503s_not_timeouts():
    load = _load_module()
    frame, mesh = load.POSECNN / "000001-color.png", load.MESHES / "obj_000002.ply"
    if not (frame.exists() and mesh.exists()):  # where load.py reads them (../shared or $ZEROPOSE_SHARED)
        pytest.skip(f"real YCB-V data not present: {frame}, {mesh}")
    cfg = load.LoadConfig(sustain_s=15, overload_s=15, overload_factor=3.0, scale=4, num_templates=6,
                          max_instances=1, pool_size=1, queue_size=2, request_timeout_s=30, rss_interval_s=0.5)
    summary = load.summarize(asyncio.run(load.run_load(cfg)))
    sustain, over = summary["phases"]["sustain"], summary["phases"]["overload"]
    assert sustain["by_status"] == {"200": sustain["requests"]} and sustain["requests"] >= 2, sustain
    assert set(over["by_status"]) <= {"200", "503"}, over  # no timeout, no 504, no other error
    assert over["by_status"].get("503", 0) >= 1 and over["by_status"].get("200", 0) >= 1, over
    assert over["busy_503_with_retry_after"] == over["by_status"]["503"]
    assert over["busy_503_p99_s"] < 1.0, over  # refused at once, not after waiting
    assert over["ok_max_s"] < cfg.request_timeout_s
    rss = summary["rss_mb"]
    assert rss["max"] < rss["start"] + 1500, rss
    assert summary["info"]["server_exit"] in (0, -15)

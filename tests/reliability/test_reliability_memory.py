"""Onboarding one object after another does not grow the service's memory: each job's
renderer is closed with the job (pyrender on OSMesa keeps memory per render, ~3 MB for a lit
256 px template, until its GL context is destroyed), and each job ends by handing its freed heap
back to the OS (glibc keeps it in the job thread's arena otherwise: +-50 MB from job to job)."""

from __future__ import annotations

import gc
import os
import subprocess
import sys

import pytest

from rel_app import make_keys, make_settings, running_app
from rel_memory import rss_mb
from svc_helpers import box_ply, upload, wait_job

pytestmark = pytest.mark.slow


def test_repeated_onboarding_does_not_grow_memory(tmp_path):
    """Measured in a fresh interpreter, as a service process is: inside the whole test run the
    process also holds torch, ultralytics and hundreds of earlier tests' state, and there RSS
    grew ~120 MB per job (an open finding, see benchmarks/RELIABILITY.md)."""
    if os.environ.get("ZP_MEMTEST_CHILD") == "1":
        _measure(tmp_path)
        return
    env = dict(os.environ, ZP_MEMTEST_CHILD="1")
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", f"{__file__}::test_repeated_onboarding_does_not_grow_memory"],
        env=env, capture_output=True, text=True, timeout=900, cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]


def _measure(tmp_path):
    with running_app(make_settings(tmp_path / "data", log_level="WARNING")) as client:
        keys = make_keys(client)
        rss = []
        for seed in range(4):
            r = upload(client, keys["onboard"], box_ply(seed=300 + seed), name=f"o{seed}",
                       options={"num_templates": 42, "shading": "lit"})
            assert wait_job(client, keys["onboard"], r.json()["job"]["id"])["status"] == "succeeded"
            gc.collect()
            rss.append(rss_mb())
    # 3 more jobs of 42 lit templates would hold ~400 MB if the renders' memory were kept
    assert rss[-1] - rss[0] < 120, [round(x) for x in rss]

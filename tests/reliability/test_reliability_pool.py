"""Admission by expected wait: over capacity, a request that could not finish within the
timeout is refused at once (503) rather than queued until it times out (504)."""

from __future__ import annotations

import asyncio
import time

from app.services.pool import EstimatorPool, PoolFull, PoolTimeout


class _Sleeper:
    def run(self, s: float) -> float:
        time.sleep(s)
        return s


def test_over_capacity_is_refused_fast_instead_of_timing_out():
    pool = EstimatorPool([_Sleeper()], visual=None, queue_size=4)  # count limit alone would admit 5

    async def scenario():
        await pool.run(lambda e: e.run(0.3), timeout=5)  # learns the run time

        async def one():
            t0 = time.perf_counter()
            try:
                await pool.run(lambda e: e.run(0.3), timeout=1.1)
                return "ok", time.perf_counter() - t0
            except PoolFull:
                return "full", time.perf_counter() - t0
            except PoolTimeout:
                return "timeout", time.perf_counter() - t0

        return await asyncio.gather(*(one() for _ in range(5)))

    results = asyncio.run(scenario())
    kinds = [k for k, _ in results]
    assert kinds.count("timeout") == 0, results
    assert kinds.count("ok") == 3 and kinds.count("full") == 2, results  # 0.3 + 0.6 + 0.9 s fit in 1.1 s
    assert all(t < 0.05 for k, t in results if k == "full")  # refused at once
    pool.close()

"""Shared helpers of the benchmark scripts (paths to the shared data, timing, memory)."""

from __future__ import annotations

import os
import resource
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

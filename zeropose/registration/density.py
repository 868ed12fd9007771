"""Sparse-outlier removal: drop points with few neighbours compared with the cloud's typical point."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from zeropose.geometry.checks import check_shape


def density_inliers(points: np.ndarray, radius: float, min_fraction: float = 0.1, min_count: int = 2) -> np.ndarray:
    """Mask (N,) bool of points with at least ``max(min_count, min_fraction * median)`` neighbours.

    ``points`` (N, 3) float; neighbours are counted within ``radius`` (the point itself
    included). The threshold is relative to the median count, so it adapts to the sampling
    density; isolated points (flying pixels, sparse clutter) go, surfaces stay.
    """
    pts = check_shape("points", points, (None, 3)).astype(np.float64)
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    if len(pts) == 0:
        return np.zeros(0, dtype=bool)
    counts = cKDTree(pts).query_ball_point(pts, r=radius, return_length=True)
    thr = max(float(min_count), min_fraction * float(np.median(counts)))
    return counts >= thr

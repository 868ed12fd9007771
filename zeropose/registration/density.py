"""Sparse-outlier removal: drop points with few neighbours compared with the cloud's typical point."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.registration.neighbours import NeighbourGrid
from zeropose.registration.pointcloud import subsample_indices


def density_inliers(
    points: np.ndarray,
    radius: float,
    min_fraction: float = 0.1,
    *,
    max_reference: int = 4000,
    seed: int = 0,
) -> np.ndarray:
    """Mask (N,) bool of points having at least ``max(1, min_fraction * median)`` neighbours.

    ``points`` (N, 3) float. A point's neighbours are the *other* points within ``radius``
    among a seeded subsample of at most ``max_reference`` points (all points for smaller
    clouds), which bounds the cost. The threshold is relative to the median count, so it
    adapts to the sampling density: isolated points (flying pixels, sparse clutter) go,
    surfaces stay.
    """
    pts = check_shape("points", points, (None, 3)).astype(np.float64)
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    if len(pts) == 0:
        return np.zeros(0, dtype=bool)
    ref = subsample_indices(len(pts), max_reference, seed)
    counts = NeighbourGrid(pts[ref], radius).count(pts, radius)
    counts[ref] -= 1  # a reference point finds itself
    return counts >= max(1.0, min_fraction * float(np.median(counts)))

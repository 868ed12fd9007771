"""Exact fixed-radius nearest-neighbour queries on a uniform voxel grid (compiled with numba).

Registration asks one question thousands of times per frame: "the k nearest target points of
each query point, within a cut" (ICP correspondences, overlap scores). A KD-tree answers it
from Python at ~1 us per point plus per-call overhead; a grid of cubic cells answers it with no
Python in the loop, and the compiled ICP of :mod:`zeropose.registration.icp` calls
:func:`knn_within` directly. Results are exact (every point within the radius is seen: a query
visits ``ceil(radius / cell)`` rings of cells around its own), sorted by distance, ties by
target index.
"""

from __future__ import annotations

import math

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.registration._kernels import bounds, bucket, count_within, knn_within

MAX_CELLS = 4_000_000  # the grid coarsens (still exact) rather than allocate more cells than this


class NeighbourGrid:
    """Target points (M, 3) float, M >= 1, bucketed in cubic cells of side ``cell`` (> 0).

    Queries at radii near ``cell`` are fastest (27 cells visited). The grid covers the points'
    bounding box; a coarser cell is used when that box would need more than ``MAX_CELLS``
    cells. ``points`` keeps the input order: returned indices index it.
    """

    def __init__(self, points: np.ndarray, cell: float) -> None:
        pts = np.ascontiguousarray(check_shape("points", points, (None, 3)), dtype=np.float64)
        if len(pts) == 0:
            raise ValueError("NeighbourGrid needs at least one point, got shape (0, 3)")
        if not cell > 0 or not math.isfinite(cell):
            raise ValueError(f"cell must be a finite length > 0, got {cell}")
        lo, hi = bounds(pts)
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise ValueError("points must be finite")
        extent = float((hi - lo).max())
        cell = float(cell)
        while np.prod(np.floor((hi - lo) / cell) + 1) > MAX_CELLS:
            cell = max(cell * 1.5, extent / 150.0)
        self.points = pts
        self.cell = cell
        self.origin = lo
        self.dims = (np.floor((hi - lo) / cell).astype(np.int64) + 1)
        self.order, self.starts = bucket(pts, lo, cell, self.dims)  # grid slot -> input index; cell -> first slot
        self.sorted_points = np.ascontiguousarray(pts[self.order])

    def __len__(self) -> int:
        return len(self.points)

    def query(self, points: np.ndarray, k: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` nearest targets of each query point (N, 3) float within ``radius``.

        Returns distances (N, k) float64, ascending, ``inf`` where fewer than k lie within the
        radius, and indices (N, k) int64 into ``points``, ``len(self)`` there (as
        ``scipy.spatial.cKDTree.query(k=k, distance_upper_bound=radius)``).
        """
        q = np.ascontiguousarray(check_shape("points", points, (None, 3)), dtype=np.float64)
        if int(k) < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        if not radius > 0:
            raise ValueError(f"radius must be > 0, got {radius}")
        d = np.empty((len(q), int(k)))
        i = np.empty((len(q), int(k)), dtype=np.int64)
        knn_within(q, self.sorted_points, self.order, self.starts, self.dims, self.origin, self.cell,
                   float(radius), d, i)
        return d, i

    def count(self, points: np.ndarray, radius: float) -> np.ndarray:
        """Number (N,) int64 of targets within ``radius`` (distance <= radius) of each query
        point (N, 3) float (as ``cKDTree.query_ball_point(..., return_length=True)``)."""
        q = np.ascontiguousarray(check_shape("points", points, (None, 3)), dtype=np.float64)
        if not radius >= 0:
            raise ValueError(f"radius must be >= 0, got {radius}")
        out = np.empty(len(q), dtype=np.int64)
        count_within(q, self.sorted_points, self.starts, self.dims, self.origin, self.cell, float(radius), out)
        return out

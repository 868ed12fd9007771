"""A voxel distance field to a point cloud: O(1) approximate nearest-point distances."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from zeropose.geometry.checks import check_shape


class DistanceField:
    """Distances to the nearest occupied cell of a grid built over ``points`` (N, 3) float.

    ``cell``: grid step (same units as the points); the grid covers the points' bounding box
    plus ``margin`` on each side. :meth:`query` returns, for any points, the distance from the
    cell they fall in to the nearest occupied cell (within one cell of the true distance to the
    cloud), and ``inf`` outside the grid.
    """

    def __init__(self, points: np.ndarray, cell: float, margin: float) -> None:
        pts = check_shape("points", points, (None, 3)).astype(np.float64)
        if len(pts) == 0:
            raise ValueError("DistanceField needs at least one point, got shape (0, 3)")
        if not cell > 0:
            raise ValueError(f"cell must be > 0, got {cell}")
        self.cell = float(cell)
        self.origin = pts.min(axis=0) - margin
        shape = np.floor((pts.max(axis=0) + margin - self.origin) / cell).astype(np.int64) + 1
        occ = np.zeros(tuple(shape), dtype=bool)
        ijk = np.floor((pts - self.origin) / cell).astype(np.int64)
        occ[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
        self.shape = shape
        self.dist = (ndimage.distance_transform_edt(~occ) * cell).astype(np.float32)
        # padded copy (one inf cell each side) for fast flat lookups (query_coords, the compiled RANSAC scorer)
        self.padded = np.pad(self.dist, 1, constant_values=np.inf).ravel()
        self.padded_shape = shape + 2

    def query(self, points: np.ndarray) -> np.ndarray:
        """Distances (...,) float32 for points (..., 3) float; ``inf`` outside the grid."""
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1:] != (3,):
            raise ValueError(f"points must have shape (..., 3), got {p.shape}")
        ijk = np.floor((p - self.origin) / self.cell).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < self.shape), axis=-1)
        ijk = np.where(inside[..., None], ijk, 0)
        out = self.dist[ijk[..., 0], ijk[..., 1], ijk[..., 2]]
        return np.where(inside, out, np.float32(np.inf))

    def query_coords(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Like :meth:`query` for coordinates given as three same-shape float arrays (faster)."""
        inv = 1.0 / self.cell
        ps = self.padded_shape
        idx = []
        for a, o, n in ((x, self.origin[0], ps[0]), (y, self.origin[1], ps[1]), (z, self.origin[2], ps[2])):
            # +1 for the padding; anything below the grid truncates to 0 (an inf cell)
            i = ((a - o) * inv + 1.0).astype(np.int32)
            np.clip(i, 0, n - 1, out=i)
            idx.append(i)
        return self.padded[(idx[0] * ps[1] + idx[1]) * ps[2] + idx[2]]

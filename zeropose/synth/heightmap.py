"""A coarse height field over the support plane, used to drop and stack objects without
interpenetration (each placed object fills the column below its top surface)."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape


class HeightMap:
    """Heights (mm) on a regular grid over ``[-half_x, half_x] x [-half_y, half_y]`` (z = 0 floor).

    A mutable helper private to one scene's placement; not shared between threads.
    """

    def __init__(self, half_x_mm: float, half_y_mm: float, cell_mm: float = 4.0) -> None:
        if min(half_x_mm, half_y_mm, cell_mm) <= 0:
            raise ValueError(f"half sizes and cell must be > 0, got {half_x_mm}, {half_y_mm}, {cell_mm}")
        self.half = np.array([half_x_mm, half_y_mm], dtype=np.float64)
        self.cell = float(cell_mm)
        nx, ny = (np.ceil(2 * self.half / self.cell).astype(int) + 1).tolist()
        self.z = np.zeros((ny, nx), dtype=np.float64)

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.floor((xy + self.half) / self.cell).astype(np.int64)
        ix = np.clip(ij[:, 0], 0, self.z.shape[1] - 1)
        iy = np.clip(ij[:, 1], 0, self.z.shape[0] - 1)
        return iy, ix

    def rest_height(self, points: np.ndarray) -> float:
        """Smallest z shift so that ``points`` (N, 3) float mm (already rotated and moved in
        x, y) lie on or above the height field."""
        pts = check_shape("points", points, (None, 3))
        iy, ix = self._cells(pts[:, :2])
        return float(np.max(self.z[iy, ix] - pts[:, 2]))

    def add(self, points: np.ndarray) -> None:
        """Raise the field to the placed ``points`` (N, 3) float mm (final world coordinates)."""
        pts = check_shape("points", points, (None, 3))
        iy, ix = self._cells(pts[:, :2])
        np.maximum.at(self.z, (iy, ix), pts[:, 2])


__all__ = ["HeightMap"]

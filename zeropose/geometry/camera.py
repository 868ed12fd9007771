"""Pinhole camera: intrinsics, projection and back-projection (OpenCV convention, mm)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.geometry.masks import mask_bounds


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels, with the image size they belong to."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        vals = (self.fx, self.fy, self.cx, self.cy)
        if not all(np.isfinite(v) for v in vals):
            raise ValueError(f"intrinsics must be finite, got fx={self.fx} fy={self.fy} cx={self.cx} cy={self.cy}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths must be > 0, got fx={self.fx} fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be > 0, got {self.width}x{self.height}")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_matrix(cls, K: np.ndarray, width: int, height: int) -> "Intrinsics":
        """From a (3, 3) matrix (or 9 values row-major) and the image size."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape == (9,):
            K = K.reshape(3, 3)
        check_shape("K", K, (3, 3))
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Project camera-frame points (N, 3) mm to pixels (N, 2) float64. z must be > 0."""
    pts = check_shape("points_cam", points_cam, (None, 3)).astype(np.float64)
    K = check_shape("K", K, (3, 3))
    z = pts[:, 2]
    uv = np.empty((len(pts), 2))
    uv[:, 0] = K[0, 0] * pts[:, 0] / z + K[0, 2]
    uv[:, 1] = K[1, 1] * pts[:, 1] / z + K[1, 2]
    return uv


def backproject(depth_mm: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Lift a depth map (H, W) float mm (0 = missing) to camera-frame points (N, 3) float32.

    ``mask`` (H, W) bool restricts the pixels; pixels with depth <= 0 or non-finite are skipped.
    Points come in row-major pixel order.
    """
    depth = check_shape("depth_mm", depth_mm, (None, None))
    K = check_shape("K", K, (3, 3))
    u0 = v0 = 0
    if mask is not None:
        mask = check_shape("mask", mask, depth.shape).astype(bool, copy=False)
        # only the mask's bounding box is read (a proposal covers a small part of the frame)
        bounds = mask_bounds(mask)
        if bounds is None:
            return np.zeros((0, 3), np.float32)
        u0, v0, u1, v1 = bounds
        depth, mask = depth[v0:v1, u0:u1], mask[v0:v1, u0:u1]
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    z = depth[v, u].astype(np.float64)
    v, u = v + v0, u + u0
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=1).astype(np.float32)

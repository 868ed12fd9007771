"""Random sensor intrinsics and viewpoints looking at a scene from above or obliquely."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.geometry.rotations import look_at
from zeropose.synth.config import CameraConfig


def sample_intrinsics(cfg: CameraConfig, rng: np.random.Generator) -> np.ndarray:
    """(3, 3) float64 K: fx from ``cfg.focal_px``, fy ~ fx, principal point near the centre."""
    fx = float(rng.uniform(*cfg.focal_px))
    fy = fx * (1.0 + float(rng.normal(0.0, cfg.focal_aspect_jitter)))
    j = cfg.principal_jitter_px
    cx = (cfg.width - 1) / 2.0 + float(rng.uniform(-j, j))
    cy = (cfg.height - 1) / 2.0 + float(rng.uniform(-j, j))
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def fit_distance(radius_mm: float, K: np.ndarray, cfg: CameraConfig) -> float:
    """Distance (mm) at which a sphere of ``radius_mm`` fills ``1 / fit_margin`` of the shorter
    half field of view of ``K`` (3, 3)."""
    K = check_shape("K", K, (3, 3))
    half = min(cfg.width / 2.0 / K[0, 0], cfg.height / 2.0 / K[1, 1])  # tan of the half FOV
    return float(cfg.fit_margin * radius_mm / half)


def sample_camera(center: np.ndarray, radius_mm: float, K: np.ndarray, cfg: CameraConfig, rng: np.random.Generator) -> np.ndarray:
    """``cam_from_world`` (4, 4) float64 of an OpenCV camera looking at ``center`` (3,) mm.

    Elevation and roll from ``cfg``; azimuth uniform; distance = the scene-fitting distance
    for ``radius_mm`` x U(0.85, 1.15), clipped to ``cfg.distance_mm``.
    """
    center = check_shape("center", np.asarray(center, dtype=np.float64), (3,))
    el = np.radians(float(rng.uniform(*cfg.elevation_deg)))
    az = float(rng.uniform(0.0, 2.0 * np.pi))
    dist = float(np.clip(fit_distance(radius_mm, K, cfg) * rng.uniform(0.85, 1.15), *cfg.distance_mm))
    j = cfg.target_jitter_mm
    target = center + rng.uniform(-j, j, size=3) * np.array([1.0, 1.0, 0.5])
    direction = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    eye = target + dist * direction
    # "up" is the horizontal direction away from the camera, so a top-down view is well defined
    up = np.array([-np.cos(az), -np.sin(az), 0.0]) if el > np.radians(89.0) else np.array([0.0, 0.0, 1.0])
    cam_from_world = look_at(eye, target, up)
    roll = np.radians(float(rng.uniform(-cfg.roll_deg, cfg.roll_deg)))
    c, s = np.cos(roll), np.sin(roll)
    Rz = np.eye(4)
    Rz[:2, :2] = [[c, -s], [s, c]]
    return Rz @ cam_from_world


__all__ = ["sample_intrinsics", "fit_distance", "sample_camera"]

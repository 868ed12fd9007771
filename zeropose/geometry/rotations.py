"""Rotations: angles between rotations, random rotations, look-at cameras."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Geodesic angle in degrees between two rotations (3, 3)."""
    R_a = check_shape("R_a", R_a, (3, 3))
    R_b = check_shape("R_b", R_b, (3, 3))
    cos = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly random rotation (3, 3) float64 from a seeded generator."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """``cam_from_world`` (4, 4) of an OpenCV camera at ``eye`` (3,) looking at ``target`` (3,).

    The camera z axis points from ``eye`` to ``target``; the image y axis (down) is as close
    as possible to ``-up``. ``up`` defaults to world +z, or +y when the view is along z.
    """
    eye = np.asarray(eye, dtype=np.float64).reshape(3)
    target = np.asarray(target, dtype=np.float64).reshape(3)
    z = target - eye
    n = np.linalg.norm(z)
    if n == 0:
        raise ValueError("look_at: eye and target coincide")
    z /= n
    if up is None:
        up = np.array([0.0, 0.0, 1.0])
        if abs(z @ up) > 0.99:
            up = np.array([0.0, 1.0, 0.0])
    up = np.asarray(up, dtype=np.float64).reshape(3)
    x = np.cross(-up, z)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: up is parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    world_from_cam = np.eye(4)
    world_from_cam[:3, 0], world_from_cam[:3, 1], world_from_cam[:3, 2] = x, y, z
    world_from_cam[:3, 3] = eye
    cam_from_world = np.eye(4)
    cam_from_world[:3, :3] = world_from_cam[:3, :3].T
    cam_from_world[:3, 3] = -world_from_cam[:3, :3].T @ eye
    return cam_from_world

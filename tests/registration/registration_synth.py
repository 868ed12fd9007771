"""Synthetic data for the registration tests: a non-symmetric box assembly and partial views.

Partial views come from a numpy z-buffer over dense surface samples (front-facing points whose
depth is within a small tolerance of the nearest depth in their pixel cell).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from zeropose.geometry import look_at, rotation_angle_deg

FX = FY = 600.0
CX, CY = 320.0, 240.0


def make_object() -> trimesh.Trimesh:
    """An L-shaped bar with a post: no rotational or mirror symmetry. mm, model frame."""
    parts = []
    for extents, centre in (
        ((120.0, 40.0, 30.0), (0.0, 0.0, 0.0)),
        ((40.0, 60.0, 30.0), (40.0, 50.0, 0.0)),
        ((20.0, 20.0, 50.0), (-45.0, 0.0, 40.0)),
    ):
        b = trimesh.creation.box(extents=extents)
        b.apply_translation(centre)
        parts.append(b)
    return trimesh.util.concatenate(parts)


@dataclass(frozen=True)
class SurfaceSamples:
    points: np.ndarray  # (N, 3) mm, model frame
    normals: np.ndarray  # (N, 3) outward face normals
    center: np.ndarray  # (3,) bbox centre
    radius: float  # r_O about the bbox centre


def sample_object(n: int = 60000, seed: int = 0) -> SurfaceSamples:
    mesh = make_object()
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    lo, hi = mesh.bounds
    center = (lo + hi) / 2.0
    radius = float(np.linalg.norm(mesh.vertices - center, axis=1).max())
    return SurfaceSamples(np.asarray(pts), np.asarray(mesh.face_normals[face]), center, radius)


def camera_on_direction(s: SurfaceSamples, direction, distance: float = 500.0, inplane_deg: float = 0.0,
                        offset=(0.0, 0.0)) -> np.ndarray:
    """``cam_from_model`` (4, 4) of a camera looking at the bbox centre from ``direction``."""
    d = np.asarray(direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.95 else np.array([0.0, 1.0, 0.0])
    T = look_at(s.center + distance * d, s.center, up)
    a = np.radians(inplane_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    T[:3, :3] = Rz @ T[:3, :3]
    T[:3, 3] = Rz @ T[:3, 3] + np.array([offset[0], offset[1], 0.0])
    return T


def visible_mask(s: SurfaceSamples, cam_from_model: np.ndarray, cell_px: float = 2.0,
                 tol_mm: float = 3.0) -> np.ndarray:
    """(N,) bool: samples front-facing and unoccluded for the camera (z-buffer on pixel cells)."""
    R, t = cam_from_model[:3, :3], cam_from_model[:3, 3]
    pc = s.points @ R.T + t
    nc = s.normals @ R.T
    front = np.einsum("ij,ij->i", nc, -pc) > 0
    u = FX * pc[:, 0] / pc[:, 2] + CX
    v = FY * pc[:, 1] / pc[:, 2] + CY
    cu = np.floor(u / cell_px).astype(np.int64)
    cv = np.floor(v / cell_px).astype(np.int64)
    cu -= cu.min()
    cv -= cv.min()
    key = cv * (cu.max() + 1) + cu
    zbuf = np.full(key.max() + 1, np.inf)
    np.minimum.at(zbuf, key[front], pc[front, 2])
    return front & (pc[:, 2] <= zbuf[key] + tol_mm)


def partial_view_model(s: SurfaceSamples, cam_from_model: np.ndarray, max_points: int, seed: int) -> np.ndarray:
    """Visible samples for the camera, in the model frame (N, 3) float32, at most ``max_points``."""
    p = s.points[visible_mask(s, cam_from_model)]
    rng = np.random.default_rng(seed)
    if len(p) > max_points:
        p = p[np.sort(rng.choice(len(p), max_points, replace=False))]
    return p.astype(np.float32)


def scene_points(s: SurfaceSamples, cam_from_model: np.ndarray, max_points: int = 3000, seed: int = 0,
                 noise_mm: float = 0.0, outlier_frac: float = 0.0) -> np.ndarray:
    """Camera-frame visible points (N, 3) float32, with optional Gaussian noise and outliers.

    Outliers (``outlier_frac`` of the returned points): half uniform in a box twice the object's
    size around it, half far away (a background blob ~4 r_O behind).
    """
    rng = np.random.default_rng(seed)
    p = partial_view_model(s, cam_from_model, max_points, seed)
    pc = p.astype(np.float64) @ cam_from_model[:3, :3].T + cam_from_model[:3, 3]
    pc += rng.normal(scale=noise_mm, size=pc.shape) if noise_mm > 0 else 0.0
    n_out = int(round(outlier_frac * len(pc) / (1.0 - outlier_frac))) if outlier_frac > 0 else 0
    if n_out:
        c = cam_from_model[:3, :3] @ s.center + cam_from_model[:3, 3]
        near = c + rng.uniform(-2 * s.radius, 2 * s.radius, size=(n_out // 2, 3))
        far = c + np.array([0.0, 0.0, 4 * s.radius]) + rng.normal(scale=0.3 * s.radius, size=(n_out - n_out // 2, 3))
        pc = np.concatenate([pc, near, far])
        pc = pc[rng.permutation(len(pc))]
    return pc.astype(np.float32)


OCTANTS = np.array([[x, y, z] for x in (1, -1) for y in (1, -1) for z in (1, -1)], dtype=np.float64)


def pose_errors(T_est: np.ndarray, T_gt: np.ndarray) -> tuple[float, float]:
    """(rotation error in degrees, translation error in mm) between two (4, 4) poses."""
    return rotation_angle_deg(T_est[:3, :3], T_gt[:3, :3]), float(np.linalg.norm(T_est[:3, 3] - T_gt[:3, 3]))

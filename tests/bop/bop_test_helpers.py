"""Small synthetic geometry for the BOP tests: shapes, poses and a point z-buffer renderer."""

from __future__ import annotations

import numpy as np


def make_K(fx: float = 500.0, fy: float | None = None, cx: float = 320.0, cy: float = 240.0) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fx if fy is None else fy, cy], [0.0, 0.0, 1.0]])


def rot_x(deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def box_corners(sx: float, sy: float, sz: float) -> np.ndarray:
    """(8, 3) corners of a box of size (sx, sy, sz) centred at the origin."""
    return np.array([[x, y, z] for x in (-sx / 2, sx / 2) for y in (-sy / 2, sy / 2) for z in (-sz / 2, sz / 2)])


def box_surface_points(sx: float, sy: float, sz: float, step: float) -> np.ndarray:
    """Points on the six faces of a centred box, on a grid of spacing ``step``."""
    pts = []
    for axis, size in enumerate((sx, sy, sz)):
        others = [a for a in range(3) if a != axis]
        sizes = np.array([sx, sy, sz])
        u = np.arange(-sizes[others[0]] / 2, sizes[others[0]] / 2 + 1e-9, step)
        v = np.arange(-sizes[others[1]] / 2, sizes[others[1]] / 2 + 1e-9, step)
        U, V = np.meshgrid(u, v, indexing="ij")
        for sign in (-1.0, 1.0):
            P = np.zeros((U.size, 3))
            P[:, others[0]] = U.ravel()
            P[:, others[1]] = V.ravel()
            P[:, axis] = sign * size / 2
            pts.append(P)
    return np.concatenate(pts)


def cylinder_points(radius: float, height: float, n_around: int = 120, n_up: int = 20) -> np.ndarray:
    """Points on the side and the two caps of a cylinder about the model z axis, centred."""
    a = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    z = np.linspace(-height / 2, height / 2, n_up)
    A, Z = np.meshgrid(a, z, indexing="ij")
    side = np.stack([radius * np.cos(A.ravel()), radius * np.sin(A.ravel()), Z.ravel()], axis=1)
    caps = []
    for r in np.linspace(0.0, radius, 8)[1:]:
        for zz in (-height / 2, height / 2):
            caps.append(np.stack([r * np.cos(a), r * np.sin(a), np.full_like(a, zz)], axis=1))
    return np.concatenate([side] + caps)


def render_points_depth(points: np.ndarray, cam_from_model: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Z-buffer the model points (N, 3) at a pose: (H, W) float32 mm, 0 = nothing."""
    w, h = size
    pc = points @ cam_from_model[:3, :3].T + cam_from_model[:3, 3]
    pc = pc[pc[:, 2] > 0]
    u = np.round(K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]).astype(np.int64)
    v = np.round(K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]).astype(np.int64)
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    depth = np.full((h, w), np.inf)
    np.minimum.at(depth, (v[ok], u[ok]), pc[ok, 2])
    depth[~np.isfinite(depth)] = 0.0
    return depth.astype(np.float32)


def compose_depth(*depths: np.ndarray) -> np.ndarray:
    """Nearest non-zero depth per pixel of several renders (0 where all are 0)."""
    stack = np.stack([np.where(d > 0, d, np.inf) for d in depths])
    out = stack.min(axis=0)
    out[~np.isfinite(out)] = 0.0
    return out.astype(np.float32)

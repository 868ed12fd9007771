"""Rigid transforms as (4, 4) float64 matrices (column-vector convention, see package doc)."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build ``b_from_a`` from rotation ``R`` (3, 3) and translation ``t`` (3,) in mm."""
    R = check_shape("R", R, (3, 3))
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    check_shape("t", t, (3,))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_transform(b_from_a: np.ndarray) -> np.ndarray:
    """Return ``a_from_b`` for a rigid (4, 4) transform ``b_from_a``."""
    T = check_shape("b_from_a", b_from_a, (4, 4)).astype(np.float64)
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def apply_transform(b_from_a: np.ndarray, points_a: np.ndarray) -> np.ndarray:
    """Map points (N, 3) given in frame a to frame b. Returns (N, 3) in the input's float dtype."""
    T = check_shape("b_from_a", b_from_a, (4, 4))
    pts = check_shape("points_a", points_a, (None, 3))
    out_dtype = pts.dtype if np.issubdtype(pts.dtype, np.floating) else np.float64
    return (pts @ T[:3, :3].T + T[:3, 3]).astype(out_dtype, copy=False)

"""Weighted least-squares rigid transforms (Kabsch / Umeyama without scale)."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.registration._kernels import rigid_weighted, triplet_poses


def estimate_rigid_weighted(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """``dst_from_src`` (4, 4) float64 minimising ``sum w_i ||R src_i + t - dst_i||^2``.

    ``src``, ``dst`` (N, 3) float, N >= 3 (fewer, or all-zero weights, raise ``ValueError``);
    ``weights`` (N,) float >= 0 or None for uniform. R is a proper rotation (det +1).
    """
    src = check_shape("src", src, (None, 3)).astype(np.float64)
    dst = check_shape("dst", dst, (len(src), 3)).astype(np.float64)
    if len(src) < 3:
        raise ValueError(f"need at least 3 point pairs, got src shape {src.shape}")
    if weights is None:
        w = np.ones(len(src))
    else:
        w = check_shape("weights", weights, (len(src),)).astype(np.float64)
        if np.any(w < 0) or not np.all(np.isfinite(w)):
            raise ValueError("weights must be finite and >= 0")
    if w.sum() <= 0:
        raise ValueError("weights sum to zero")
    return rigid_weighted_unchecked(src, dst, w)


def rigid_weighted_unchecked(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> np.ndarray:
    """:func:`estimate_rigid_weighted` without its input checks, for inner loops (ICP, RANSAC
    refits) whose inputs are already (N, 3) float64 pairs, N >= 3, with weights (N,) float64
    >= 0 of positive sum. Compiled (``_kernels.rigid_weighted``)."""
    return rigid_weighted(np.ascontiguousarray(src, dtype=np.float64), np.ascontiguousarray(dst, dtype=np.float64),
                          np.ascontiguousarray(w, dtype=np.float64))


def rigid_from_triplets(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fast minimal solver for B triangles ``src``, ``dst`` (B, 3, 3) float (point index on axis 1).

    Aligns orthonormal frames built on each triangle (first edge, then the triangle normal),
    with the translation matching centroids: exact for congruent triangles, a good hypothesis
    otherwise (callers refine). Degenerate (collinear) triangles give non-finite rotations;
    callers filter them. Returns rotations (B, 3, 3) and translations (B, 3) float64.
    """
    src = np.ascontiguousarray(src, dtype=np.float64)
    dst = np.ascontiguousarray(dst, dtype=np.float64)
    if src.ndim != 3 or src.shape[1:] != (3, 3) or dst.shape != src.shape:
        raise ValueError(f"src and dst must both have shape (B, 3, 3), got {src.shape} and {dst.shape}")
    return triplet_poses(src, dst)

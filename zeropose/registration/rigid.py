"""Weighted least-squares rigid transforms (Kabsch / Umeyama without scale)."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape


def _proper_rotations(H: np.ndarray) -> np.ndarray:
    """Rotations R (B, 3, 3), det +1, best mapping src to dst given ``H = sum src_i dst_i^T`` (B, 3, 3)."""
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("bij,bjk->bik", U, Vt)))
    d = np.where(d == 0, 1.0, d)
    D = np.ones((len(H), 3))
    D[:, 2] = d
    return np.einsum("bji,bj,bkj->bik", Vt, D, U)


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
    >= 0 of positive sum. Same bits."""
    w = w / w.sum()
    cs = w @ src
    cd = w @ dst
    H = (src - cs).T @ ((dst - cd) * w[:, None])
    R = _proper_rotations(H[None])[0]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cd - R @ cs
    return T


def rigid_from_triplets(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fast minimal solver for B triangles ``src``, ``dst`` (B, 3, 3) float (point index on axis 1).

    Aligns orthonormal frames built on each triangle (first edge, then the triangle normal),
    with the translation matching centroids: exact for congruent triangles, a good hypothesis
    otherwise (callers refine). Degenerate (collinear) triangles give non-finite rotations;
    callers filter them. Returns rotations (B, 3, 3) and translations (B, 3) float64.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)

    def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # np.cross has a large per-call overhead
        return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                         a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                         a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)

    def frames(p: np.ndarray) -> np.ndarray:
        e1 = p[:, 1] - p[:, 0]
        e2 = p[:, 2] - p[:, 0]
        x = e1 / np.sqrt((e1 * e1).sum(axis=1, keepdims=True))
        z = cross(e1, e2)
        z /= np.sqrt((z * z).sum(axis=1, keepdims=True))
        y = cross(z, x)
        return np.stack([x, y, z], axis=2)  # columns x, y, z

    with np.errstate(invalid="ignore", divide="ignore"):
        Fs, Fd = frames(src), frames(dst)
    R = np.einsum("bij,bkj->bik", Fd, Fs)  # Fd @ Fs^T
    t = dst.mean(axis=1) - np.einsum("bij,bj->bi", R, src.mean(axis=1))
    return R, t

"""Feature correspondences and a seeded, vectorised RANSAC over them (deterministic)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.registration.rigid import estimate_rigid_batch, estimate_rigid_weighted


def match_features(feat_a: np.ndarray, feat_b: np.ndarray) -> np.ndarray:
    """Nearest-neighbour feature matches in both directions, deduplicated.

    ``feat_a`` (Na, D), ``feat_b`` (Nb, D) float. Returns pairs (C, 2) int64 ``(i_a, i_b)``
    sorted lexicographically: every a's nearest b and every b's nearest a (mutual pairs once).
    """
    fa = check_shape("feat_a", feat_a, (None, None)).astype(np.float32)
    fb = check_shape("feat_b", feat_b, (None, fa.shape[1])).astype(np.float32)
    if len(fa) == 0 or len(fb) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    # einsum, not matmul: multithreaded BLAS is far slower for these sizes on a busy CPU
    d2 = (fa * fa).sum(1)[:, None] + (fb * fb).sum(1)[None, :] - 2.0 * np.einsum("id,jd->ij", fa, fb)
    ab = np.stack([np.arange(len(fa)), np.argmin(d2, axis=1)], axis=1)
    ba = np.stack([np.argmin(d2, axis=0), np.arange(len(fb))], axis=1)
    return np.unique(np.concatenate([ab, ba]).astype(np.int64), axis=0)


@dataclass(frozen=True)
class RansacResult:
    """Best RANSAC model: ``dst_from_src`` (4, 4) float64 and its inlier mask (C,) bool."""

    dst_from_src: np.ndarray
    inliers: np.ndarray
    num_hypotheses: int

    @property
    def num_inliers(self) -> int:
        return int(self.inliers.sum())


def ransac_rigid(
    src: np.ndarray,
    dst: np.ndarray,
    threshold: float,
    *,
    max_iterations: int = 2000,
    confidence: float = 0.999,
    edge_ratio: float = 0.9,
    batch: int = 256,
    seed: int = 0,
    refine_steps: int = 3,
) -> RansacResult | None:
    """Rigid ``dst_from_src`` from putative matches ``src[i] <-> dst[i]`` (C, 3) float.

    Minimal samples of 3 pairs pass an edge-length test (each edge's lengths agree within
    ``edge_ratio`` and exceed ``threshold``) before being scored by the truncated quadratic
    ``sum max(0, 1 - r^2 / threshold^2)``; stops at ``max_iterations`` samples or when
    ``confidence`` is reached. The winner is refitted on its inliers (weighted SVD,
    ``refine_steps`` times). Returns None when no sample passes or C < 3. Deterministic given
    ``seed``.
    """
    src = check_shape("src", src, (None, 3)).astype(np.float64)
    dst = check_shape("dst", dst, (len(src), 3)).astype(np.float64)
    C = len(src)
    if C < 3:
        return None
    rng = np.random.default_rng(seed)
    thr2 = threshold * threshold
    best_score, best_R, best_t, best_count = -1.0, None, None, 0
    drawn = 0
    needed = max_iterations
    while drawn < min(max_iterations, needed):
        b = min(batch, max_iterations - drawn)
        drawn += b
        idx = rng.integers(0, C, size=(b, 3))
        ok = (idx[:, 0] != idx[:, 1]) & (idx[:, 1] != idx[:, 2]) & (idx[:, 0] != idx[:, 2])
        s, d = src[idx], dst[idx]  # (b, 3, 3)
        for i, j in ((0, 1), (1, 2), (0, 2)):
            ls = np.linalg.norm(s[:, i] - s[:, j], axis=1)
            ld = np.linalg.norm(d[:, i] - d[:, j], axis=1)
            ok &= (np.minimum(ls, ld) >= edge_ratio * np.maximum(ls, ld)) & (np.minimum(ls, ld) > threshold)
        if not ok.any():
            continue
        R, t = estimate_rigid_batch(s[ok], d[ok])
        res = np.einsum("bij,cj->bci", R, src) + t[:, None, :] - dst[None]
        r2 = (res * res).sum(axis=2)  # (b', C)
        score = np.clip(1.0 - r2 / thr2, 0.0, None).sum(axis=1)
        k = int(np.argmax(score))
        if score[k] > best_score:
            best_score, best_R, best_t = float(score[k]), R[k], t[k]
            best_count = int((r2[k] < thr2).sum())
            w = best_count / C
            if w >= 1.0:
                needed = 0
            elif w > 0:
                needed = int(np.ceil(np.log(1.0 - confidence) / np.log(1.0 - w**3)))
    if best_R is None:
        return None
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = best_R, best_t
    inl = np.zeros(C, dtype=bool)
    for _ in range(max(refine_steps, 0) + 1):
        r2 = (((src @ T[:3, :3].T + T[:3, 3]) - dst) ** 2).sum(axis=1)
        new = r2 < thr2
        if new.sum() < 3 or np.array_equal(new, inl):
            break
        inl = new
        T = estimate_rigid_weighted(src[inl], dst[inl], 1.0 - r2[inl] / thr2 + 1e-6)
    r2 = (((src @ T[:3, :3].T + T[:3, 3]) - dst) ** 2).sum(axis=1)
    return RansacResult(dst_from_src=T, inliers=r2 < thr2, num_hypotheses=drawn)

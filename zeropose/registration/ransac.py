"""Feature correspondences and a seeded, vectorised RANSAC over them (deterministic)."""

from __future__ import annotations

from collections.abc import Callable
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
    """Best RANSAC model: ``dst_from_src`` (4, 4) float64 and its inlier mask (C,) bool.

    ``alternatives`` (A, 4, 4) float64: the next best distinct hypotheses (not refitted), best
    first, for callers that re-rank them with another criterion.
    """

    dst_from_src: np.ndarray
    inliers: np.ndarray
    num_hypotheses: int
    alternatives: np.ndarray

    @property
    def num_inliers(self) -> int:
        return int(self.inliers.sum())


def _pick_in_rows(rows: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """For each boolean row (B, C) pick one True column uniformly; returns (cols (B,), has_any (B,))."""
    cnt = rows.sum(axis=1)
    target = np.floor(rng.random(len(rows)) * cnt)
    cols = np.argmax(np.cumsum(rows, axis=1) > target[:, None], axis=1)
    return cols, cnt > 0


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
    num_alternatives: int = 0,
    distinct_deg: float = 10.0,
    scorer: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> RansacResult | None:
    """Rigid ``dst_from_src`` from putative matches ``src[i] <-> dst[i]`` (C, 3) float.

    Two matches are *compatible* when the distances between their source points and between
    their destination points agree within ``edge_ratio`` and both exceed ``threshold``. Minimal
    samples of 3 pairwise-compatible matches are drawn (the first weighted by its number of
    compatible matches, then uniformly among the compatible ones), so a sample is all-inlier far
    more often than with uniform draws. Each is scored by the truncated quadratic
    ``sum max(0, 1 - r^2 / threshold^2)`` over all matches; sampling stops at
    ``max_iterations`` samples or once ``confidence`` is reached (estimated from the best
    hypothesis' inlier share among the compatible-sample space). A ``scorer`` mapping
    rotations (B, 3, 3) and translations (B, 3) to scores (B,) (higher is better), e.g. a
    geometric overlap, replaces the correspondence score; then all ``max_iterations`` samples
    are drawn and the inlier refit is kept only if the scorer does not rate it lower. The winner is refitted on its
    inliers (weighted SVD, ``refine_steps`` times). Up to ``num_alternatives`` runner-up
    hypotheses, each differing from every better one by more than ``distinct_deg`` degrees or
    ``2 * threshold`` in translation, come back too. Returns None when C < 3 or no three
    matches are compatible. Deterministic given ``seed``.
    """
    src = check_shape("src", src, (None, 3)).astype(np.float64)
    dst = check_shape("dst", dst, (len(src), 3)).astype(np.float64)
    C = len(src)
    if C < 3:
        return None
    rng = np.random.default_rng(seed)
    thr2 = threshold * threshold
    ls = np.linalg.norm(src[:, None, :] - src[None, :, :], axis=2)
    ld = np.linalg.norm(dst[:, None, :] - dst[None, :, :], axis=2)
    lo, hi = np.minimum(ls, ld), np.maximum(ls, ld)
    compat = (lo >= edge_ratio * hi) & (lo > threshold)
    deg = compat.sum(axis=1)
    if deg.max() < 2:
        return None
    p_first = deg / deg.sum()
    best_score, best_R, best_t = -1.0, None, None
    pool_s: list[np.ndarray] = []
    pool_R: list[np.ndarray] = []
    pool_t: list[np.ndarray] = []
    drawn = 0
    needed = max_iterations
    while drawn < min(max_iterations, needed):
        b = min(batch, max_iterations - drawn)
        drawn += b
        i = rng.choice(C, size=b, p=p_first)
        j, ok = _pick_in_rows(compat[i], rng)
        k, ok2 = _pick_in_rows(compat[i] & compat[j], rng)
        ok &= ok2
        if not ok.any():
            continue
        idx = np.stack([i, j, k], axis=1)[ok]
        R, t = estimate_rigid_batch(src[idx], dst[idx])
        if scorer is None:
            res = np.einsum("bij,cj->bci", R, src) + t[:, None, :] - dst[None]
            r2 = (res * res).sum(axis=2)  # (b', C)
            score = np.clip(1.0 - r2 / thr2, 0.0, None).sum(axis=1)
        else:
            score = np.asarray(scorer(R, t), dtype=np.float64)
        m = int(np.argmax(score))
        if num_alternatives > 0:
            top = np.argsort(-score, kind="stable")[: 4 * num_alternatives]
            pool_s.append(score[top])
            pool_R.append(R[top])
            pool_t.append(t[top])
        if score[m] > best_score:
            best_score, best_R, best_t = float(score[m]), R[m], t[m]
            if scorer is not None:
                continue
            inl = r2[m] < thr2
            # chance that a compatible sample is all-inlier ~ w_first * w_second * w_third
            w1 = float(p_first[inl].sum())
            w2 = float(inl.sum()) / max(float(deg[inl].mean()) if inl.any() else 1.0, 1.0)
            w = w1 * min(w2, 1.0) ** 2
            if w >= 1.0:
                needed = 0
            elif w > 0:
                needed = int(np.ceil(np.log(1.0 - confidence) / np.log(1.0 - w)))
    if best_R is None:
        return None
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = best_R, best_t
    T0 = T.copy()
    inl = np.zeros(C, dtype=bool)
    for _ in range(max(refine_steps, 0) + 1):
        r2 = (((src @ T[:3, :3].T + T[:3, 3]) - dst) ** 2).sum(axis=1)
        new = r2 < thr2
        if new.sum() < 3 or np.array_equal(new, inl):
            break
        inl = new
        T = estimate_rigid_weighted(src[inl], dst[inl], 1.0 - r2[inl] / thr2 + 1e-6)
    if scorer is not None and float(scorer(T[None, :3, :3], T[None, :3, 3])[0]) < best_score:
        T = T0
    r2 = (((src @ T[:3, :3].T + T[:3, 3]) - dst) ** 2).sum(axis=1)
    alts = np.zeros((0, 4, 4))
    if num_alternatives > 0 and pool_s:
        alts = _distinct(np.concatenate(pool_s), np.concatenate(pool_R), np.concatenate(pool_t),
                         T, num_alternatives, distinct_deg, 2.0 * threshold)
    return RansacResult(dst_from_src=T, inliers=r2 < thr2, num_hypotheses=drawn, alternatives=alts)


def _distinct(score, R, t, best: np.ndarray, n: int, max_deg: float, max_t: float) -> np.ndarray:
    """Up to n transforms (n, 4, 4) by decreasing score, each distinct from ``best`` and each other."""
    cos_lim = np.cos(np.radians(max_deg))
    keep_R, keep_t = [best[:3, :3]], [best[:3, 3]]
    out = []
    for i in np.argsort(-score, kind="stable"):
        cos = [(np.trace(R[i].T @ kr) - 1.0) / 2.0 for kr in keep_R]
        near = [c > cos_lim and np.linalg.norm(t[i] - kt) < max_t for c, kt in zip(cos, keep_t)]
        if any(near):
            continue
        keep_R.append(R[i])
        keep_t.append(t[i])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R[i], t[i]
        out.append(T)
        if len(out) >= n:
            break
    return np.array(out).reshape(-1, 4, 4)

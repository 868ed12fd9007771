"""Feature correspondences and a seeded, vectorised RANSAC over them (deterministic)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.registration._kernels import compat_graph, distinct_poses, overlap_samples
from zeropose.registration.hypotheses import OverlapScorer
from zeropose.registration.rigid import rigid_from_triplets, rigid_weighted_unchecked


def match_features(feat_a: np.ndarray, feat_b: np.ndarray, k: int = 1) -> np.ndarray:
    """Nearest-neighbour feature matches in both directions, deduplicated.

    ``feat_a`` (Na, D), ``feat_b`` (Nb, D) float. Returns pairs (C, 2) int64 ``(i_a, i_b)``
    sorted lexicographically: each a's ``k`` nearest b and each b's ``k`` nearest a.
    """
    fa = check_shape("feat_a", feat_a, (None, None)).astype(np.float32)
    fb = check_shape("feat_b", feat_b, (None, fa.shape[1])).astype(np.float32)
    if len(fa) == 0 or len(fb) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    # einsum, not matmul: multithreaded BLAS is far slower for these sizes on a busy CPU
    d2 = (fa * fa).sum(1)[:, None] + (fb * fb).sum(1)[None, :] - 2.0 * np.einsum("id,jd->ij", fa, fb)
    ka, kb = min(k, len(fb)), min(k, len(fa))
    if k == 1:
        nb = np.argmin(d2, axis=1)[:, None]
        na = np.argmin(d2, axis=0)[None, :]
    else:
        nb = np.argsort(d2, axis=1, kind="stable")[:, :ka]  # (Na, ka)
        na = np.argsort(d2, axis=0, kind="stable")[:kb, :]  # (kb, Nb)
    ab = np.stack([np.repeat(np.arange(len(fa)), ka), nb.reshape(-1)], axis=1)
    ba = np.stack([na.T.reshape(-1), np.repeat(np.arange(len(fb)), kb)], axis=1)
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


def ransac_rigid(
    src: np.ndarray,
    dst: np.ndarray,
    threshold: float,
    *,
    max_iterations: int = 2000,
    confidence: float = 0.999,
    edge_ratio: float = 0.9,
    batch: int = 512,
    seed: int = 0,
    refine_steps: int = 3,
    num_alternatives: int = 0,
    distinct_deg: float = 10.0,
    scorer: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> RansacResult | None:
    """Rigid ``dst_from_src`` from putative matches ``src[i] <-> dst[i]`` (C, 3) float.

    Two matches are *compatible* when the distances between their source points and between
    their destination points agree within ``edge_ratio`` and both exceed ``threshold``.
    Minimal samples are 3 pairwise-compatible matches: the first drawn with probability
    proportional to its number of compatible matches, two more among those, kept if compatible
    with each other (at most ``4 * max_iterations`` draws). A sample is then all-inlier far more
    often than with uniform draws. A triangle-frame solver poses each sample.

    Scoring: by default the truncated quadratic ``sum max(0, 1 - r^2 / threshold^2)`` over all
    matches, stopping early once ``confidence`` is reached (classic bound from the best inlier
    share; conservative for this sampler). A ``scorer`` mapping rotations (B, 3, 3) and
    translations (B, 3) to scores (B,) (higher is better, e.g. a geometric overlap) replaces
    it; then ``max_iterations`` samples are always drawn. With an
    :class:`~zeropose.registration.hypotheses.OverlapScorer` (what registration uses) the
    sampling, solving and scoring run in one compiled loop (its own seeded generator: other
    draws than the numpy loop's, as good); any other callable runs the numpy loop.

    The winner is refitted on its match inliers (weighted SVD, up to ``refine_steps`` times;
    with a ``scorer``, the refit is kept only if it scores no lower). Up to ``num_alternatives``
    runner-up samples, each more than ``distinct_deg`` degrees or ``2 * threshold`` away from
    every better one, come back too. Returns None when C < 3 or no sample is possible.
    Deterministic given ``seed``.
    """
    src = check_shape("src", src, (None, 3)).astype(np.float64)
    dst = check_shape("dst", dst, (len(src), 3)).astype(np.float64)
    C = len(src)
    if C < 3:
        return None
    rng = np.random.default_rng(seed)
    thr2 = threshold * threshold
    compat, deg, nbr_ptr, nbr_idx = compat_graph(np.ascontiguousarray(src), np.ascontiguousarray(dst),
                                                 float(edge_ratio), float(threshold))
    if deg.max() < 2:
        return None
    p_first = deg / deg.sum()
    # Generator.choice(C, p=p_first) is cdf.searchsorted(random(), "right") over this cdf;
    # made once here instead of at every batch (same draws, same bits)
    cdf = p_first.cumsum()
    cdf /= cdf[-1]
    # nbr_idx[nbr_ptr[i]:nbr_ptr[i + 1]]: the compatible neighbours of match i, for O(1) uniform picks
    if isinstance(scorer, OverlapScorer):  # the whole sampling loop compiled (numba's generator)
        pool_R, pool_t, pool_s = overlap_samples(src, dst, compat, deg, nbr_ptr, nbr_idx, cdf, int(max_iterations),
                                                 int(seed) % 2**32, scorer.points, scorer.padded, scorer.origin,
                                                 scorer.inv_cell, scorer.padded_shape, scorer.inv_thr)
        if len(pool_s) == 0:
            return None
        m = int(np.argmax(pool_s))
        return _finish(src, dst, thr2, threshold, pool_R[m], pool_t[m], float(pool_s[m]), refine_steps, scorer,
                       num_alternatives, [pool_s], [pool_R], [pool_t], distinct_deg, len(pool_s))
    best_score, best_R, best_t = -1.0, None, None
    pool_s: list[np.ndarray] = []
    pool_R: list[np.ndarray] = []
    pool_t: list[np.ndarray] = []
    drawn = 0
    needed = max_iterations
    attempts = 0
    while drawn < min(max_iterations, needed) and attempts < 4 * max_iterations:
        b = min(batch, max_iterations - drawn)
        attempts += b
        i = cdf.searchsorted(rng.random(b), side="right").astype(np.int64)
        u = rng.random((2, b))
        j = nbr_idx[nbr_ptr[i] + (u[0] * deg[i]).astype(np.int64)]
        k = nbr_idx[nbr_ptr[i] + (u[1] * deg[i]).astype(np.int64)]
        ok = (j != k) & compat[j, k]  # j, k both compatible with i; need them compatible too
        if not ok.any():
            continue
        drawn += int(ok.sum())
        idx = np.stack([i, j, k], axis=1)[ok]
        R, t = rigid_from_triplets(src[idx], dst[idx])
        fin = np.isfinite(R).all(axis=(1, 2))
        if not fin.all():
            R, t = R[fin], t[fin]
            if len(R) == 0:
                continue
        if scorer is None:
            res = np.einsum("bij,cj->bci", R, src) + t[:, None, :] - dst[None]
            r2 = (res * res).sum(axis=2)  # (b', C)
            score = np.clip(1.0 - r2 / thr2, 0.0, None).sum(axis=1)
        else:
            score = np.asarray(scorer(R, t), dtype=np.float64)
        m = int(np.argmax(score))
        if num_alternatives > 0:
            top = np.argpartition(-score, min(2 * num_alternatives, len(score)) - 1)[: 2 * num_alternatives]
            pool_s.append(score[top])
            pool_R.append(R[top])
            pool_t.append(t[top])
        if score[m] > best_score:
            best_score, best_R, best_t = float(score[m]), R[m], t[m]
            if scorer is not None:
                continue
            w = float((r2[m] < thr2).mean()) ** 3  # chance a uniform sample is all-inlier
            if w >= 1.0:
                needed = 0
            elif w > 0:
                needed = int(np.ceil(np.log(1.0 - confidence) / np.log(1.0 - w)))
    if best_R is None:
        return None
    return _finish(src, dst, thr2, threshold, best_R, best_t, best_score, refine_steps, scorer, num_alternatives,
                   pool_s, pool_R, pool_t, distinct_deg, drawn)


def _finish(src, dst, thr2, threshold, best_R, best_t, best_score, refine_steps, scorer, num_alternatives,
            pool_s, pool_R, pool_t, distinct_deg, drawn) -> RansacResult:
    """Refit the winning sample on its match inliers and pick the distinct runners-up."""
    C = len(src)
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
        T = rigid_weighted_unchecked(src[inl], dst[inl], 1.0 - r2[inl] / thr2 + 1e-6)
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
    order = np.argsort(-score, kind="stable")
    return distinct_poses(order, np.ascontiguousarray(R, dtype=np.float64), np.ascontiguousarray(t, dtype=np.float64),
                          np.ascontiguousarray(best, dtype=np.float64), int(n), float(np.cos(np.radians(max_deg))), float(max_t))

"""BOP19 matching of pose estimates to GT instances (``pose_matching.match_poses`` semantics).

Per image and object: estimates are sorted by decreasing score (stable, so ties keep their
input order) and only the top ``n`` are kept (``n`` = ``inst_count`` of the test target).
Then, in that order, each estimate is matched to the valid, still unmatched GT instance
with the lowest error that is strictly below the threshold (``error < threshold``); each GT
instance is matched at most once. GT validity (BOP19): the object is a target of the image
and ``visib_fract >= visib_gt_min`` (0.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_shape


def top_n_order(scores: np.ndarray, n: int | None) -> np.ndarray:
    """Indices (K,) int of the ``n`` highest scores (1-D array), by decreasing score, ties in
    input order. ``n`` None or <= 0 keeps all."""
    scores = check_shape("scores", scores, (None,)).astype(np.float64)
    order = np.argsort(-scores, kind="stable")
    if n is not None and n > 0:
        order = order[:n]
    return order


def match_greedy(errors: np.ndarray, threshold: float, gt_valid: np.ndarray | None = None) -> np.ndarray:
    """Greedy matching of estimates, already in decreasing-score order, to GT instances.

    errors: (E, G) float, error of estimate e w.r.t. GT g (inf = not comparable).
    gt_valid: (G,) bool, GT instances that may be matched (None = all).
    Returns (E,) int: the matched GT index per estimate, -1 where unmatched. Ties between
    GT instances with equal errors go to the lower index.
    """
    errors = check_shape("errors", errors, (None, None)).astype(np.float64)
    n_est, n_gt = errors.shape
    free = np.ones(n_gt, dtype=bool) if gt_valid is None else check_shape("gt_valid", gt_valid, (n_gt,)).astype(bool).copy()
    out = np.full(n_est, -1, dtype=np.int64)
    for e in range(n_est):
        cand = np.where(free & (errors[e] < threshold), errors[e], np.inf)
        if n_gt == 0 or not np.isfinite(cand).any():
            continue
        g = int(np.argmin(cand))
        out[e] = g
        free[g] = False
    return out


def gt_valid_mask(
    gt_obj_ids: np.ndarray,
    gt_visib_fracts: np.ndarray,
    target_inst_counts: dict[int, int],
    visib_gt_min: float = 0.1,
) -> np.ndarray:
    """Which GT instances of one image count (G,) bool.

    gt_obj_ids (G,) int; gt_visib_fracts (G,) float; target_inst_counts: obj_id -> inst_count
    of the image's targets. With ``visib_gt_min >= 0`` a GT is valid when its object is a
    target and ``visib_fract >= visib_gt_min``; with ``visib_gt_min < 0`` (the toolkit's
    alternative) the ``inst_count`` most visible GT instances of each target object are valid.
    """
    ids = check_shape("gt_obj_ids", gt_obj_ids, (None,)).astype(np.int64)
    vis = check_shape("gt_visib_fracts", gt_visib_fracts, ids.shape).astype(np.float64)
    is_target = np.array([int(o) in target_inst_counts for o in ids], dtype=bool)
    if visib_gt_min >= 0:
        return is_target & (vis >= visib_gt_min)
    valid = np.zeros(len(ids), dtype=bool)
    left = dict(target_inst_counts)
    for g in np.argsort(-vis, kind="stable"):
        o = int(ids[g])
        if left.get(o, 0) > 0:
            valid[g] = True
            left[o] -= 1
    return valid


@dataclass(frozen=True)
class ObjectMatches:
    """Matches of one image and object for a list of thresholds.

    kept: (K,) int indices (into the caller's estimate list) of the considered estimates,
    in matching order. matched_gt: (T, K) int GT index per threshold and kept estimate
    (-1 = none). gt_matched: (T, G) bool, which GT instances are matched per threshold.
    """

    kept: np.ndarray
    matched_gt: np.ndarray
    gt_matched: np.ndarray


def match_object(
    scores: np.ndarray,
    errors: np.ndarray,
    thresholds: np.ndarray,
    gt_valid: np.ndarray,
    n_top: int | None,
) -> ObjectMatches:
    """Top-n selection then greedy matching for each threshold.

    scores (E,) float; errors (E, G) float (all estimates, input order); thresholds (T,)
    float; gt_valid (G,) bool; n_top: keep the n best-scoring estimates (None/<=0 = all).
    """
    scores = check_shape("scores", scores, (None,))
    errors = check_shape("errors", errors, (len(scores), None))
    thresholds = check_shape("thresholds", np.asarray(thresholds, dtype=np.float64).reshape(-1), (None,))
    gt_valid = check_shape("gt_valid", gt_valid, (errors.shape[1],)).astype(bool)
    kept = top_n_order(scores, n_top)
    err = errors[kept]
    matched = np.stack([match_greedy(err, th, gt_valid) for th in thresholds]) if len(thresholds) else np.zeros((0, len(kept)), np.int64)
    gt_matched = np.zeros((len(thresholds), errors.shape[1]), dtype=bool)
    for i in range(len(thresholds)):
        m = matched[i]
        gt_matched[i, m[m >= 0]] = True
    return ObjectMatches(kept=kept, matched_gt=matched, gt_matched=gt_matched)

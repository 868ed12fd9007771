"""Errors of the matched instances: assign the estimates of one image to its valid GT
instances (BOP19 top-n per object, greedy by score, MSSD-matched first) and measure MSSD,
MSPD and the template / pose viewpoint errors of each (:class:`InstanceError`), then
summarise them over a run (:class:`ErrorSummary`)."""

from __future__ import annotations

import numpy as np

from zeropose.bop.errors import mspd, mssd, viewpoint_error_deg
from zeropose.bop.eval_types import MATCH_MSSD_FRAC, ErrorSummary, InstanceError
from zeropose.bop.matching import gt_valid_mask, match_greedy, top_n_order
from zeropose.bop.runners import WrittenEstimate
from zeropose.bop.scores import MSPD_REFERENCE_WIDTH, BopEvalConfig


def _center(info_entry: dict) -> np.ndarray:
    try:
        return np.array([info_entry[f"min_{a}"] + 0.5 * info_entry[f"size_{a}"] for a in "xyz"], dtype=np.float64)
    except KeyError:
        return np.zeros(3)


def match_instance_errors(key, img, objs, ests_img: list[WrittenEstimate], info: dict, sets: dict | None, syms: dict, eval_cfg: BopEvalConfig):
    """Assign estimates to valid GT (BOP19 top-n per object, greedy by score) and measure."""
    out = []
    obj_ids = np.array([g.obj_id for g in img.instances], dtype=np.int64)
    vis = np.array([g.visib_fract for g in img.instances], dtype=np.float64)
    valid = gt_valid_mask(obj_ids, vis, objs, eval_cfg.visib_gt_min)
    for obj, n in sorted(objs.items()):
        g_idx = np.flatnonzero((obj_ids == obj) & valid)
        cand = [e for e in ests_img if e.obj_id == obj and e.cam_from_model is not None]
        cand = [cand[i] for i in top_n_order(np.array([e.score for e in cand]), n)] if cand else []
        if not len(g_idx) or not cand:
            continue
        d = info[obj]["diameter"]
        pts = info[obj]["points"]
        E = np.zeros((len(cand), len(g_idx)))
        for i, e in enumerate(cand):
            for j, g in enumerate(g_idx):
                gt = img.instances[g]
                E[i, j] = mssd(e.cam_from_model[:3, :3], e.cam_from_model[:3, 3], gt.R, gt.t, pts, syms[obj])
        first = match_greedy(E / d, MATCH_MSSD_FRAC)
        free_e = [i for i in range(len(cand)) if first[i] < 0]
        taken = set(int(g) for g in first if g >= 0)
        free_g = np.array([j not in taken for j in range(len(g_idx))])
        second = np.full(len(cand), -1)
        if free_e and free_g.any():
            second_sub = match_greedy(E[free_e], np.inf, free_g)
            for k, i in enumerate(free_e):
                second[i] = second_sub[k]
        center = _center(info[obj]["entry"])
        for i, e in enumerate(cand):
            j = first[i] if first[i] >= 0 else second[i]
            if j < 0:
                continue
            gt = img.instances[g_idx[j]]
            T_e = e.cam_from_model
            vp_pose = min(viewpoint_error_deg(T_e, gt.cam_from_model @ S, center) for S in syms[obj])
            vp_tpl = float("nan")
            if sets is not None and e.template_index >= 0:
                T_t = sets[obj].cam_from_model[e.template_index]
                vp_tpl = min(viewpoint_error_deg(T_t, gt.cam_from_model @ S, center) for S in syms[obj])
            px = mspd(T_e[:3, :3], T_e[:3, 3], gt.R, gt.t, img.K, pts, syms[obj]) * MSPD_REFERENCE_WIDTH / img.width
            out.append(InstanceError(key[0], key[1], obj, int(g_idx[j]), float(gt.visib_fract), e.score, float(E[i, j]),
                                     float(E[i, j] / d), float(px), float(vp_tpl), float(vp_pose), bool(first[i] >= 0)))
    return out, int(valid.sum())


def summarise_errors(errs: list[InstanceError], n_valid: int) -> ErrorSummary:
    m = [e for e in errs if e.matched]

    def stat(vals, fn):
        vals = np.array([v for v in vals if np.isfinite(v)], dtype=np.float64)
        return float(fn(vals)) if len(vals) else float("nan")

    return ErrorSummary(
        n_valid_gt=n_valid, n_with_estimate=len(errs), n_matched=len(m),
        mssd_mm_mean=stat([e.mssd_mm for e in m], np.mean), mssd_mm_median=stat([e.mssd_mm for e in m], np.median),
        mssd_frac_median=stat([e.mssd_frac for e in m], np.median), mspd_px_median=stat([e.mspd_px for e in m], np.median),
        viewpoint_template_deg_mean=stat([e.viewpoint_template_deg for e in m], np.mean),
        viewpoint_template_deg_median=stat([e.viewpoint_template_deg for e in m], np.median),
        viewpoint_pose_deg_mean=stat([e.viewpoint_pose_deg for e in m], np.mean),
        viewpoint_pose_deg_median=stat([e.viewpoint_pose_deg for e in m], np.median),
    )

"""BOP19 average recalls (AR_VSD, AR_MSSD, AR_MSPD and their mean AR) of pose estimates.

Same definitions as the BOP toolkit's ``eval_bop19_pose.py`` (localisation, ``n_top = -1``):
for each (error, threshold) — and each tau for VSD — estimates are matched greedily per
image and object (see :mod:`zeropose.bop.matching`), the recall is the number of matched
valid GT instances over the number of valid GT instances of all targets, and the average
recall of an error is the mean of its recalls over the thresholds (x taus).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from zeropose.bop.dataset import Target
from zeropose.bop.errors import mspd, mssd, vsd
from zeropose.bop.gt import ImageGt
from zeropose.bop.io import PoseRow, average_time_per_image
from zeropose.bop.matching import gt_valid_mask, match_object, top_n_order
from zeropose.bop.symmetries import symmetry_transforms
from zeropose.geometry.checks import check_shape


def _steps(start: float, stop: float, step: float) -> tuple[float, ...]:
    # np.arange as in the toolkit, so thresholds are bit-identical to BOP's.
    return tuple(float(x) for x in np.arange(start, stop, step))


BOP19_FRACTIONS = _steps(0.05, 0.51, 0.05)  # 0.05 .. 0.50
BOP19_MSPD_PX = _steps(5, 51, 5)  # 5 .. 50 px
MSPD_REFERENCE_WIDTH = 640.0


@dataclass(frozen=True)
class BopEvalConfig:
    """Parameters of the BOP19 pose evaluation (defaults = the BOP Challenge settings)."""

    vsd_delta: float = 15.0  # mm, visibility tolerance
    vsd_taus: tuple[float, ...] = BOP19_FRACTIONS  # misalignment tolerances (x diameter)
    vsd_thresholds: tuple[float, ...] = BOP19_FRACTIONS  # correctness thresholds on VSD
    vsd_normalized_by_diameter: bool = True
    vsd_cost: str = "step"
    mssd_thresholds: tuple[float, ...] = BOP19_FRACTIONS  # x diameter
    mspd_thresholds: tuple[float, ...] = BOP19_MSPD_PX  # px at 640 px image width
    visib_gt_min: float = 0.1  # valid GT: visib_fract >= this (< 0: inst_count most visible)
    max_sym_disc_step: float = 0.01
    visib_buckets: tuple[tuple[float, float], ...] = ((0.1, 0.3), (0.3, 0.6), (0.6, 1.0))


@dataclass(frozen=True)
class RecallBreakdown:
    """Average recalls over a subset of the valid GT instances (``n_targets`` of them)."""

    ar: float
    ar_vsd: float
    ar_mssd: float
    ar_mspd: float
    n_targets: int


@dataclass(frozen=True)
class RecallCurve:
    """Recall (T,) float at each threshold (T,) float; for VSD averaged over taus."""

    thresholds: np.ndarray
    recalls: np.ndarray
    unit: str


@dataclass(frozen=True)
class BopScores:
    """Result of :func:`evaluate_poses`.

    ``ar_vsd`` (and so ``ar``) is NaN when VSD was not computed (no renderer given).
    ``vsd_recalls`` is (n_taus, n_thresholds). ``per_visibility`` is keyed by bucket label
    like "[0.1,0.3)". ``average_time_per_image`` is -1 when the estimates carry no times.
    """

    ar: float
    ar_vsd: float
    ar_mssd: float
    ar_mspd: float
    per_object: dict[int, RecallBreakdown]
    per_visibility: dict[str, RecallBreakdown]
    curves: dict[str, RecallCurve]
    vsd_recalls: np.ndarray
    n_targets: int
    n_estimates: int
    average_time_per_image: float
    config: BopEvalConfig = field(default_factory=BopEvalConfig)


def _target_counts(targets: Sequence[Target | Mapping]) -> dict[tuple[int, int], dict[int, int]]:
    out: dict[tuple[int, int], dict[int, int]] = {}
    for t in targets:
        get = (lambda k: t.get(k)) if isinstance(t, Mapping) else (lambda k: getattr(t, k))
        if get("obj_id") is None or get("inst_count") is None:
            raise ValueError("BOP19 evaluation needs targets with obj_id and inst_count (test_targets_bop19.json)")
        key = (int(get("scene_id")), int(get("im_id")))
        obj = int(get("obj_id"))
        if obj in out.setdefault(key, {}):
            raise ValueError(f"duplicate target: scene {key[0]} im {key[1]} obj {obj}")
        out[key][obj] = int(get("inst_count"))
    return out


def _depth_getter(depth_tests) -> Callable[[int, int], np.ndarray]:
    if isinstance(depth_tests, Mapping):
        return lambda s, i: depth_tests[(s, i)]
    if callable(depth_tests):
        return depth_tests
    raise ValueError("depth_tests must be a mapping (scene_id, im_id) -> depth or a callable(scene_id, im_id)")


def _renderer_for(render_depth, obj_id: int):
    if isinstance(render_depth, Mapping):
        return render_depth[obj_id]
    return lambda T, K, size: render_depth(obj_id, T, K, size)


def _breakdown(h_vsd: np.ndarray, h_mssd: np.ndarray, h_mspd: np.ndarray, with_vsd: bool) -> RecallBreakdown:
    n = len(h_mssd)
    if n == 0:
        # The toolkit's calc_recall: no targets -> recall 0.
        v = 0.0 if with_vsd else float("nan")
        return RecallBreakdown(ar=float(np.mean([v, 0.0, 0.0])), ar_vsd=v, ar_mssd=0.0, ar_mspd=0.0, n_targets=0)
    ar_vsd = float(h_vsd.mean()) if with_vsd else float("nan")
    ar_mssd = float(h_mssd.mean())
    ar_mspd = float(h_mspd.mean())
    return RecallBreakdown(ar=float(np.mean([ar_vsd, ar_mssd, ar_mspd])), ar_vsd=ar_vsd, ar_mssd=ar_mssd, ar_mspd=ar_mspd, n_targets=n)


def _bucket_label(lo: float, hi: float, last: bool) -> str:
    return f"[{lo:g},{hi:g}" + ("]" if last else ")")


def evaluate_poses(
    estimates: Sequence[PoseRow],
    gts: Mapping[tuple[int, int], ImageGt],
    targets: Sequence[Target | Mapping],
    models_info: Mapping[int, Mapping[str, Any]],
    model_points: Mapping[int, np.ndarray],
    render_depth=None,
    depth_tests=None,
    config: BopEvalConfig | None = None,
) -> BopScores:
    """BOP19 AR of pose estimates.

    estimates: PoseRows (order matters only for equal scores). gts: (scene_id, im_id) ->
    ImageGt for every target image. targets: BOP19 targets (Target or dicts with scene_id,
    im_id, obj_id, inst_count). models_info: obj_id -> BOP models_info entry (diameter mm,
    symmetries). model_points: obj_id -> (N, 3) float model points mm (the toolkit uses the
    eval-model vertices). render_depth: for VSD, either a mapping obj_id ->
    ``f(cam_from_model (4, 4), K (3, 3), (W, H)) -> (H, W) float mm`` or one callable
    ``f(obj_id, cam_from_model, K, (W, H))``; None skips VSD (``ar_vsd`` = NaN).
    depth_tests: mapping (scene_id, im_id) -> (H, W) float mm scene depth, or
    ``f(scene_id, im_id)``; needed with ``render_depth``.
    """
    cfg = config or BopEvalConfig()
    with_vsd = render_depth is not None
    if with_vsd and depth_tests is None:
        raise ValueError("depth_tests is required when render_depth is given (VSD)")
    get_depth = _depth_getter(depth_tests) if with_vsd else None
    taus = np.asarray(cfg.vsd_taus, dtype=np.float64)
    th_vsd = np.asarray(cfg.vsd_thresholds, dtype=np.float64)
    th_mssd = np.asarray(cfg.mssd_thresholds, dtype=np.float64)
    th_mspd = np.asarray(cfg.mspd_thresholds, dtype=np.float64)

    tcounts = _target_counts(targets)
    ests_by: dict[tuple[int, int, int], list[PoseRow]] = {}
    for e in estimates:
        if not isinstance(e, PoseRow):
            raise ValueError(f"estimates must be PoseRow, got {type(e).__name__}")
        ests_by.setdefault((e.scene_id, e.im_id, e.obj_id), []).append(e)

    syms_cache: dict[int, np.ndarray] = {}
    recs_obj, recs_vis, H_vsd, H_mssd, H_mspd = [], [], [], [], []
    n_considered = 0

    for (scene_id, im_id), objs in sorted(tcounts.items()):
        if (scene_id, im_id) not in gts:
            raise ValueError(f"no GT for target image scene {scene_id} im {im_id}")
        img = gts[(scene_id, im_id)]
        insts = img.instances
        obj_ids = np.array([g.obj_id for g in insts], dtype=np.int64)
        vis = np.array([g.visib_fract for g in insts], dtype=np.float64)
        valid = gt_valid_mask(obj_ids, vis, objs, cfg.visib_gt_min)
        size = (img.width, img.height)
        mspd_scale = MSPD_REFERENCE_WIDTH / img.width
        depth_test = None
        if with_vsd:
            depth_test = check_shape(f"depth_test of scene {scene_id} im {im_id}", get_depth(scene_id, im_id), (img.height, img.width))

        for obj, inst_count in sorted(objs.items()):
            g_idx = np.flatnonzero(obj_ids == obj)
            g_valid = valid[g_idx]
            if obj not in models_info:
                raise ValueError(f"object {obj} has no models_info entry")
            if obj not in model_points:
                raise ValueError(f"object {obj} has no model points")
            diameter = float(models_info[obj]["diameter"])
            pts = check_shape(f"model_points[{obj}]", model_points[obj], (None, 3))
            if obj not in syms_cache:
                syms_cache[obj] = np.stack(symmetry_transforms(models_info[obj], cfg.max_sym_disc_step))
            syms = syms_cache[obj]

            rows = ests_by.get((scene_id, im_id, obj), [])
            scores = np.array([r.score for r in rows], dtype=np.float64)
            kept = [rows[i] for i in top_n_order(scores, inst_count)] if rows else []
            n_considered += len(kept)
            E, G = len(kept), len(g_idx)
            e_mssd = np.full((E, G), np.inf)
            e_mspd = np.full((E, G), np.inf)
            e_vsd = np.full((E, G, len(taus)), np.inf)
            if E and g_valid.any():
                render = _renderer_for(render_depth, obj) if with_vsd else None
                gt_depths = {}
                for j in np.flatnonzero(g_valid):
                    g = insts[g_idx[j]]
                    if with_vsd:
                        gt_depths[j] = check_shape("rendered GT depth", render(g.cam_from_model, img.K, size), depth_test.shape)
                for i, r in enumerate(kept):
                    d_est = check_shape("rendered estimate depth", render(r.cam_from_model, img.K, size), depth_test.shape) if with_vsd else None
                    for j in np.flatnonzero(g_valid):
                        g = insts[g_idx[j]]
                        e_mssd[i, j] = mssd(r.R, r.t, g.R, g.t, pts, syms) / diameter
                        e_mspd[i, j] = mspd(r.R, r.t, g.R, g.t, img.K, pts, syms) * mspd_scale
                        if with_vsd:
                            e_vsd[i, j] = vsd(
                                d_est, gt_depths[j], depth_test, img.K, cfg.vsd_delta, taus,
                                cfg.vsd_normalized_by_diameter, diameter, cfg.vsd_cost,
                            )
            ksc = np.array([r.score for r in kept], dtype=np.float64)
            hit_mssd = match_object(ksc, e_mssd, th_mssd, g_valid, None).gt_matched  # (T, G)
            hit_mspd = match_object(ksc, e_mspd, th_mspd, g_valid, None).gt_matched
            if with_vsd:
                hit_vsd = np.stack([match_object(ksc, e_vsd[:, :, k], th_vsd, g_valid, None).gt_matched for k in range(len(taus))])
            else:
                hit_vsd = np.zeros((len(taus), len(th_vsd), G), dtype=bool)
            for j in np.flatnonzero(g_valid):
                recs_obj.append(obj)
                recs_vis.append(vis[g_idx[j]])
                H_mssd.append(hit_mssd[:, j])
                H_mspd.append(hit_mspd[:, j])
                H_vsd.append(hit_vsd[:, :, j])

    n = len(recs_obj)
    H_vsd_a = np.array(H_vsd, dtype=bool).reshape(n, len(taus), len(th_vsd))
    H_mssd_a = np.array(H_mssd, dtype=bool).reshape(n, len(th_mssd))
    H_mspd_a = np.array(H_mspd, dtype=bool).reshape(n, len(th_mspd))
    objs_a = np.array(recs_obj, dtype=np.int64)
    vis_a = np.array(recs_vis, dtype=np.float64)

    def sub(mask: np.ndarray) -> RecallBreakdown:
        return _breakdown(H_vsd_a[mask], H_mssd_a[mask], H_mspd_a[mask], with_vsd)

    total = sub(np.ones(n, dtype=bool))
    per_object = {int(o): sub(objs_a == o) for o in np.unique(objs_a)}
    per_vis = {}
    for k, (lo, hi) in enumerate(cfg.visib_buckets):
        last = k == len(cfg.visib_buckets) - 1
        m = (vis_a >= lo) & ((vis_a <= hi) if last else (vis_a < hi))
        per_vis[_bucket_label(lo, hi, last)] = sub(m)

    def mean0(a: np.ndarray) -> np.ndarray:
        return a.mean(axis=0) if len(a) else np.zeros(a.shape[1:])

    vsd_grid = mean0(H_vsd_a) if with_vsd else np.full((len(taus), len(th_vsd)), np.nan)
    curves = {
        "vsd": RecallCurve(thresholds=th_vsd, recalls=vsd_grid.mean(axis=0), unit="VSD error (mean over taus)"),
        "mssd": RecallCurve(thresholds=th_mssd, recalls=mean0(H_mssd_a), unit="fraction of object diameter"),
        "mspd": RecallCurve(thresholds=th_mspd, recalls=mean0(H_mspd_a), unit="px at 640 px image width"),
    }
    return BopScores(
        ar=total.ar,
        ar_vsd=total.ar_vsd,
        ar_mssd=total.ar_mssd,
        ar_mspd=total.ar_mspd,
        per_object=per_object,
        per_visibility=per_vis,
        curves=curves,
        vsd_recalls=vsd_grid,
        n_targets=n,
        n_estimates=n_considered,
        average_time_per_image=average_time_per_image(estimates),
        config=cfg,
    )

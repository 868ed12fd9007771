"""The report files of an evaluation: the BOP19 CSV, the COCO segmentation JSON, and the
report folder (via :mod:`zeropose.bop.report`) with its gallery of estimate | GT overlays
of the best and worst frames."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from zeropose.bop.eval_context import EvalContext, load_frame
from zeropose.bop.eval_types import EvalResult
from zeropose.bop.io import write_bop_csv, write_coco_results
from zeropose.bop.matching import top_n_order
from zeropose.bop.runners import mask_bbox, surface_cloud, visible_mask


@dataclass(frozen=True)
class _ModelStub:
    """What ``draw_overlay`` needs of an object when there is no TemplateSet (baseline, GT)."""

    object_id: str
    model_points: np.ndarray
    diameter: float
    info: Any


def _gallery(result: EvalResult, ctx: EvalContext, ests_by_image: dict, renderer):
    """[(title, (H, W, 3) uint8)]: estimate | GT overlays of the best and worst frames."""
    from zeropose.bop.rle import rle_to_mask
    from zeropose.pipeline import FrameResult, Instance, PoseEstimate, StageTimings, draw_overlay
    from zeropose.pipeline.fit import depth_fit

    scored = [im for im in result.images if not im.note and np.isfinite(im.recall)]
    if not scored or result.config.gallery_frames <= 0:
        return []
    order = sorted(scored, key=lambda im: (-im.recall, im.mean_mssd_frac if np.isfinite(im.mean_mssd_frac) else np.inf))
    n = result.config.gallery_frames
    picks = [("best", im) for im in order[:n]]
    picks += [("worst", im) for im in reversed(order[n:][-n:])]
    models = ctx.models
    stubs = {o: _ModelStub(str(o), surface_cloud(models[o].mesh, 4096, 0).astype(np.float32),
                           float(models[o].info.diameter), models[o].info) for o in models}
    out = []
    zero_t = StageTimings(0.0, 0.0, 0.0, 0.0)
    for kind, im in picks:
        key = (im.scene_id, im.im_id)
        frame = load_frame(ctx.split_dir, key, ctx.cams, ctx.by_image[key])
        kept = []
        for obj, n_inst in ctx.by_image[key].items():
            cand = [e for e in ests_by_image.get(key, []) if e.obj_id == obj]
            kept += [cand[i] for i in top_n_order(np.array([e.score for e in cand]), n_inst)] if cand else []
        insts = []
        for e in kept:
            mask = rle_to_mask(e.mask_rle) if e.mask_rle is not None else np.zeros(frame.depth_mm.shape, bool)
            pose = None if e.cam_from_model is None else PoseEstimate(e.cam_from_model, e.fit, 0.0, 0.0, max(e.template_index, 0))
            insts.append(Instance(str(e.obj_id), e.score, mask, tuple(int(v) for v in e.bbox), pose))
        est_img = draw_overlay(frame, FrameResult(tuple(insts), zero_t), list(stubs.values()))
        g_insts = []
        for g in ctx.gts[key].instances:
            if g.obj_id not in ctx.by_image[key]:
                continue
            m = visible_mask(renderer, models[g.obj_id], g.cam_from_model, frame.K, frame.depth_mm)
            if m.any():
                fit = depth_fit(g.cam_from_model, stubs[g.obj_id].model_points, frame.depth_mm, frame.K, max(10.0, 0.05 * stubs[g.obj_id].diameter))
                g_insts.append(Instance(str(g.obj_id), 1.0, m, tuple(int(v) for v in mask_bbox(m)), PoseEstimate(g.cam_from_model, fit, 0.0, 0.0, 0)))
        gt_img = draw_overlay(frame, FrameResult(tuple(g_insts), zero_t), list(stubs.values()))
        title = f"{kind}: scene {im.scene_id} im {im.im_id}  recall {im.recall:.2f}  left: estimate, right: GT"
        out.append((title, np.concatenate([est_img, gt_img], axis=1)))
    return out


def write_outputs(result: EvalResult, out_dir: Path, ctx: EvalContext, ests_by_image: dict, renderer) -> dict[str, str]:
    from zeropose.bop.report import write_report

    out_dir.mkdir(parents=True, exist_ok=True)
    split = result.config.split
    csv_path = out_dir / f"{result.label}_{result.dataset}-{split}.csv"
    coco_path = out_dir / f"{result.label}_{result.dataset}-{split}_segm.json"
    write_bop_csv(csv_path, result.pose_rows)
    write_coco_results(coco_path, result.seg_rows)
    gallery = _gallery(result, ctx, ests_by_image, renderer)
    files = {"csv": str(csv_path), "coco": str(coco_path)}
    files.update(write_report(replace(result, files=dict(files)), out_dir, gallery))
    return files

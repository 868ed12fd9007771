"""``evaluate_dataset``: onboard a BOP dataset's models, run a method over its target images
(BOP19: only the target objects of each image are prompted), write the BOP19 CSV and the
COCO segmentation JSON, and score them (AR_VSD / AR_MSSD / AR_MSPD / AR, segmentation mAP,
pose and viewpoint errors of the matched instances, time per image by stage).

Methods: ``"dor"`` (the ZeroPose pipeline, optionally fed GT ``mask_visib`` masks instead of
discovery) and ``"baseline"`` (FPFH + RANSAC + ICP of the whole CAD cloud against the whole
scene cloud minus its dominant plane: one pose per target object per image, score = fitness).

Templates are cached as npz files keyed by the mesh file's sha256 and the onboarding
config (plus visual backend version and template schema), so re-runs skip onboarding.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from zeropose.bop import dataset as ds
from zeropose.bop.coco_eval import CocoScores, GtMask, evaluate_segmentation
from zeropose.bop.eval_context import EvalContext, load_context, load_frame
from zeropose.bop.eval_outputs import write_outputs
from zeropose.bop.eval_types import (
    MATCH_MSSD_FRAC,
    METHODS,
    ErrorSummary,
    EvalConfig,
    EvalResult,
    ImageResult,
    InstanceError,
    SubsetScores,
)
from zeropose.bop.instance_errors import match_instance_errors, summarise_errors
from zeropose.bop.io import PoseRow, SegmentationRow
from zeropose.bop.runners import run_baseline, run_dor, surface_cloud
from zeropose.bop.scores import BopScores, evaluate_poses
from zeropose.bop.template_cache import onboard_all, template_cache_key
from zeropose.registration.config import RegistrationConfig

__all__ = [
    "METHODS",
    "MATCH_MSSD_FRAC",
    "EvalConfig",
    "EvalResult",
    "ErrorSummary",
    "ImageResult",
    "InstanceError",
    "SubsetScores",
    "evaluate_dataset",
    "registration_config_for",
    "score_subset",
    "template_cache_key",
]

# RegistrationConfig fields that are lengths (in units of r_O when normalised, mm otherwise).
_LENGTH_FIELDS = ("coarse_voxel", "fine_voxel", "meanshift_bandwidth")


# --- configuration helpers ------------------------------------------------------------------


def registration_config_for(normalization: bool, reference_radius_mm: float | None, base: RegistrationConfig | None = None) -> RegistrationConfig:
    """The registration config of a run: ``base`` as is when normalising; otherwise
    ``normalize=False`` with every length (voxels, mean-shift bandwidth) multiplied by
    ``reference_radius_mm``, so an object of that radius sees the same settings in mm."""
    base = base or RegistrationConfig()
    if normalization:
        return base
    if reference_radius_mm is None or not reference_radius_mm > 0:
        raise ValueError(f"reference_radius_mm must be > 0 without normalisation, got {reference_radius_mm}")
    r = float(reference_radius_mm)
    return replace(base, normalize=False, **{k: getattr(base, k) * r for k in _LENGTH_FIELDS})


# --- the runner -----------------------------------------------------------------------------


class _Progress:
    def __init__(self, total: int, desc: str, enabled: bool) -> None:
        self._bar = None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, file=sys.stderr, unit="img", leave=False)

    def update(self, **postfix) -> None:
        if self._bar is not None:
            self._bar.set_postfix(postfix, refresh=False)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _score_poses(ctx: EvalContext, rows: list[PoseRow], renderer, vsd: bool) -> BopScores:
    keys = set(ctx.by_image)
    rows = [r for r in rows if (r.scene_id, r.im_id) in keys]

    def depth_test(s: int, i: int) -> np.ndarray:
        return ds.load_depth(ds.depth_path(ctx.split_dir, s, i), ctx.cams[s][i]["depth_scale"])

    def render_depth(obj, T, K, size):
        return renderer.render(ctx.models[obj], T, K, size).depth

    return evaluate_poses(rows, ctx.gts, ctx.targets, ctx.models_info, {o: v["points"] for o, v in ctx.info.items()},
                          render_depth=render_depth if vsd else None, depth_tests=depth_test if vsd else None, config=ctx.eval_cfg)


def _score_segmentation(ctx: EvalContext, seg_rows: list[SegmentationRow]) -> CocoScores | None:
    if not ctx.have_masks:
        return None
    gt_m, extra = [], []
    for key, img in ctx.gts.items():
        s, i = key
        n0 = len(gt_m)
        for k, g in enumerate(img.instances):
            if g.obj_id in ctx.by_image[key]:
                gt_m.append(GtMask(s, i, g.obj_id, ds.load_mask(ds.mask_visib_path(ctx.split_dir, s, i, k))))
        if len(gt_m) == n0:
            extra.append((s, i, img.width, img.height))
    keys = set(ctx.by_image)
    return evaluate_segmentation(gt_m, [r for r in seg_rows if (r.scene_id, r.im_id) in keys], extra)


def score_subset(dataset_dir: str | Path, result: EvalResult, max_images: int, *, renderer: Any = None) -> SubsetScores:
    """Re-score ``result`` (from ``evaluate_dataset`` on ``dataset_dir``) on its first
    ``max_images`` target images, e.g. to compare with a run limited by ``max_images``."""
    ctx = load_context(dataset_dir, replace(result.config, max_images=max_images))
    own = renderer is None and result.config.vsd
    if own:
        from zeropose.render import Renderer

        renderer = Renderer()
    try:
        scores = _score_poses(ctx, list(result.pose_rows), renderer, result.config.vsd)
        seg = _score_segmentation(ctx, list(result.seg_rows))
    finally:
        if own:
            renderer.close()
    ims = [im for im in result.images if (im.scene_id, im.im_id) in ctx.by_image and not im.note]
    sec = float(np.mean([im.total_s for im in ims])) if ims else float("nan")
    return SubsetScores(scores, seg, sec, len(ctx.by_image))


def evaluate_dataset(dataset_dir: str | Path, config: EvalConfig | None = None, *, renderer: Any = None) -> EvalResult:
    """Run ``config.method`` over the BOP19 targets of ``dataset_dir`` and score it.

    ``dataset_dir``: a BOP dataset folder (``models/obj_XXXXXX.ply`` in mm +
    ``models_info.json``, ``<split>/<scene>/{rgb,depth,scene_camera.json,scene_gt.json}``,
    optional ``scene_gt_info.json`` and ``mask_visib/``, the targets file). The folder is
    only read. ``renderer``: a shared :class:`zeropose.render.Renderer` (default: a private
    one, closed at the end). Raises ``FileNotFoundError`` / ``ValueError`` on a bad dataset
    or when ``gt_masks`` is asked for and the split has no ``mask_visib`` masks.
    """
    cfg = config or EvalConfig()
    ctx = load_context(dataset_dir, cfg)
    if cfg.gt_masks and not ctx.have_masks:
        raise ValueError(f"--gt-masks needs mask_visib masks for every GT instance; {ctx.split_dir} has none (or not all)")
    notes: list[str] = []
    if cfg.method == "baseline":
        for o, m in ctx.models.items():
            ctx.info[o]["cloud"] = surface_cloud(m.mesh, cfg.baseline_model_points, cfg.seed)
    ref_radius = cfg.reference_radius_mm
    if ref_radius is None:
        ref_radius = float(np.median([m.info.radius for m in ctx.models.values()]))
    reg_cfg = registration_config_for(cfg.normalization, ref_radius)
    label = cfg.method_label
    out_dir = Path(cfg.out_dir) if cfg.out_dir is not None else None
    cache_dir = Path(cfg.cache_dir) if cfg.cache_dir is not None else (out_dir.parent / ".cache" if out_dir is not None else None)

    own_renderer = renderer is None
    if own_renderer:
        from zeropose.render import Renderer

        renderer = Renderer()
    try:
        from zeropose.onboarding import OnboardingConfig
        from zeropose.pipeline import Estimator, PipelineConfig

        onb_cfg = OnboardingConfig(num_templates=cfg.num_templates, visual_backend=cfg.visual_backend, seed=cfg.seed, geometry=reg_cfg)
        pipe_cfg = PipelineConfig(visual_backend=cfg.visual_backend, proposal_backend=cfg.proposal_backend, top_k=cfg.top_k,
                                  viewpoint_filtering=cfg.viewpoint_filtering, seed=cfg.seed,
                                  registration=replace(reg_cfg, seed=cfg.registration_seed))
        sets, onboarding_s, hits, estimator = None, 0.0, 0, None
        if cfg.method == "dor":
            estimator = Estimator(pipe_cfg)
            sets, onboarding_s, hits = onboard_all(ctx.models, ctx.mesh_files, onb_cfg, cache_dir, renderer, estimator.visual_backend,
                                                         cfg.grey_cad)

        pose_rows, seg_rows, images, ests_by_image = [], [], [], {}
        bar = _Progress(len(ctx.by_image), label, cfg.progress)
        try:
            for key, objs in ctx.by_image.items():
                s, i = key
                try:
                    frame = load_frame(ctx.split_dir, key, ctx.cams, objs)
                except ValueError as exc:
                    notes.append(f"scene {s} im {i} skipped: {exc}")
                    images.append(ImageResult(s, i, 0.0, 0.0, 0.0, 0.0, 0, note=str(exc)))
                    bar.update()
                    continue
                if cfg.method == "dor":
                    gm = None
                    if cfg.gt_masks:
                        gm = [(g.obj_id, ds.load_mask(ds.mask_visib_path(ctx.split_dir, s, i, k)))
                              for k, g in enumerate(ctx.gts[key].instances) if g.obj_id in objs]
                    ests, tm = run_dor(estimator, frame, sets, objs, gm)
                else:
                    ests, tm, failures = run_baseline(frame, objs, ctx.models, ctx.info, renderer, cfg)
                    notes += [f"scene {s} im {i} baseline failed for {f}" for f in failures]
                ests_by_image[key] = ests
                for e in ests:
                    if e.cam_from_model is not None:
                        pose_rows.append(PoseRow.from_transform(s, i, e.obj_id, e.score, e.cam_from_model, tm["total"]))
                    if e.mask_rle is not None:
                        seg_rows.append(SegmentationRow(s, i, e.obj_id, e.score, e.bbox, e.mask_rle, tm["total"]))
                images.append(ImageResult(s, i, tm["discovery"], tm["orientation"], tm["registration"], tm["total"], len(ests)))
                bar.update(s_per_img=f"{tm['total']:.1f}")
        finally:
            bar.close()

        scores = _score_poses(ctx, pose_rows, renderer, cfg.vsd)
        images, inst_errs, n_valid = _per_image(ctx, images, pose_rows, ests_by_image, sets)
        segmentation, seg_note = _score_segmentation(ctx, seg_rows), ""
        if segmentation is None:
            seg_note = f"no mask_visib masks in {ctx.split_dir}: segmentation mAP skipped (and --gt-masks unavailable)"
            notes.append(seg_note)
        elif cfg.gt_masks:
            seg_note = "masks are the GT mask_visib fed to the pipeline, so mAP only reflects dropped masks and score order"
        elif cfg.method == "baseline":
            seg_note = "baseline masks: the model rendered at the estimated pose, cut by the scene depth"
        if cfg.method == "baseline":
            notes.append("baseline stages: discovery = scene cloud and dominant-plane removal, registration = FPFH + "
                         "RANSAC + ICP per target object; total also counts rendering the masks")

        ok = [im for im in images if not im.note]
        mean_t = {k: float(np.mean([getattr(im, f"{k}_s") for im in ok])) if ok else float("nan")
                  for k in ("discovery", "orientation", "registration", "total")}
        settings = {
            "eval": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()},
            "method_label": label,
            "reference_radius_mm": ref_radius,
            "pipeline": asdict(pipe_cfg) if cfg.method == "dor" else None,
            "onboarding": onb_cfg.to_dict() if cfg.method == "dor" else None,
            "baseline": {"voxel": f"{cfg.baseline_voxel_frac} x diameter", "plane_removal_mm": cfg.baseline_plane_mm,
                         "model_points": cfg.baseline_model_points,
                         "registration": asdict(RegistrationConfig(seed=cfg.seed))} if cfg.method == "baseline" else None,
            "bop_eval": asdict(ctx.eval_cfg),
            "metric_model_points": {o: int(len(v["points"])) for o, v in ctx.info.items()},
        }
        result = EvalResult(
            dataset=ctx.dataset_dir.resolve().name.replace("_", "-"), label=label, config=cfg, scores=scores,
            segmentation=segmentation, segmentation_note=seg_note, images=tuple(images), instance_errors=tuple(inst_errs),
            errors=summarise_errors(inst_errs, n_valid), mean_timings_s=mean_t, onboarding_s=float(onboarding_s),
            onboarding_cache_hits=hits, pose_rows=tuple(pose_rows), seg_rows=tuple(seg_rows), settings=settings, notes=tuple(notes),
        )
        if out_dir is not None:
            result = replace(result, files=write_outputs(result, out_dir, ctx, ests_by_image, renderer))
        return result
    finally:
        if own_renderer:
            renderer.close()


def _per_image(ctx: EvalContext, images: list[ImageResult], pose_rows: list[PoseRow], ests_by_image: dict, sets):
    """Per-image recall and mean MSSD, and the instance errors of every image."""
    inst_errs, n_valid, out = [], 0, []
    rows_by_image: dict[tuple[int, int], list[PoseRow]] = {}
    for r in pose_rows:
        rows_by_image.setdefault((r.scene_id, r.im_id), []).append(r)
    for im in images:
        key = (im.scene_id, im.im_id)
        objs = ctx.by_image[key]
        errs, nv = match_instance_errors(key, ctx.gts[key], objs, ests_by_image.get(key, []), ctx.info, sets, ctx.syms, ctx.eval_cfg)
        inst_errs.extend(errs)
        n_valid += nv
        recall = float("nan")
        if nv:
            sub_t = [t for t in ctx.targets if (t.scene_id, t.im_id) == key]
            sc = evaluate_poses(rows_by_image.get(key, []), {key: ctx.gts[key]}, sub_t, ctx.models_info,
                                {o: ctx.info[o]["points"] for o in objs}, config=ctx.eval_cfg)
            recall = 0.5 * (sc.ar_mssd + sc.ar_mspd)
        fr = [e.mssd_frac for e in errs]
        out.append(replace(im, recall=recall, mean_mssd_frac=float(np.mean(fr)) if fr else float("nan")))
    return out, inst_errs, n_valid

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

import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from zeropose.bop import dataset as ds
from zeropose.bop.coco_eval import CocoScores, GtMask, evaluate_segmentation
from zeropose.bop.errors import mspd, mssd, viewpoint_error_deg
from zeropose.bop.io import PoseRow, SegmentationRow, write_bop_csv, write_coco_results
from zeropose.bop.matching import gt_valid_mask, match_greedy, top_n_order
from zeropose.bop.scores import MSPD_REFERENCE_WIDTH, BopEvalConfig, BopScores, evaluate_poses
from zeropose.bop.symmetries import symmetry_transforms
from zeropose.registration.config import RegistrationConfig

METHODS = ("dor", "baseline")
# RegistrationConfig fields that are lengths (in units of r_O when normalised, mm otherwise).
_LENGTH_FIELDS = ("coarse_voxel", "fine_voxel", "meanshift_bandwidth")
# Loosest BOP19 MSSD threshold (x diameter): a GT instance with an estimate under it is "matched".
MATCH_MSSD_FRAC = 0.5


@dataclass(frozen=True)
class EvalConfig:
    """What ``evaluate_dataset`` runs and writes.

    split / targets_file: the split folder and the BOP19 targets file (relative to the dataset
      folder, or absolute). out_dir: report folder (None = write nothing). cache_dir: template
      cache (None = ``out_dir/../.cache``; no caching when both are None).
    method: "dor" or "baseline". gt_masks: feed GT ``mask_visib`` masks instead of discovery.
    viewpoint_filtering / normalization / top_k / num_templates: ablations of DOR.
    reference_radius_mm: radius used to turn the normalised registration lengths into mm when
      ``normalization`` is False (None = the median r_O of the target models).
    baseline_voxel_frac: baseline voxel = this x object diameter; baseline_plane_mm: inlier
      distance of the dominant-plane removal (0 = keep the whole cloud); baseline_model_points:
      points sampled on the whole CAD surface for the baseline.
    vsd: compute AR_VSD (renders every estimate and GT). max_images: first N target images.
    label: method name in file names and the report (None = derived from the options).
    max_model_points: model vertices used by MSSD / MSPD (deterministic subsample above it).
    gallery_frames: best and worst frames each in the gallery.
    """

    split: str = "test"
    targets_file: str = "test_targets_bop19.json"
    out_dir: str | Path | None = None
    cache_dir: str | Path | None = None
    method: str = "dor"
    num_templates: int = 42
    gt_masks: bool = False
    viewpoint_filtering: bool = True
    normalization: bool = True
    top_k: int = 5
    max_images: int | None = None
    visual_backend: str = "handcrafted"
    proposal_backend: str = "rgbd"
    reference_radius_mm: float | None = None
    baseline_voxel_frac: float = 0.05
    baseline_plane_mm: float = 8.0
    baseline_model_points: int = 8000
    vsd: bool = True
    label: str | None = None
    max_model_points: int = 20000
    gallery_frames: int = 3
    progress: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.top_k < 1:
            raise ValueError(f"top_k must be >= 1, got {self.top_k}")
        if self.num_templates < 1:
            raise ValueError(f"num_templates must be >= 1, got {self.num_templates}")
        if self.max_images is not None and self.max_images < 1:
            raise ValueError(f"max_images must be >= 1 or None, got {self.max_images}")
        if not self.baseline_voxel_frac > 0:
            raise ValueError(f"baseline_voxel_frac must be > 0, got {self.baseline_voxel_frac}")
        if self.reference_radius_mm is not None and not self.reference_radius_mm > 0:
            raise ValueError(f"reference_radius_mm must be > 0, got {self.reference_radius_mm}")
        if self.method == "baseline" and self.gt_masks:
            raise ValueError("gt_masks applies to the dor method only")

    @property
    def method_label(self) -> str:
        """Name used in file names: ``zeropose-dor[-gtmasks][-novpf][-nonorm][-topK][-tN]``."""
        if self.label:
            return self.label.replace("_", "-")
        if self.method == "baseline":
            return "globalreg-baseline"
        parts = ["zeropose-dor"]
        if self.gt_masks:
            parts.append("gtmasks")
        if not self.viewpoint_filtering:
            parts.append("novpf")
        if not self.normalization:
            parts.append("nonorm")
        if self.top_k != 5:
            parts.append(f"top{self.top_k}")
        if self.num_templates != 42:
            parts.append(f"t{self.num_templates}")
        return "-".join(parts)


@dataclass(frozen=True)
class ImageResult:
    """One target image: seconds per stage, estimates written, and how well it went.

    recall: mean of AR_MSSD and AR_MSPD over this image's valid GT instances (nan if none).
    mean_mssd_frac: mean MSSD / diameter of the GT instances that got an estimate (nan if none).
    """

    scene_id: int
    im_id: int
    discovery_s: float
    orientation_s: float
    registration_s: float
    total_s: float
    num_estimates: int
    recall: float = float("nan")
    mean_mssd_frac: float = float("nan")
    note: str = ""


@dataclass(frozen=True)
class InstanceError:
    """Errors of the estimate assigned to one valid GT instance (greedy, by score).

    matched: MSSD < ``MATCH_MSSD_FRAC`` x diameter. viewpoint_template_deg: angle between the
    chosen template's viewing direction and the GT one (nan for the baseline);
    viewpoint_pose_deg: the same for the estimated pose. Both are minimised over symmetries.
    """

    scene_id: int
    im_id: int
    obj_id: int
    gt_index: int
    visib_fract: float
    score: float
    mssd_mm: float
    mssd_frac: float
    mspd_px: float
    viewpoint_template_deg: float
    viewpoint_pose_deg: float
    matched: bool


@dataclass(frozen=True)
class ErrorSummary:
    """Means / medians over matched instances (nan when none)."""

    n_valid_gt: int
    n_with_estimate: int
    n_matched: int
    mssd_mm_mean: float
    mssd_mm_median: float
    mssd_frac_median: float
    mspd_px_median: float
    viewpoint_template_deg_mean: float
    viewpoint_template_deg_median: float
    viewpoint_pose_deg_mean: float
    viewpoint_pose_deg_median: float


@dataclass(frozen=True)
class EvalResult:
    """Everything ``evaluate_dataset`` measured. ``files`` maps a kind ("csv", "coco",
    "report", ...) to the written path (empty when ``out_dir`` is None)."""

    dataset: str
    label: str
    config: EvalConfig
    scores: BopScores
    segmentation: CocoScores | None
    segmentation_note: str
    images: tuple[ImageResult, ...]
    instance_errors: tuple[InstanceError, ...]
    errors: ErrorSummary
    mean_timings_s: dict[str, float]
    onboarding_s: float
    onboarding_cache_hits: int
    pose_rows: tuple[PoseRow, ...]
    seg_rows: tuple[SegmentationRow, ...]
    settings: dict
    notes: tuple[str, ...] = ()
    files: dict[str, str] = field(default_factory=dict)

    @property
    def seconds_per_image(self) -> float:
        return self.mean_timings_s.get("total", float("nan"))

    @property
    def map(self) -> float:
        """Segmentation mAP, nan when it could not be computed."""
        return float(self.segmentation.map) if self.segmentation is not None and self.segmentation.map >= 0 else float("nan")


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


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def template_cache_key(mesh_file: str | Path, onboarding_config: Any, visual_name: str, visual_version: str) -> str:
    """``<mesh sha256[:16]>-<config sha256[:12]>``: the file bytes and everything that shapes
    the templates (onboarding config incl. geometry, visual backend + version, schema)."""
    from zeropose.onboarding import SCHEMA_VERSION

    blob = json.dumps({"config": onboarding_config.to_dict(), "visual": [visual_name, str(visual_version)],
                       "schema": SCHEMA_VERSION}, sort_keys=True, default=str)
    return f"{_file_sha256(Path(mesh_file))[:16]}-{hashlib.sha256(blob.encode()).hexdigest()[:12]}"


# --- the runner -----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Est:
    """One written estimate (internal): what the CSV, COCO file and gallery need."""

    obj_id: int
    score: float
    cam_from_model: np.ndarray | None
    mask_rle: dict | None
    bbox: tuple[float, float, float, float]
    template_index: int
    fit: float = 0.0  # DOR: depth fit of the pose; baseline: ICP fitness


@dataclass(frozen=True)
class _ModelStub:
    """What ``draw_overlay`` needs of an object when there is no TemplateSet (baseline, GT)."""

    object_id: str
    model_points: np.ndarray
    diameter: float
    info: Any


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


def _resolve_targets(dataset_dir: Path, cfg: EvalConfig):
    tpath = Path(cfg.targets_file)
    if not tpath.is_absolute():
        tpath = dataset_dir / tpath
    if not tpath.is_file():
        raise FileNotFoundError(f"targets file {tpath} not found")
    targets = [t for t in ds.load_targets(tpath) if t.obj_id is not None and t.inst_count is not None]
    if not targets:
        raise ValueError(f"{tpath} has no BOP19 targets (obj_id + inst_count)")
    by_image: dict[tuple[int, int], dict[int, int]] = {}
    for t in targets:
        by_image.setdefault((t.scene_id, t.im_id), {})[t.obj_id] = t.inst_count
    keys = sorted(by_image)
    if cfg.max_images is not None:
        keys = keys[: cfg.max_images]
    keep = set(keys)
    return [t for t in targets if (t.scene_id, t.im_id) in keep], {k: by_image[k] for k in keys}


def _gt_masks_available(split_dir: Path, gts: dict) -> bool:
    for (s, i), img in gts.items():
        for g in range(len(img.instances)):
            if not ds.mask_visib_path(split_dir, s, i, g).is_file():
                return False
    return True


def _subsample_rows(points: np.ndarray, cap: int, seed: int) -> np.ndarray:
    if len(points) <= cap:
        return points
    idx = np.random.default_rng(seed).choice(len(points), cap, replace=False)
    return points[np.sort(idx)]


def _onboard_all(models: dict, mesh_files: dict, onb_cfg, cache_dir: Path | None, renderer, visual) -> tuple[dict, float, int]:
    from zeropose.onboarding import TemplateStoreError, load_template_set, onboard, save_template_set

    t0 = time.perf_counter()
    sets, hits = {}, 0
    for obj, model in models.items():
        path = None
        if cache_dir is not None:
            key = template_cache_key(mesh_files[obj], onb_cfg, visual.name, visual.version)
            path = cache_dir / f"obj_{obj:06d}_{key}.npz"
            if path.is_file():
                try:
                    sets[obj] = load_template_set(path)
                    hits += 1
                    continue
                except TemplateStoreError:
                    pass
        ts = onboard(model, onb_cfg, object_id=str(obj), visual=visual, renderer=renderer)
        if path is not None:
            save_template_set(ts, path)
        sets[obj] = ts
    return sets, time.perf_counter() - t0, hits


def _surface_cloud(mesh, n: int, seed: int) -> np.ndarray:
    """(n, 3) float64 points sampled on the whole mesh surface, mm (deterministic)."""
    import trimesh

    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts, dtype=np.float64)


def _remove_dominant_plane(points: np.ndarray, distance_mm: float, seed: int) -> np.ndarray:
    """Scene points (N, 3) mm -> the points farther than ``distance_mm`` from the dominant plane."""
    if distance_mm <= 0 or len(points) < 100:
        return points
    from zeropose.registration._open3d import require_open3d

    o3d = require_open3d()
    o3d.utility.random.seed(int(seed))
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64))
    pcd = pcd.voxel_down_sample(max(1.0, 0.4 * distance_mm))
    _, inliers = pcd.segment_plane(distance_mm, 3, 200)
    pts = np.asarray(pcd.points)
    keep = np.ones(len(pts), dtype=bool)
    keep[np.asarray(inliers, dtype=np.int64)] = False
    return pts[keep] if keep.sum() >= 100 else pts


def _visible_mask(renderer, model, T: np.ndarray, K: np.ndarray, depth_mm: np.ndarray, delta_mm: float = 15.0) -> np.ndarray:
    """(H, W) bool: where the model at ``T`` is rendered and not behind the scene depth."""
    H, W = depth_mm.shape
    d = renderer.render(model, T, K, (W, H)).depth
    return (d > 0) & ((depth_mm == 0) | (d <= depth_mm + delta_mm))


def _bbox(mask: np.ndarray) -> tuple[float, float, float, float]:
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return (0.0, 0.0, 0.0, 0.0)
    return (float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1))


def _run_baseline(frame, objs: dict[int, int], models: dict, info: dict, renderer, cfg: EvalConfig):
    from zeropose.geometry.camera import backproject
    from zeropose.registration import RegistrationError, global_registration_baseline

    t0 = time.perf_counter()
    scene = backproject(frame.depth_mm, frame.K, frame.depth_mm > 0)
    scene = _remove_dominant_plane(scene, cfg.baseline_plane_mm, cfg.seed)
    t_prep = time.perf_counter() - t0
    t1 = time.perf_counter()
    reg_cfg = RegistrationConfig(seed=cfg.seed)
    poses, failures = [], []
    for obj in sorted(objs):
        try:
            T, fit = global_registration_baseline(scene, info[obj]["cloud"], cfg.baseline_voxel_frac * info[obj]["diameter"], reg_cfg)
        except RegistrationError as exc:
            failures.append(f"obj {obj}: {exc}")
            continue
        if not fit > 0:
            failures.append(f"obj {obj}: no alignment (fitness 0)")
            continue
        poses.append((obj, T, fit))
    t_reg = time.perf_counter() - t1
    ests = []
    for obj, T, fit in poses:
        m = _visible_mask(renderer, models[obj], T, frame.K, frame.depth_mm)
        ests.append(_Est(obj, float(fit), T, _rle(m), _bbox(m), -1, float(fit)))
    total = time.perf_counter() - t0
    return ests, {"discovery": t_prep, "orientation": 0.0, "registration": t_reg, "total": total}, failures


def _rle(mask: np.ndarray) -> dict:
    from zeropose.bop.rle import mask_to_rle

    return mask_to_rle(mask)


def _run_dor(estimator, frame, sets: dict, objs: dict[int, int], gt_masks: list | None):
    prompted = [sets[o] for o in sorted(objs)]
    masks = None if gt_masks is None else [(str(o), m) for o, m in gt_masks]
    res = estimator.estimate(frame, prompted, masks=masks)
    ests = []
    for inst in res.instances:
        T = inst.pose.cam_from_model if inst.pose is not None else None
        ti = inst.pose.template_index if inst.pose is not None else -1
        fit = inst.pose.depth_fit if inst.pose is not None else 0.0
        ests.append(_Est(int(inst.object_id), float(inst.score), T, inst.rle(), tuple(float(v) for v in inst.bbox), int(ti), float(fit)))
    t = res.timings
    return ests, {"discovery": t.discovery, "orientation": t.orientation, "registration": t.registration, "total": t.total}


def _center(info_entry: dict) -> np.ndarray:
    try:
        return np.array([info_entry[f"min_{a}"] + 0.5 * info_entry[f"size_{a}"] for a in "xyz"], dtype=np.float64)
    except KeyError:
        return np.zeros(3)


def _instance_errors(key, img, objs, ests_img: list[_Est], info: dict, sets: dict | None, syms: dict, eval_cfg: BopEvalConfig):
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


def _summary(errs: list[InstanceError], n_valid: int) -> ErrorSummary:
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


def _load_frame(split_dir: Path, key, cams: dict, objs):
    from zeropose.pipeline import Frame

    s, i = key
    cam = cams[s][i]
    rgb = ds.load_rgb(ds.rgb_path(split_dir, s, i))
    depth = ds.load_depth(ds.depth_path(split_dir, s, i), cam["depth_scale"])
    return Frame.create(rgb, depth, cam["cam_K"], 1.0, object_ids=[str(o) for o in sorted(objs)], frame_id=f"{s}/{i}")


@dataclass
class _Context:
    """A loaded dataset (internal): paths, targets, GT, models and their metric points."""

    dataset_dir: Path
    split_dir: Path
    targets: list
    by_image: dict
    gts: dict
    models_info: dict
    models: dict
    mesh_files: dict
    info: dict
    syms: dict
    cams: dict
    have_masks: bool
    eval_cfg: BopEvalConfig


def _load_context(dataset_dir: str | Path, cfg: EvalConfig) -> _Context:
    from zeropose.mesh import load_mesh

    dataset_dir = Path(dataset_dir)
    split_dir = dataset_dir / cfg.split
    models_dir = dataset_dir / "models"
    for p in (dataset_dir, split_dir, models_dir):
        if not p.is_dir():
            raise FileNotFoundError(f"{p} is not a folder (expected a BOP dataset)")
    targets, by_image = _resolve_targets(dataset_dir, cfg)
    gts = ds.load_split_gts(split_dir, targets)
    models_info = ds.load_models_info(models_dir / "models_info.json")
    obj_ids = sorted({t.obj_id for t in targets})
    missing = [o for o in obj_ids if o not in models_info]
    if missing:
        raise ValueError(f"objects {missing} have no entry in {models_dir / 'models_info.json'}")
    mesh_files = {o: ds.model_path(models_dir, o) for o in obj_ids}
    models = {o: load_mesh(mesh_files[o], units="mm") for o in obj_ids}
    eval_cfg = BopEvalConfig()
    info = {}
    for o in obj_ids:
        verts = _subsample_rows(np.asarray(models[o].mesh.vertices, dtype=np.float64), cfg.max_model_points, cfg.seed)
        info[o] = {"points": verts, "diameter": float(models_info[o]["diameter"]), "entry": models_info[o]}
    syms = {o: np.stack(symmetry_transforms(models_info[o], eval_cfg.max_sym_disc_step)) for o in obj_ids}
    cams = {s: ds.load_scene_camera(ds.scene_camera_path(split_dir, s)) for s in sorted({k[0] for k in by_image})}
    return _Context(dataset_dir, split_dir, targets, by_image, gts, models_info, models, mesh_files, info, syms, cams,
                    _gt_masks_available(split_dir, gts), eval_cfg)


def _score_poses(ctx: _Context, rows: list[PoseRow], renderer, vsd: bool) -> BopScores:
    keys = set(ctx.by_image)
    rows = [r for r in rows if (r.scene_id, r.im_id) in keys]

    def depth_test(s: int, i: int) -> np.ndarray:
        return ds.load_depth(ds.depth_path(ctx.split_dir, s, i), ctx.cams[s][i]["depth_scale"])

    def render_depth(obj, T, K, size):
        return renderer.render(ctx.models[obj], T, K, size).depth

    return evaluate_poses(rows, ctx.gts, ctx.targets, ctx.models_info, {o: v["points"] for o, v in ctx.info.items()},
                          render_depth=render_depth if vsd else None, depth_tests=depth_test if vsd else None, config=ctx.eval_cfg)


def _score_segmentation(ctx: _Context, seg_rows: list[SegmentationRow]) -> CocoScores | None:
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


@dataclass(frozen=True)
class SubsetScores:
    """Scores of an :class:`EvalResult` restricted to its first ``n_images`` target images."""

    scores: BopScores
    segmentation: CocoScores | None
    seconds_per_image: float
    n_images: int

    @property
    def map(self) -> float:
        return float(self.segmentation.map) if self.segmentation is not None and self.segmentation.map >= 0 else float("nan")


def score_subset(dataset_dir: str | Path, result: EvalResult, max_images: int, *, renderer: Any = None) -> SubsetScores:
    """Re-score ``result`` (from ``evaluate_dataset`` on ``dataset_dir``) on its first
    ``max_images`` target images, e.g. to compare with a run limited by ``max_images``."""
    ctx = _load_context(dataset_dir, replace(result.config, max_images=max_images))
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
    ctx = _load_context(dataset_dir, cfg)
    if cfg.gt_masks and not ctx.have_masks:
        raise ValueError(f"--gt-masks needs mask_visib masks for every GT instance; {ctx.split_dir} has none (or not all)")
    notes: list[str] = []
    if cfg.method == "baseline":
        for o, m in ctx.models.items():
            ctx.info[o]["cloud"] = _surface_cloud(m.mesh, cfg.baseline_model_points, cfg.seed)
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
                                  viewpoint_filtering=cfg.viewpoint_filtering, registration=reg_cfg, seed=cfg.seed)
        sets, onboarding_s, hits, estimator = None, 0.0, 0, None
        if cfg.method == "dor":
            estimator = Estimator(pipe_cfg)
            sets, onboarding_s, hits = _onboard_all(ctx.models, ctx.mesh_files, onb_cfg, cache_dir, renderer, estimator.visual_backend)

        pose_rows, seg_rows, images, ests_by_image = [], [], [], {}
        bar = _Progress(len(ctx.by_image), label, cfg.progress)
        try:
            for key, objs in ctx.by_image.items():
                s, i = key
                try:
                    frame = _load_frame(ctx.split_dir, key, ctx.cams, objs)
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
                    ests, tm = _run_dor(estimator, frame, sets, objs, gm)
                else:
                    ests, tm, failures = _run_baseline(frame, objs, ctx.models, ctx.info, renderer, cfg)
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
            errors=_summary(inst_errs, n_valid), mean_timings_s=mean_t, onboarding_s=float(onboarding_s),
            onboarding_cache_hits=hits, pose_rows=tuple(pose_rows), seg_rows=tuple(seg_rows), settings=settings, notes=tuple(notes),
        )
        if out_dir is not None:
            result = replace(result, files=_write_outputs(result, out_dir, ctx, ests_by_image, renderer))
        return result
    finally:
        if own_renderer:
            renderer.close()


def _per_image(ctx: _Context, images: list[ImageResult], pose_rows: list[PoseRow], ests_by_image: dict, sets):
    """Per-image recall and mean MSSD, and the instance errors of every image."""
    inst_errs, n_valid, out = [], 0, []
    rows_by_image: dict[tuple[int, int], list[PoseRow]] = {}
    for r in pose_rows:
        rows_by_image.setdefault((r.scene_id, r.im_id), []).append(r)
    for im in images:
        key = (im.scene_id, im.im_id)
        objs = ctx.by_image[key]
        errs, nv = _instance_errors(key, ctx.gts[key], objs, ests_by_image.get(key, []), ctx.info, sets, ctx.syms, ctx.eval_cfg)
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


# --- outputs --------------------------------------------------------------------------------


def _gallery(result: EvalResult, ctx: _Context, ests_by_image: dict, renderer):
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
    stubs = {o: _ModelStub(str(o), _surface_cloud(models[o].mesh, 4096, 0).astype(np.float32),
                           float(models[o].info.diameter), models[o].info) for o in models}
    out = []
    zero_t = StageTimings(0.0, 0.0, 0.0, 0.0)
    for kind, im in picks:
        key = (im.scene_id, im.im_id)
        frame = _load_frame(ctx.split_dir, key, ctx.cams, ctx.by_image[key])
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
            m = _visible_mask(renderer, models[g.obj_id], g.cam_from_model, frame.K, frame.depth_mm)
            if m.any():
                fit = depth_fit(g.cam_from_model, stubs[g.obj_id].model_points, frame.depth_mm, frame.K, max(10.0, 0.05 * stubs[g.obj_id].diameter))
                g_insts.append(Instance(str(g.obj_id), 1.0, m, tuple(int(v) for v in _bbox(m)), PoseEstimate(g.cam_from_model, fit, 0.0, 0.0, 0)))
        gt_img = draw_overlay(frame, FrameResult(tuple(g_insts), zero_t), list(stubs.values()))
        title = f"{kind}: scene {im.scene_id} im {im.im_id}  recall {im.recall:.2f}  left: estimate, right: GT"
        out.append((title, np.concatenate([est_img, gt_img], axis=1)))
    return out


def _write_outputs(result: EvalResult, out_dir: Path, ctx: _Context, ests_by_image: dict, renderer) -> dict[str, str]:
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

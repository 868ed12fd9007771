"""Running one method on one frame: ``run_dor`` (the ZeroPose pipeline, optionally on
given masks) and ``run_baseline`` (FPFH + RANSAC + ICP of the whole CAD cloud against the
scene cloud minus its dominant plane), both returning the written estimates (``WrittenEstimate``) and
seconds per stage; plus the small geometry helpers they share with the gallery (surface
sampling, plane removal, visible mask of a rendered model, mask bbox and RLE)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from zeropose.bop.eval_types import EvalConfig
from zeropose.registration.config import RegistrationConfig


@dataclass(frozen=True)
class WrittenEstimate:
    """One written estimate (internal): what the CSV, COCO file and gallery need."""

    obj_id: int
    score: float
    cam_from_model: np.ndarray | None
    mask_rle: dict | None
    bbox: tuple[float, float, float, float]
    template_index: int
    fit: float = 0.0  # DOR: depth fit of the pose; baseline: ICP fitness


def surface_cloud(mesh, n: int, seed: int) -> np.ndarray:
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


def visible_mask(renderer, model, T: np.ndarray, K: np.ndarray, depth_mm: np.ndarray, delta_mm: float = 15.0) -> np.ndarray:
    """(H, W) bool: where the model at ``T`` is rendered and not behind the scene depth."""
    H, W = depth_mm.shape
    d = renderer.render(model, T, K, (W, H)).depth
    return (d > 0) & ((depth_mm == 0) | (d <= depth_mm + delta_mm))


def mask_bbox(mask: np.ndarray) -> tuple[float, float, float, float]:
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return (0.0, 0.0, 0.0, 0.0)
    return (float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1))


def run_baseline(frame, objs: dict[int, int], models: dict, info: dict, renderer, cfg: EvalConfig):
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
        m = visible_mask(renderer, models[obj], T, frame.K, frame.depth_mm)
        ests.append(WrittenEstimate(obj, float(fit), T, _rle(m), mask_bbox(m), -1, float(fit)))
    total = time.perf_counter() - t0
    return ests, {"discovery": t_prep, "orientation": 0.0, "registration": t_reg, "total": total}, failures


def _rle(mask: np.ndarray) -> dict:
    from zeropose.bop.rle import mask_to_rle

    return mask_to_rle(mask)


def run_dor(estimator, frame, sets: dict, objs: dict[int, int], gt_masks: list | None):
    prompted = [sets[o] for o in sorted(objs)]
    masks = None if gt_masks is None else [(str(o), m) for o, m in gt_masks]
    res = estimator.estimate(frame, prompted, masks=masks)
    ests = []
    for inst in res.instances:
        T = inst.pose.cam_from_model if inst.pose is not None else None
        ti = inst.pose.template_index if inst.pose is not None else -1
        fit = inst.pose.depth_fit if inst.pose is not None else 0.0
        ests.append(WrittenEstimate(int(inst.object_id), float(inst.score), T, inst.rle(), tuple(float(v) for v in inst.bbox), int(ti), float(fit)))
    t = res.timings
    return ests, {"discovery": t.discovery, "orientation": t.orientation, "registration": t.registration, "total": t.total}

"""ZeroPose registration: scene points + k viewpoint-filtered candidates -> ``cam_from_model``.

Steps (all lengths scaled by ``1 / r_O`` when ``config.normalize``):

1. mean-shift outlier removal on the scene points (bandwidth 1 = r_O), then removal of
   isolated points (neighbour count far under the median);
2. scene embedding (coarse and fine levels, normals towards the camera, FPFH);
3. per candidate: coarse FPFH matches -> seeded RANSAC + weighted SVD, then fine
   feature-guided matching (ICP-like, shrinking radius) from that pose and from the optional
   orientation prior; each hypothesis is scored by the one-sided Chamfer distance from the
   scene to the posed candidate cloud, the candidate keeps its best;
4. the candidate with the smallest Chamfer distance wins; optional ICP refinement
   (point-to-plane by default) of the scene against its fine cloud (or the union of all).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from zeropose.geometry.checks import check_finite, check_shape
from zeropose.geometry.transforms import invert_transform
from zeropose.registration.chamfer import nearest_distances
from zeropose.registration.config import RegistrationConfig
from zeropose.registration.density import density_inliers
from zeropose.registration.distance_field import DistanceField
from zeropose.registration.embedding import GeometricEmbedding, embed_scaled, embedding_scale
from zeropose.registration.errors import RegistrationError
from zeropose.registration.icp import icp
from zeropose.registration.meanshift import meanshift_inliers
from zeropose.registration.pointcloud import subsample_indices
from zeropose.registration.ransac import match_features, ransac_rigid


@dataclass(frozen=True, eq=False)
class RegistrationResult:
    """Outcome of :func:`register`.

    ``cam_from_model`` (4, 4) float64, t in mm. ``best_index`` indexes the candidates.
    ``chamfer_mm``: mean distance from the (inlier, fine-level) scene points to the posed best
    candidate after refinement; ``per_candidate_chamfer_mm`` the same per candidate before
    refinement (inf when a candidate gave no hypothesis). ``inlier_mask`` (N,) bool over the
    input scene points (kept by mean shift and the density filter). ``fitness``: fraction of those fine scene points within the
    ICP cut of the posed candidate. ``hypothesis``: "ransac" or "prior", where the winner came from.
    """

    cam_from_model: np.ndarray
    best_index: int
    chamfer_mm: float
    per_candidate_chamfer_mm: tuple[float, ...]
    inlier_mask: np.ndarray
    num_inliers: int
    num_scene_points: int
    fitness: float
    hypothesis: str


def _check_candidates(candidates: Sequence[GeometricEmbedding], scale: float, config: RegistrationConfig) -> None:
    if len(candidates) == 0:
        raise ValueError("register needs at least one candidate, got 0")
    for i, c in enumerate(candidates):
        if not isinstance(c, GeometricEmbedding):
            raise ValueError(f"candidate {i} must be a GeometricEmbedding, got {type(c).__name__}")
        if not np.isclose(c.scale, scale, rtol=1e-5):
            raise ValueError(f"candidate {i} was embedded with scale {c.scale}, the scene uses {scale} "
                             "(different radius or normalize setting)")
        if not (np.isclose(c.coarse_voxel, config.coarse_voxel, rtol=1e-5)
                and np.isclose(c.fine_voxel, config.fine_voxel, rtol=1e-5)):
            raise ValueError(f"candidate {i} voxels ({c.coarse_voxel}, {c.fine_voxel}) differ from the "
                             f"config ({config.coarse_voxel}, {config.fine_voxel})")


def _check_priors(priors, k: int, scale: float) -> list[np.ndarray | None]:
    if priors is None:
        return [None] * k
    if len(priors) != k:
        raise ValueError(f"initial_cam_from_model needs one entry per candidate ({k}), got {len(priors)}")
    out: list[np.ndarray | None] = []
    for i, p in enumerate(priors):
        if p is None:
            out.append(None)
            continue
        T = check_shape(f"initial_cam_from_model[{i}]", p, (4, 4)).astype(np.float64).copy()
        check_finite(f"initial_cam_from_model[{i}]", T)
        T[:3, 3] *= scale
        out.append(T)
    return out


def _overlap_scorer(field: DistanceField, model_pts: np.ndarray, thr: float):
    """RANSAC scorer: overlap of posed model points (P, 3) with the scene's distance field."""
    pts = model_pts.astype(np.float64)

    def score(R: np.ndarray, t: np.ndarray) -> np.ndarray:
        moved = np.einsum("bij,pj->bpi", R, pts) + t[:, None, :]
        d = field.query(moved)
        return np.where(np.isfinite(d), np.clip(1.0 - (d / thr) ** 2, 0.0, None), 0.0).sum(axis=1)

    return score


def _rank_by_overlap(scene_from_model: np.ndarray, scene_pts: np.ndarray, model_pts: np.ndarray, thr: float) -> np.ndarray:
    """Order (H,) of hypotheses (H, 4, 4) by decreasing overlap of the scene with the posed model.

    Overlap: ``sum max(0, 1 - d^2 / thr^2)`` over scene points (S, 3), d the distance to the
    nearest model point (M, 3). Stable: ties keep the input order.
    """
    inv = np.stack([invert_transform(T) for T in scene_from_model])  # model_from_scene
    moved = np.einsum("hij,sj->hsi", inv[:, :3, :3], scene_pts.astype(np.float64)) + inv[:, None, :3, 3]
    d, _ = cKDTree(model_pts.astype(np.float64)).query(moved.reshape(-1, 3), k=1, distance_upper_bound=thr)
    d = d.reshape(len(inv), len(scene_pts))
    score = np.where(np.isfinite(d), 1.0 - (d / thr) ** 2, 0.0).sum(axis=1)
    return np.argsort(-score, kind="stable")


def register(
    scene_points_cam_mm: np.ndarray,
    candidates: Sequence[GeometricEmbedding],
    radius: float,
    config: RegistrationConfig | None = None,
    *,
    initial_cam_from_model: Sequence[np.ndarray | None] | None = None,
) -> RegistrationResult:
    """Register scene points to the best of k viewpoint-filtered candidate clouds.

    ``scene_points_cam_mm`` (N, 3) float32: the instance's masked depth lifted to the camera
    frame, mm. ``candidates``: k embeddings from :func:`compute_geometric_embedding` with the
    same ``radius`` (r_O, mm) and config. ``initial_cam_from_model``: optional k entries, each
    None or a (4, 4) float guess (t in mm), tried as an extra hypothesis for that candidate.
    Raises :class:`RegistrationError` when fewer than ``config.min_scene_points`` points (in
    total, or after outlier removal) remain or no candidate yields a hypothesis; ``ValueError``
    on bad shapes or mismatched candidates.
    """
    config = config or RegistrationConfig()
    pts = check_shape("scene_points_cam_mm", scene_points_cam_mm, (None, 3))
    check_finite("scene_points_cam_mm", pts)
    n = len(pts)
    if n < config.min_scene_points:
        raise RegistrationError(f"too few scene points: {n} < {config.min_scene_points}")
    scale = embedding_scale(radius, config)
    _check_candidates(candidates, scale, config)
    priors = _check_priors(initial_cam_from_model, len(candidates), scale)

    S = pts.astype(np.float64) * scale
    if config.meanshift:
        mask = meanshift_inliers(S, config.meanshift_bandwidth,
                                 keep_radius=config.meanshift_keep_factor * config.meanshift_bandwidth,
                                 seed=config.seed)
    else:
        mask = np.ones(n, dtype=bool)
    if config.density_filter and mask.sum() > 0:
        sub = np.flatnonzero(mask)
        keep = density_inliers(S[sub], config.density_radius_factor * config.fine_voxel,
                               config.density_min_fraction)
        mask = mask.copy()
        mask[sub[~keep]] = False
    num_inliers = int(mask.sum())
    if num_inliers < config.min_scene_points:
        raise RegistrationError(f"too few scene points after outlier removal: {num_inliers} < {config.min_scene_points}")
    S_in = S[mask]
    S_in = S_in[subsample_indices(len(S_in), config.max_scene_points, config.seed)]
    scene = embed_scaled(S_in, scale, config, viewpoint=np.zeros(3))
    if scene.num_coarse < 3 or scene.num_fine < 3:
        raise RegistrationError(f"scene too small after voxelisation: {scene.num_coarse} coarse, {scene.num_fine} fine points")

    thr = config.ransac_distance_factor * config.coarse_voxel
    r0 = config.fine_radius_factor * config.coarse_voxel
    rmin = config.fine_min_radius_factor * config.fine_voxel
    fine_cuts = [max(r0 * 0.5**i, rmin) for i in range(config.fine_iterations)]
    scene_fine = scene.fine_points.astype(np.float64)
    hyp_idx = subsample_indices(len(scene_fine), config.max_hypothesis_points, config.seed + 7)
    hyp_pts, hyp_feat = scene_fine[hyp_idx], scene.fine_fpfh[hyp_idx]

    field = None
    if config.ransac_score == "overlap":
        field = DistanceField(scene_fine, cell=0.5 * thr, margin=thr)
    per_cand = [float("inf")] * len(candidates)
    best_T: list[np.ndarray | None] = [None] * len(candidates)
    best_src = [""] * len(candidates)
    trees: list[cKDTree | None] = [None] * len(candidates)
    for i, c in enumerate(candidates):
        if c.num_coarse < 3 or c.num_fine < 3:
            continue
        hyps: list[tuple[str, np.ndarray]] = []
        pairs = match_features(c.coarse_fpfh, scene.coarse_fpfh)
        probe = c.coarse_points[subsample_indices(c.num_coarse, config.ransac_probe_points, config.seed + i)]
        rr = ransac_rigid(
            c.coarse_points[pairs[:, 0]], scene.coarse_points[pairs[:, 1]], thr,
            max_iterations=config.ransac_iterations, confidence=config.ransac_confidence,
            edge_ratio=config.ransac_edge_ratio, batch=config.ransac_batch, seed=config.seed + i,
            num_alternatives=config.ransac_alternatives,
            scorer=_overlap_scorer(field, probe, thr) if field is not None else None,
        )
        if rr is not None:
            pool = np.concatenate([rr.dst_from_src[None], rr.alternatives])
            order = _rank_by_overlap(pool, scene.coarse_points, c.coarse_points, thr)
            hyps.extend(("ransac", pool[j]) for j in order[: config.hypotheses_per_candidate])
        if priors[i] is not None:
            hyps.append(("prior", priors[i]))
        if not hyps:
            continue
        tree = cKDTree(c.fine_points.astype(np.float64))
        trees[i] = tree
        for name, cam_from_model in hyps:
            res = icp(hyp_pts, c.fine_points, invert_transform(cam_from_model), fine_cuts,
                      target_tree=tree, source_features=hyp_feat, target_features=c.fine_fpfh,
                      feature_sigma=config.fine_feature_sigma, k=config.fine_neighbours)
            T_ms = res.target_from_source
            ch = float(nearest_distances(hyp_pts @ T_ms[:3, :3].T + T_ms[:3, 3], tree).mean())
            if ch < per_cand[i]:
                per_cand[i], best_T[i], best_src[i] = ch, T_ms, name
    best = int(np.argmin(per_cand))
    if not np.isfinite(per_cand[best]):
        raise RegistrationError("no candidate produced a pose hypothesis")
    model_from_scene = best_T[best]
    tree = trees[best]
    fit_cut = config.icp_distance_factor * config.fine_voxel
    if config.icp:
        if config.icp_target == "union":
            usable = [c for c in candidates if c.num_fine >= 3]
            tgt = np.concatenate([c.fine_points for c in usable]).astype(np.float64)
            nrm = np.concatenate([c.fine_normals for c in usable]).astype(np.float64)
            icp_tree = cKDTree(tgt)
        else:
            tgt = candidates[best].fine_points.astype(np.float64)
            nrm = candidates[best].fine_normals.astype(np.float64)
            icp_tree = tree
        res = icp(scene_fine, tgt, model_from_scene, [fit_cut] * config.icp_max_iterations,
                  target_normals=nrm if config.icp_method == "point_to_plane" else None,
                  target_tree=icp_tree, tolerance=config.icp_tolerance)
        model_from_scene = res.target_from_source
    d = nearest_distances(scene_fine @ model_from_scene[:3, :3].T + model_from_scene[:3, 3], tree)
    cam_from_model = invert_transform(model_from_scene)
    cam_from_model[:3, 3] /= scale
    return RegistrationResult(
        cam_from_model=cam_from_model,
        best_index=best,
        chamfer_mm=float(d.mean()) / scale,
        per_candidate_chamfer_mm=tuple(float(v) / scale for v in per_cand),
        inlier_mask=mask,
        num_inliers=num_inliers,
        num_scene_points=n,
        fitness=float((d <= fit_cut).mean()),
        hypothesis=best_src[best],
    )

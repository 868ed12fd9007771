"""ZeroPose registration: scene points + k viewpoint-filtered candidates -> ``cam_from_model``.

Steps (all lengths scaled by ``1 / r_O`` when ``config.normalize``):

1. mean-shift outlier removal on the scene points (bandwidth 1 = r_O), then removal of
   isolated points (neighbour count far under the median);
2. scene embedding (coarse and fine levels, normals towards the camera, FPFH) -- steps 1-2 are
   :func:`prepare_scene`, whose result serves several candidate batches;
3. per candidate: coarse FPFH matches -> seeded RANSAC over pairwise-compatible triplets,
   samples ranked by geometric overlap with the scene, best distinct ones refitted by weighted
   SVD; then fine feature-guided matching (weighted SVD, shrinking radius) from each of them
   and from the optional orientation prior (of all candidates' hypotheses, only the
   ``refine_budget`` that overlap the scene best); each refined hypothesis is scored by the
   one-sided Chamfer distance from the scene to the posed candidate cloud, the candidate
   keeps its best;
4. the candidate with the smallest Chamfer distance wins; optional ICP refinement
   (point-to-plane by default) of the scene against the union of the candidates' fine clouds
   (all lie in the model frame) or the winner's alone.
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
from zeropose.registration.hypotheses import overlap_scorer, rank_by_overlap
from zeropose.registration.icp import icp
from zeropose.registration.meanshift import meanshift_inliers
from zeropose.registration.neighbours import NeighbourGrid
from zeropose.registration.pointcloud import subsample_indices
from zeropose.registration.ransac import match_features, ransac_rigid


@dataclass(frozen=True, eq=False)
class RegistrationResult:
    """Outcome of :func:`register`.

    ``cam_from_model`` (4, 4) float64, t in mm. ``best_index`` indexes the candidates.
    ``chamfer_mm``: mean distance from the (inlier, fine-level) scene points to the posed best
    candidate after refinement; ``per_candidate_chamfer_mm`` the same per candidate (on a
    subsample) before refinement, inf when a candidate gave no hypothesis. ``inlier_mask`` (N,)
    bool over the input scene points (kept by mean shift and the density filter).
    ``fitness``: fraction of the fine scene points within the ICP cut of the posed best
    candidate. ``hypothesis``: where the winner came from: "ransac", "prior" or
    "prior_centred" (the prior's rotation with centroids aligned).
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
    """Priors as scaled ``cam_from_model`` (4, 4) float64, or None, one per candidate."""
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


def _scene_inliers(S: np.ndarray, config: RegistrationConfig) -> np.ndarray:
    """Mask (N,) bool of scene points (N, 3), scaled units, kept by mean shift and density."""
    mask = np.ones(len(S), dtype=bool)
    if config.meanshift:
        bw = config.meanshift_bandwidth
        mask = meanshift_inliers(S, bw, keep_radius=config.meanshift_keep_factor * bw, seed=config.seed)
    if config.density_filter and mask.any():
        sub = np.flatnonzero(mask)
        keep = density_inliers(S[sub], config.density_radius_factor * config.fine_voxel, config.density_min_fraction)
        mask[sub[~keep]] = False
    return mask


def _ransac_hypotheses(c: GeometricEmbedding, scene: GeometricEmbedding, field: DistanceField | None,
                       thr: float, i: int, config: RegistrationConfig) -> list[np.ndarray]:
    """Up to ``hypotheses_per_candidate`` scene_from_model (4, 4) from coarse FPFH + RANSAC."""
    if config.ransac_iterations == 0:
        return []
    pairs = match_features(c.coarse_fpfh, scene.coarse_fpfh, k=config.feature_matches)
    scorer = None
    if field is not None:
        probe = c.coarse_points[subsample_indices(c.num_coarse, config.ransac_probe_points, config.seed + i)]
        scorer = overlap_scorer(field, probe, thr)
    rr = ransac_rigid(
        c.coarse_points[pairs[:, 0]], scene.coarse_points[pairs[:, 1]], thr,
        max_iterations=config.ransac_iterations, confidence=config.ransac_confidence,
        edge_ratio=config.ransac_edge_ratio, batch=config.ransac_batch, seed=config.seed + i,
        num_alternatives=config.ransac_alternatives, scorer=scorer,
    )
    if rr is None:
        return []
    pool = np.concatenate([rr.dst_from_src[None], rr.alternatives])
    order = rank_by_overlap(pool, scene.coarse_points, c.coarse_points, thr)
    return [pool[j] for j in order[: config.hypotheses_per_candidate]]


def _centred(prior: np.ndarray, c: GeometricEmbedding, scene_centroid: np.ndarray) -> np.ndarray:
    """The prior's rotation with t putting the posed candidate's centroid on the scene's."""
    T = prior.copy()
    T[:3, 3] = scene_centroid - T[:3, :3] @ c.fine_points.astype(np.float64).mean(axis=0)
    return T


def _scene_overlap(scene_pts: np.ndarray, scene_from_model: np.ndarray, grid: NeighbourGrid, thr: float) -> float:
    """Mean over scene points (S, 3) of ``max(0, 1 - d^2 / thr^2)``, d the distance to the
    candidate cloud (``grid``, model frame) posed by ``scene_from_model`` (4, 4)."""
    inv = invert_transform(scene_from_model)
    d, _ = grid.query(scene_pts @ inv[:3, :3].T + inv[:3, 3], 1, thr)
    d = d[:, 0]
    return float(np.where(np.isfinite(d), 1.0 - (d / thr) ** 2, 0.0).mean())


@dataclass(frozen=True, eq=False)
class PreparedScene:
    """An instance's scene points made ready for :func:`register` against one object (radius):
    outliers removed, scaled, embedded. Prepare once, register against several candidate
    batches (:func:`prepare_scene`).

    ``inlier_mask`` (N,) bool over the input points; ``scale`` = 1 / r_O (or 1);
    ``embedding`` the scaled scene embedding; ``radius`` r_O in mm.
    """

    inlier_mask: np.ndarray
    num_points: int
    scale: float
    radius: float
    embedding: GeometricEmbedding
    config: RegistrationConfig


def prepare_scene(scene_points_cam_mm: np.ndarray, radius: float, config: RegistrationConfig | None = None) -> PreparedScene:
    """Outlier removal and embedding of an instance's points (N, 3) float mm for object radius r_O (mm).

    Raises :class:`RegistrationError` when fewer than ``config.min_scene_points`` points (in
    total, or after outlier removal) remain or the voxelised scene is too small.
    """
    config = config or RegistrationConfig()
    pts = check_shape("scene_points_cam_mm", scene_points_cam_mm, (None, 3))
    check_finite("scene_points_cam_mm", pts)
    n = len(pts)
    if n < config.min_scene_points:
        raise RegistrationError(f"too few scene points: {n} < {config.min_scene_points}")
    scale = embedding_scale(radius, config)
    S = pts.astype(np.float64) * scale
    mask = _scene_inliers(S, config)
    num_inliers = int(mask.sum())
    if num_inliers < config.min_scene_points:
        raise RegistrationError(
            f"too few scene points after outlier removal: {num_inliers} < {config.min_scene_points}")
    S_in = S[mask]
    S_in = S_in[subsample_indices(len(S_in), config.max_scene_points, config.seed)]
    scene = embed_scaled(S_in, scale, config, viewpoint=np.zeros(3))
    if scene.num_coarse < 3 or scene.num_fine < 3:
        raise RegistrationError(
            f"scene too small after voxelisation: {scene.num_coarse} coarse, {scene.num_fine} fine points")
    return PreparedScene(mask, n, scale, float(radius), scene, config)


def register(
    scene_points_cam_mm: np.ndarray | PreparedScene,
    candidates: Sequence[GeometricEmbedding],
    radius: float,
    config: RegistrationConfig | None = None,
    *,
    initial_cam_from_model: Sequence[np.ndarray | None] | None = None,
) -> RegistrationResult:
    """Register scene points to the best of k viewpoint-filtered candidate clouds.

    ``scene_points_cam_mm`` (N, 3) float32: the instance's masked depth lifted to the camera
    frame, mm; or a :class:`PreparedScene` of them (made with the same radius and config).
    ``candidates``: k embeddings from :func:`compute_geometric_embedding` with the
    same ``radius`` (r_O, mm) and config. ``initial_cam_from_model``: optional k entries, each
    None or a (4, 4) float guess (t in mm), e.g. the template's rotation with a translation from
    the scene centroid; it is tried as given and with centroids aligned, as extra hypotheses
    for that candidate. Deterministic for a given ``config.seed``. Raises
    :class:`RegistrationError` when fewer than ``config.min_scene_points`` points (in total, or
    after outlier removal) remain or no candidate yields a hypothesis; ``ValueError`` on bad
    shapes or candidates embedded with another radius or config.
    """
    config = config or RegistrationConfig()
    _check_candidates(candidates, embedding_scale(radius, config), config)
    if isinstance(scene_points_cam_mm, PreparedScene):
        prepared = scene_points_cam_mm
        if prepared.config != config or not np.isclose(prepared.radius, radius, rtol=1e-6):
            raise ValueError("the PreparedScene was made with another radius or config than this register call")
    else:
        prepared = prepare_scene(scene_points_cam_mm, radius, config)
    scale, mask, scene = prepared.scale, prepared.inlier_mask, prepared.embedding
    num_inliers, n = int(mask.sum()), prepared.num_points
    priors = _check_priors(initial_cam_from_model, len(candidates), scale)

    thr = config.ransac_distance_factor * config.coarse_voxel
    r0 = config.fine_radius_factor * config.coarse_voxel
    rmin = config.fine_min_radius_factor * config.fine_voxel
    fine_cuts = [max(r0 * 0.5**i, rmin) for i in range(config.fine_iterations)]
    scene_fine = scene.fine_points.astype(np.float64)
    hyp_idx = subsample_indices(len(scene_fine), config.max_hypothesis_points, config.seed + 7)
    hyp_pts, hyp_feat = scene_fine[hyp_idx], scene.fine_fpfh[hyp_idx]
    field = DistanceField(scene_fine, cell=0.5 * thr, margin=thr) if config.ransac_score == "overlap" else None

    k = len(candidates)
    per_cand = [float("inf")] * k
    best_T: list[np.ndarray | None] = [None] * k
    best_src = [""] * k
    trees: list[cKDTree | None] = [None] * k  # Chamfer (unbounded nearest distances)
    grids: list[NeighbourGrid | None] = [None] * k  # fine matching (cut-bounded)
    pending: list[tuple[int, str, np.ndarray]] = []  # (candidate, source, scene_from_model)
    for i, c in enumerate(candidates):
        if c.num_coarse < 3 or c.num_fine < 3:
            continue
        hyps = [("ransac", T) for T in _ransac_hypotheses(c, scene, field, thr, i, config)]
        if priors[i] is not None:
            hyps += [("prior", priors[i]), ("prior_centred", _centred(priors[i], c, scene_fine.mean(axis=0)))]
        if hyps:
            trees[i] = cKDTree(c.fine_points.astype(np.float64))
            grids[i] = NeighbourGrid(c.fine_points, min(fine_cuts, default=thr))
            pending += [(i, name, T) for name, T in hyps]
    if config.refine_budget and len(pending) > config.refine_budget:
        overlap = [_scene_overlap(hyp_pts, T, grids[i], thr) for i, _, T in pending]
        order = np.argsort(-np.asarray(overlap), kind="stable")[: config.refine_budget]
        pending = [pending[j] for j in sorted(order)]
    for i, name, scene_from_model in pending:
        c, tree = candidates[i], trees[i]
        res = icp(hyp_pts, c.fine_points, invert_transform(scene_from_model), fine_cuts,
                  target_grid=grids[i], source_features=hyp_feat, target_features=c.fine_fpfh,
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
    if config.icp and config.icp_max_iterations > 0:
        if config.icp_target == "union":
            usable = [c for c in candidates if c.num_fine >= 3]
            tgt = np.concatenate([c.fine_points for c in usable]).astype(np.float64)
            nrm = np.concatenate([c.fine_normals for c in usable]).astype(np.float64)
        else:
            tgt = candidates[best].fine_points.astype(np.float64)
            nrm = candidates[best].fine_normals.astype(np.float64)
        # icp builds the target's grid itself (cell: the cut), for either target
        res = icp(scene_fine, tgt, model_from_scene, [fit_cut] * config.icp_max_iterations,
                  target_normals=nrm if config.icp_method == "point_to_plane" else None,
                  tolerance=config.icp_tolerance)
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

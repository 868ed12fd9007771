"""Classic global registration baseline: FPFH + RANSAC + ICP of the whole CAD cloud to the scene.

No discovery, no viewpoint filtering, no normalisation: open3d's standard pipeline
(``registration_ransac_based_on_feature_matching`` then point-to-plane ICP), used by the
benchmarks as the reference to beat. open3d's RANSAC is multithreaded, so results can vary
slightly between runs even with ``o3d.utility.random.seed`` set from ``config.seed``.
"""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_finite, check_shape
from zeropose.registration._open3d import require_open3d
from zeropose.registration.config import RegistrationConfig
from zeropose.registration.errors import RegistrationError


def _prepare(o3d, points: np.ndarray, voxel: float, config: RegistrationConfig):
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64))
    down = pcd.voxel_down_sample(voxel)
    down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(
        radius=config.normal_radius_factor * voxel, max_nn=config.normal_max_nn))
    feat = o3d.pipelines.registration.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(
        radius=config.fpfh_radius_factor * voxel, max_nn=config.fpfh_max_nn))
    return down, feat


def global_registration_baseline(
    scene_points_cam_mm: np.ndarray,
    model_points_mm: np.ndarray,
    voxel_mm: float,
    config: RegistrationConfig | None = None,
) -> tuple[np.ndarray, float]:
    """``(cam_from_model (4, 4) float64, fitness)`` aligning a full model cloud to a scene.

    ``scene_points_cam_mm`` (N, 3) float: camera-frame scene points, mm (whole scene or a crop).
    ``model_points_mm`` (M, 3) float: points sampled on the whole CAD surface, model frame, mm.
    ``voxel_mm``: downsampling voxel; normal and FPFH radii, the RANSAC inlier distance
    (``ransac_distance_factor * voxel``) and the ICP cut (``icp_distance_factor * voxel / 2``,
    at most ``icp_max_iterations`` iterations) follow from it and ``config``. ``fitness`` is
    open3d's ICP fitness (fraction of model points with a scene point within the ICP cut).
    Raises :class:`RegistrationError` when a cloud has fewer than ``config.min_scene_points``
    points.
    """
    config = config or RegistrationConfig()
    scene = check_shape("scene_points_cam_mm", scene_points_cam_mm, (None, 3))
    model = check_shape("model_points_mm", model_points_mm, (None, 3))
    check_finite("scene_points_cam_mm", scene)
    check_finite("model_points_mm", model)
    if not (np.isfinite(voxel_mm) and voxel_mm > 0):
        raise ValueError(f"voxel_mm must be finite and > 0, got {voxel_mm}")
    for name, arr in (("scene", scene), ("model", model)):
        if len(arr) < config.min_scene_points:
            raise RegistrationError(f"too few {name} points: {len(arr)} < {config.min_scene_points}")
    o3d = require_open3d()
    reg = o3d.pipelines.registration
    o3d.utility.random.seed(int(config.seed))
    src, src_f = _prepare(o3d, model, voxel_mm, config)
    tgt, tgt_f = _prepare(o3d, scene, voxel_mm, config)
    dist = config.ransac_distance_factor * voxel_mm
    ransac = reg.registration_ransac_based_on_feature_matching(
        src, tgt, src_f, tgt_f, False, dist,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(config.ransac_edge_ratio),
         reg.CorrespondenceCheckerBasedOnDistance(dist)],
        reg.RANSACConvergenceCriteria(max(config.ransac_iterations * 50, 1000), config.ransac_confidence),
    )
    T = np.asarray(ransac.transformation, dtype=np.float64)
    fitness = float(ransac.fitness)
    if config.icp:
        icp = reg.registration_icp(
            src, tgt, 0.5 * config.icp_distance_factor * voxel_mm, T,
            reg.TransformationEstimationPointToPlane(),
            reg.ICPConvergenceCriteria(max_iteration=config.icp_max_iterations),
        )
        T = np.asarray(icp.transformation, dtype=np.float64)
        fitness = float(icp.fitness)
    return T.copy(), fitness

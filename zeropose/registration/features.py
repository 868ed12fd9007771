"""FPFH features (33-d) through open3d, imported lazily."""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.registration._open3d import require_open3d

FPFH_DIM = 33


def compute_fpfh(points: np.ndarray, normals: np.ndarray, radius: float, max_nn: int) -> np.ndarray:
    """FPFH descriptors (N, 33) float32 of ``points`` (N, 3) with oriented ``normals`` (N, 3).

    Each descriptor is L2-normalised (zero stays zero) so that distances compare across levels
    and point densities.
    """
    pts = check_shape("points", points, (None, 3))
    nrm = check_shape("normals", normals, (len(pts), 3))
    if len(pts) == 0:
        return np.zeros((0, FPFH_DIM), dtype=np.float32)
    o3d = require_open3d()
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.ascontiguousarray(pts, dtype=np.float64))
    pcd.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(nrm, dtype=np.float64))
    feat = o3d.pipelines.registration.compute_fpfh_feature(
        pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=float(radius), max_nn=int(max_nn))
    )
    f = np.asarray(feat.data, dtype=np.float64).T  # (N, 33)
    norm = np.linalg.norm(f, axis=1, keepdims=True)
    f = np.divide(f, norm, out=np.zeros_like(f), where=norm > 0)
    return f.astype(np.float32)

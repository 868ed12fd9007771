"""Registration stage: geometric embeddings, mean shift, FPFH + RANSAC + weighted SVD, Chamfer
hypothesis selection, ICP, and the classic global-registration baseline.

open3d (FPFH, baseline) is imported only when first needed. The hot loops are numba kernels
(``_kernels``), compiled on first use and cached on disk; ``warm_kernels()`` does that up front.
"""

from zeropose.registration._kernels import warm as warm_kernels
from zeropose.registration.baseline import global_registration_baseline
from zeropose.registration.chamfer import chamfer_distance
from zeropose.registration.config import RegistrationConfig
from zeropose.registration.embedding import GeometricEmbedding, compute_geometric_embedding
from zeropose.registration.errors import RegistrationError
from zeropose.registration.meanshift import meanshift_inliers
from zeropose.registration.register import PreparedScene, RegistrationResult, prepare_scene, register
from zeropose.registration.rigid import estimate_rigid_weighted

__all__ = [
    "GeometricEmbedding",
    "RegistrationConfig",
    "RegistrationError",
    "PreparedScene",
    "RegistrationResult",
    "chamfer_distance",
    "compute_geometric_embedding",
    "estimate_rigid_weighted",
    "global_registration_baseline",
    "meanshift_inliers",
    "prepare_scene",
    "register",
    "warm_kernels",
]

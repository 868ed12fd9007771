"""Geometric embeddings: a cloud at a coarse and a fine voxel level, with normals and FPFH.

Model candidates (viewpoint-filtered CAD clouds, computed at onboarding) and scene clouds use
the same function, so their features compare. Points are scaled by ``1 / r_O`` (when
``config.normalize``), never recentred: model clouds stay in the model frame, scene clouds in
the camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_finite, check_shape
from zeropose.registration.config import RegistrationConfig
from zeropose.registration.features import FPFH_DIM, compute_fpfh
from zeropose.registration.pointcloud import (
    estimate_normals,
    orient_normals_outward,
    orient_normals_towards,
    subsample_indices,
    voxel_downsample,
)

ARRAY_KEYS = (
    "coarse_points",
    "coarse_normals",
    "coarse_fpfh",
    "fine_points",
    "fine_normals",
    "fine_fpfh",
    "meta",
)
"""Keys of :meth:`GeometricEmbedding.to_arrays`; ``meta`` is (3,) [scale, coarse_voxel, fine_voxel]."""


def _f32(x: float) -> float:
    return float(np.float32(x))


def _frozen(a: np.ndarray, dtype=np.float32) -> np.ndarray:
    a = np.array(a, dtype=dtype, copy=True, order="C")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class GeometricEmbedding:
    """One cloud at two levels; all arrays float32, points in scaled units.

    ``coarse_points`` / ``coarse_normals`` (Nc, 3), ``coarse_fpfh`` (Nc, 33); ``fine_*`` the
    same with Nf rows. ``scale`` is the factor applied to mm (``1 / r_O``, or 1 when not
    normalised); ``coarse_voxel`` / ``fine_voxel`` the voxel sizes in scaled units. Scene and
    candidates must agree on all three (checked by :func:`register`).
    """

    coarse_points: np.ndarray
    coarse_normals: np.ndarray
    coarse_fpfh: np.ndarray
    fine_points: np.ndarray
    fine_normals: np.ndarray
    fine_fpfh: np.ndarray
    scale: float
    coarse_voxel: float
    fine_voxel: float

    def __post_init__(self) -> None:
        for level in ("coarse", "fine"):
            p = check_shape(f"{level}_points", getattr(self, f"{level}_points"), (None, 3))
            check_shape(f"{level}_normals", getattr(self, f"{level}_normals"), (len(p), 3))
            check_shape(f"{level}_fpfh", getattr(self, f"{level}_fpfh"), (len(p), FPFH_DIM))
            for kind in ("points", "normals", "fpfh"):
                name = f"{level}_{kind}"
                object.__setattr__(self, name, _frozen(getattr(self, name)))
        for name in ("scale", "coarse_voxel", "fine_voxel"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
            object.__setattr__(self, name, _f32(v))

    @property
    def num_coarse(self) -> int:
        return len(self.coarse_points)

    @property
    def num_fine(self) -> int:
        return len(self.fine_points)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Flat float32 arrays under :data:`ARRAY_KEYS` (for an npz store)."""
        out = {k: np.array(getattr(self, k), dtype=np.float32) for k in ARRAY_KEYS[:-1]}
        out["meta"] = np.array([self.scale, self.coarse_voxel, self.fine_voxel], dtype=np.float32)
        return out

    @classmethod
    def from_arrays(cls, d: dict[str, np.ndarray]) -> "GeometricEmbedding":
        """Inverse of :meth:`to_arrays`; raises ``ValueError`` on missing keys or bad shapes."""
        missing = [k for k in ARRAY_KEYS if k not in d]
        if missing:
            raise ValueError(f"geometric embedding arrays miss keys {missing}, got {sorted(d)}")
        meta = check_shape("meta", np.asarray(d["meta"]), (3,))
        return cls(
            **{k: np.asarray(d[k], dtype=np.float32) for k in ARRAY_KEYS[:-1]},
            scale=float(meta[0]),
            coarse_voxel=float(meta[1]),
            fine_voxel=float(meta[2]),
        )


def embedding_scale(radius: float, config: RegistrationConfig) -> float:
    """The factor applied to mm: ``1 / radius`` when ``config.normalize``, else 1."""
    radius = float(radius)
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be finite and > 0, got {radius}")
    return 1.0 / radius if config.normalize else 1.0


def embed_scaled(
    points: np.ndarray,
    scale: float,
    config: RegistrationConfig,
    viewpoint: np.ndarray | None,
) -> GeometricEmbedding:
    """Embedding of ``points`` (N, 3) float already in scaled units.

    Normals face ``viewpoint`` (3,) (scaled units, same frame) or, when None, point away from
    the cloud's centroid.
    """
    pts = check_shape("points", points, (None, 3)).astype(np.float64)
    levels = {}
    for li, (level, voxel, cap) in enumerate(
        (("coarse", config.coarse_voxel, config.max_coarse_points),
         ("fine", config.fine_voxel, config.max_fine_points))
    ):
        p = voxel_downsample(pts, voxel)
        p = p[subsample_indices(len(p), cap, config.seed + li)]
        n = estimate_normals(p, config.normal_radius_factor * voxel, config.normal_max_nn)
        if viewpoint is None:
            n = orient_normals_outward(p, n) if len(p) else n
        else:
            n = orient_normals_towards(p, n, viewpoint)
        f = compute_fpfh(p, n, config.fpfh_radius_factor * voxel, config.fpfh_max_nn)
        levels[f"{level}_points"] = p
        levels[f"{level}_normals"] = n
        levels[f"{level}_fpfh"] = f
    return GeometricEmbedding(**levels, scale=scale, coarse_voxel=config.coarse_voxel, fine_voxel=config.fine_voxel)


def compute_geometric_embedding(
    points_model_mm: np.ndarray,
    radius: float,
    config: RegistrationConfig | None = None,
    *,
    viewpoint_model_mm: np.ndarray | None = None,
) -> GeometricEmbedding:
    """Geometric embedding of a viewpoint-filtered model cloud.

    ``points_model_mm`` (N, 3) float32, model frame, mm. ``radius`` r_O in mm (used when
    ``config.normalize``). ``viewpoint_model_mm`` (3,) float: the template camera's centre in
    the model frame (``-R.T @ t`` of its ``cam_from_model``); normals are oriented towards it,
    as scene normals are oriented towards the camera. Pass it: without it normals point away
    from the cloud centroid, which disagrees with the scene on concave parts. Deterministic.
    """
    config = config or RegistrationConfig()
    pts = check_shape("points_model_mm", points_model_mm, (None, 3))
    check_finite("points_model_mm", pts)
    scale = embedding_scale(radius, config)
    vp = None
    if viewpoint_model_mm is not None:
        vp = np.asarray(viewpoint_model_mm, dtype=np.float64).reshape(-1)
        check_shape("viewpoint_model_mm", vp, (3,))
        vp = vp * scale
    return embed_scaled(pts.astype(np.float64) * scale, scale, config, vp)

"""Typed configuration of the registration stage.

Lengths are in units of the object radius r_O when ``normalize`` is True (the default: points
are divided by r_O, so one config fits objects of every size), and in mm otherwise.
Factors named ``*_factor`` multiply the voxel size of the level they belong to.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class RegistrationConfig:
    """Parameters of geometric embeddings, mean shift, RANSAC, fine matching and ICP."""

    normalize: bool = True
    # --- geometric embedding (shared by model candidates and the scene) ---
    coarse_voxel: float = 0.12
    fine_voxel: float = 0.04
    normal_radius_factor: float = 2.5  # normals from neighbours within factor * voxel
    normal_max_nn: int = 30
    fpfh_radius_factor: float = 5.0  # FPFH support radius = factor * voxel
    fpfh_max_nn: int = 50
    max_coarse_points: int = 600
    max_fine_points: int = 3000
    max_scene_points: int = 20000  # scene clouds above this are subsampled first
    # --- outlier removal ---
    meanshift: bool = True
    meanshift_bandwidth: float = 1.0
    meanshift_keep_factor: float = 2.0  # keep points within factor * bandwidth of the mode
    density_filter: bool = True  # then drop isolated points (see registration.density)
    density_radius_factor: float = 2.0  # neighbour radius = factor * fine_voxel
    density_min_fraction: float = 0.1  # keep points with >= fraction * median neighbour count
    # --- coarse: FPFH correspondences + RANSAC ---
    feature_matches: int = 1  # each point's k nearest FPFH neighbours (both ways) are matches
    ransac_iterations: int = 512  # 0 disables RANSAC (only the orientation priors are tried)
    ransac_confidence: float = 0.999  # early stop; only with ransac_score="correspondences"
    ransac_distance_factor: float = 1.5  # inlier threshold = factor * coarse_voxel
    ransac_edge_ratio: float = 0.9  # edge-length similarity needed for a minimal sample
    ransac_batch: int = 512  # samples drawn (and scored) per vectorised step
    ransac_score: Literal["overlap", "correspondences"] = "overlap"  # how samples are ranked
    ransac_probe_points: int = 200  # candidate points posed to measure a sample's overlap
    ransac_alternatives: int = 15  # runner-up RANSAC hypotheses re-ranked by geometric overlap
    hypotheses_per_candidate: int = 2  # best-overlap RANSAC hypotheses refined per candidate
    refine_budget: int = 4  # at most this many hypotheses (all candidates together, best scene
    # overlap first) go through fine matching; 0 = all of them
    # --- fine: feature-weighted matching around the coarse pose ---
    fine_iterations: int = 6
    fine_radius_factor: float = 2.0  # first search radius = factor * coarse_voxel, then halved
    fine_min_radius_factor: float = 2.0  # radius never goes under factor * fine_voxel
    fine_neighbours: int = 6  # spatial neighbours among which the best feature match is taken
    fine_feature_sigma: float = 0.5  # feature-distance scale of the fine matching cost
    max_hypothesis_points: int = 500  # fine scene points used to refine and score hypotheses
    # --- refinement ---
    icp: bool = True
    icp_method: Literal["point_to_plane", "point_to_point"] = "point_to_plane"
    icp_target: Literal["best", "union"] = "union"
    icp_max_iterations: int = 30
    icp_distance_factor: float = 2.0  # correspondence cut = factor * fine_voxel
    icp_tolerance: float = 1e-4  # stop once an update moves less than this (rad + scaled length)
    # --- misc ---
    min_scene_points: int = 30
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("coarse_voxel", "fine_voxel", "meanshift_bandwidth", "fpfh_radius_factor",
                     "normal_radius_factor", "ransac_distance_factor", "icp_distance_factor"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.fine_voxel > self.coarse_voxel:
            raise ValueError(f"fine_voxel ({self.fine_voxel}) must be <= coarse_voxel ({self.coarse_voxel})")
        if not 0 < self.ransac_confidence < 1:
            raise ValueError(f"ransac_confidence must be in (0, 1), got {self.ransac_confidence}")
        if self.icp_method not in ("point_to_plane", "point_to_point"):
            raise ValueError(f"icp_method must be point_to_plane or point_to_point, got {self.icp_method!r}")
        if self.ransac_score not in ("overlap", "correspondences"):
            raise ValueError(f"ransac_score must be overlap or correspondences, got {self.ransac_score!r}")
        if self.icp_target not in ("best", "union"):
            raise ValueError(f"icp_target must be best or union, got {self.icp_target!r}")
        for name in ("ransac_iterations", "ransac_alternatives", "fine_iterations", "icp_max_iterations"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("ransac_batch", "hypotheses_per_candidate", "max_coarse_points", "max_fine_points",
                     "max_scene_points", "max_hypothesis_points", "ransac_probe_points", "fine_neighbours",
                     "feature_matches"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.min_scene_points < 3:
            raise ValueError(f"min_scene_points must be >= 3, got {self.min_scene_points}")

"""Pipeline configuration (typed, with defaults)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from zeropose.orientation.scoring import ScoreWeights
from zeropose.registration.config import RegistrationConfig


@dataclass(frozen=True)
class PipelineConfig:
    """Knobs of Discovery -> Orientation -> Registration.

    score_threshold: minimum image-level cosine for a proposal to get an object id.
    nms_iou: mask NMS threshold (the paper: 0.25). suppress_parts: beyond the paper, a proposal
      lying more than this fraction inside a better-scored one is dropped as a part (1 = off).
    pose_nms_frac: two instances of one object whose posed centres are closer than this x
      diameter are one object; the one with the better score x depth fit stays (0 = off). top_k: candidate viewpoints per instance.
    gate_3d / gate_tolerance: reject an id whose diameter (x (1 + tolerance)) cannot hold the
      proposal's lifted points. viewpoint_filtering: register against the top-k templates'
      partial clouds (True, the paper) or the whole model cloud (ablation).
    orientation_prior: also try each candidate template's rotation (translation from the
      scene centroid) as a registration hypothesis. depth_fit_tol_mm: tolerance of the depth
      fit measure (a fraction of the diameter is used when larger: ``depth_fit_tol_frac``).
    min_depth_fit: instances whose pose fits worse are dropped (0 keeps all).
    """

    visual_backend: str = "handcrafted"
    proposal_backend: str = "rgbd"
    score_threshold: float = 0.5
    nms_iou: float = 0.25
    suppress_parts: float = 0.7
    pose_nms_frac: float = 0.3
    top_k: int = 5
    max_instances: int = 50
    max_proposals: int = 400
    gate_3d: bool = True
    gate_tolerance: float = 0.25
    viewpoint_filtering: bool = True
    orientation_prior: bool = True
    weights: ScoreWeights = field(default_factory=ScoreWeights)
    max_scene_points: int = 4000
    depth_fit_tol_mm: float = 10.0
    depth_fit_tol_frac: float = 0.05
    min_depth_fit: float = 0.0
    min_score: float = 0.0
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.nms_iou <= 1:
            raise ValueError(f"nms_iou must be in [0, 1], got {self.nms_iou}")
        if self.top_k < 1:
            raise ValueError(f"top_k must be >= 1, got {self.top_k}")
        if self.max_instances < 1:
            raise ValueError(f"max_instances must be >= 1, got {self.max_instances}")

    def with_overrides(self, **overrides) -> "PipelineConfig":
        """A copy with some fields replaced; unknown names raise ``ValueError``."""
        known = set(self.__dataclass_fields__)
        bad = sorted(set(overrides) - known)
        if bad:
            raise ValueError(f"unknown pipeline option(s) {bad}; known: {sorted(known)}")
        return replace(self, **overrides)

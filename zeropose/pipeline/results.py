"""Frozen result types of the pipeline."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class PoseEstimate:
    """A 6D pose with how well it fits the observation.

    cam_from_model: (4, 4) float64, t in mm, CAD frame -> OpenCV camera frame.
    depth_fit: fraction (0..1) of the model's visible (z-buffered) points at this pose whose
      depth agrees with the observed depth within ``depth_fit_tol_mm``.
    chamfer_mm: mean distance (mm) from the observed object points to the posed model points.
    silhouette_fit: fraction (0..1) of the posed model's outline where the observed depth jumps,
      as around a real object (low when the pose is laid into the middle of a larger surface).
    mask_coverage: fraction (0..1) of the instance mask covered by the posed model's silhouette.
    """

    cam_from_model: np.ndarray
    depth_fit: float
    chamfer_mm: float
    depth_fit_tol_mm: float
    template_index: int  # the chosen template (viewpoint) of the object's TemplateSet
    # the top-k templates by patch score; when none of them fits well the next ones are tried
    # too (``PipelineConfig.max_candidates``), so ``template_index`` may lie outside them
    viewpoint_candidates: tuple[int, ...] = ()
    silhouette_fit: float = 0.0
    mask_coverage: float = 0.0

    @property
    def quality(self) -> float:
        """One 0..1 acceptance figure: depth fit x silhouette fit x mask coverage."""
        return float(self.depth_fit * self.silhouette_fit * self.mask_coverage)

    @property
    def R(self) -> np.ndarray:
        return self.cam_from_model[:3, :3]

    @property
    def t(self) -> np.ndarray:
        return self.cam_from_model[:3, 3]


@dataclass(frozen=True)
class Instance:
    """One found object instance."""

    object_id: str
    score: float  # final (revised) score, 0..1
    mask: np.ndarray  # (H, W) bool
    bbox: tuple[int, int, int, int]  # (x, y, w, h) px
    pose: PoseEstimate | None  # None when registration failed (too few points)
    discovery_score: float = 0.0  # image-level cosine of the association
    patch_score: float = 0.0  # orientation S_p of the best template
    visibility: float = 0.0  # estimated visible fraction used in the score revision

    def rle(self) -> dict:
        """COCO RLE of the mask: {"size": [H, W], "counts": str}."""
        from zeropose.bop.rle import mask_to_rle

        return mask_to_rle(self.mask)


@dataclass(frozen=True)
class StageTimings:
    """Wall-clock seconds per stage for one frame."""

    discovery: float
    orientation: float
    registration: float
    total: float
    proposals: float = 0.0  # part of discovery spent in the proposal backend
    embedding: float = 0.0  # part of discovery spent embedding proposals


@dataclass(frozen=True)
class FrameResult:
    """Everything found in one frame."""

    instances: tuple[Instance, ...]
    timings: StageTimings
    backends: dict = field(default_factory=dict)  # stage -> "name@version"
    num_proposals: int = 0

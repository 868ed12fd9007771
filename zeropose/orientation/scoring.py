"""Score revision: weighted sum of discovery score, patch score and estimated visibility."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ScoreWeights:
    """Weights of the revised instance score (they need not sum to 1; the result is clipped to 0..1)."""

    discovery: float = 0.4
    patch: float = 0.4
    visibility: float = 0.2


def visibility_estimate(
    proposal_area_px: float,
    proposal_depth_mm: float,
    scene_focal_px: float,
    template_area_px: float,
    template_distance_mm: float,
    template_focal_px: float,
    radius_mm: float,
) -> float:
    """Visible fraction of an instance: its mask area over the area its best template would
    cover at the instance's distance (the template scaled by focal and depth ratios), in 0..1.

    ``proposal_depth_mm`` is the median observed depth of the proposal (the visible surface);
    the object centre is taken ``radius / 2`` behind it.
    """
    centre_depth = float(proposal_depth_mm) + 0.5 * float(radius_mm)
    if centre_depth <= 0 or template_area_px <= 0:
        return 0.0
    expected = template_area_px * (scene_focal_px / template_focal_px) ** 2 * (template_distance_mm / centre_depth) ** 2
    return float(np.clip(proposal_area_px / expected, 0.0, 1.0))


def revise_score(discovery: float, patch: float, visibility: float, weights: ScoreWeights) -> float:
    """Revised instance score, clipped to 0..1 (cosines below 0 count as 0)."""
    s = weights.discovery * max(discovery, 0.0) + weights.patch * max(patch, 0.0) + weights.visibility * visibility
    return float(np.clip(s, 0.0, 1.0))

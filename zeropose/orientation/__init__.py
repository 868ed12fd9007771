"""Orientation: patch matching S_p against an object's templates, top-k viewpoints, score revision."""

from zeropose.orientation.patch_matching import PatchIndex, indexed_patch_scores, patch_scores, top_k
from zeropose.orientation.scoring import ScoreWeights, revise_score, visibility_estimate

__all__ = ["PatchIndex", "indexed_patch_scores", "patch_scores", "top_k", "ScoreWeights", "revise_score", "visibility_estimate"]

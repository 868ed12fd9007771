"""Pipeline configuration (typed, with defaults)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from zeropose.orientation.scoring import ScoreWeights
from zeropose.registration.config import RegistrationConfig


@dataclass(frozen=True)
class PipelineConfig:
    """Knobs of Discovery -> Orientation -> Registration.

    score_threshold: minimum image-level cosine for a proposal to get an object id;
      colour_free_threshold: the same for objects compared without colour (``grey_cad_colour``),
      whose cosines run higher (chosen on the development grey-CAD set: 0.70 0.440, 0.75 0.440,
      0.80 0.451, 0.85 0.397).
    id_ranking: how a proposal's candidate ids are ordered: "raw" (the paper: by cosine) or
      "frame" (beyond the paper: by cosine minus the object's median cosine over this frame's
      proposals, :func:`~zeropose.discovery.association.frame_baseline`, so an object that
      resembles everything does not claim the others' instances; the threshold still applies
      to the raw cosine). Measured on bop_synth (30 frames, 4 objects): AR 0.538 -> 0.612 on the
      development set, 0.499 -> 0.609 on the held-out seed-7 set.
    id_alternatives / id_margin: beyond the paper, a proposal also keeps up to this many
      runner-up ids (passing the threshold and the gates) whose ranked score is within
      ``id_margin`` of its best; each goes through orientation and registration, and the one
      with the best final score (which includes the registered fit) is the proposal's id (0 =
      the paper's argmax only). Mask NMS treats a proposal's ids as one. Measured on bop_synth
      (30 frames, development / held-out set), 0 -> 1 at a margin of 0.05 (not tuned): AR 0.612
      -> 0.631 / 0.642 -> 0.655, every model grey 0.477 -> 0.549 / 0.510 -> 0.551 (of the
      development set's grey-CAD misses, 17 were cracker-box instances given to the larger,
      box-like grey basket, which no size test can refuse). Margin 0.05 -> 0.08 (session 8,
      registration seeds 0 / 1 / 2): AR mean 0.662 -> 0.693 / 0.659 -> 0.672, higher on every
      seed of both sets (0.03: 0.653 / 0.660). 0.08 -> 0.12 (session 9, with the chromaticity
      colour check): 0.701 -> 0.707 / 0.687 -> 0.691, higher on every seed of both sets (as
      before it: 0.693 -> 0.698 / 0.672 -> 0.678; 0.10 then: 0.697 / 0.671), for 2-5% more pose
      searches on the YCB-V frames.
    nms_iou: mask NMS threshold (the paper: 0.25). suppress_parts: beyond the paper, a proposal
      lying more than this fraction inside a better-scored one is dropped as a part (1 = off).
    nms_stage: "discovery" (the paper: NMS on the association score) or "revised" (after
      orientation, on the revised score, whose visibility term ranks a whole object above its parts).
      With "revised", near-duplicates (IoU > ``pre_nms_iou``) are dropped first and at most
      ``max_oriented`` candidates (best discovery score first) go on to orientation.
    pose_nms_frac: two instances of one object whose posed centres are closer than this x
      diameter are one object; the one with the better score x depth fit stays (0 = off). top_k: candidate viewpoints per instance.
    gate_3d / gate_tolerance: reject an id whose diameter (x (1 + tolerance)) cannot hold the
      proposal's lifted points. gate_width (with gate_3d): also reject it when the points, seen
      along their line of sight, are wider than the object seen from any side (x (1 +
      tolerance), + 2 px at the proposal's depth for the mask's quantisation, which matters for
      slim parts; :func:`~zeropose.discovery.gate.max_silhouette_width`). Measured on bop_synth
      (30 frames, development / held-out set): AR 0.605 -> 0.612 / 0.642 -> 0.642, every model
      grey 0.451 -> 0.477 / 0.503 -> 0.510; no row went down (a width tolerance of 0.1 instead
      of ``gate_tolerance``: 0.609 / grey 0.479 on the development set, not taken).
      viewpoint_filtering: register against the top-k templates' partial clouds (True, the
      paper) or the whole model cloud (ablation).
    good_chamfer_voxels / max_candidates: beyond the paper, when the best of the top-k
      candidates leaves a Chamfer distance above this many fine voxels, the next templates in
      patch-score order are tried, k at a time, up to ``max_candidates`` (top_k = no expansion).
    orientation_prior: also try each candidate template's rotation (translation from the
      scene centroid) as a registration hypothesis. depth_fit_tol_mm: tolerance of the depth
      fit measure (a fraction of the diameter is used when larger: ``depth_fit_tol_frac``).
    min_quality: beyond the paper, an instance whose pose quality (depth fit x silhouette fit x
      mask coverage, see :class:`PoseEstimate`) is below this is dropped (0 keeps all);
      quality_weight blends it into the final score: score x (1 - w + w x quality). min_depth_fit:
      likewise for the depth fit alone (0 keeps all). min_quality 0.25 -> 0.45 (session 12;
      bop_synth AR, seeds 0 / 1 / 2): 0.734 -> 0.741 development, 0.754 -> 0.755 held-out, grey
      CAD 0.621 -> 0.633 / 0.650 -> 0.650, at or above on every seed of the four (seed 0,
      development / held-out: 0.35 0.762 / 0.755, 0.55 0.761 / 0.757); a dropped pose releases
      what its proposal suppressed (``release_coverage``) and counts as a miss
      (``max_misses_per_object``). On the five real YCB-V frames with the (grey) cracker box and
      can prompted, mostly false leads, the instances go 40 -> 27.
    max_misses_per_object: after this many rejected instances in a row for one object, its
      remaining (lower-scored) proposals are not registered (bounds the time per frame).
    release_coverage: beyond the paper, with ``nms_stage`` "revised": a proposal whose pose
      covers less than this fraction of its mask (``PoseEstimate.mask_coverage``; it may span
      two objects), or whose every id was rejected, releases the proposals the suppression
      dropped under it (it is the best-scored kept one overlapping them past ``nms_iou`` or
      holding more than ``suppress_parts`` of them), except those lying more than
      ``suppress_parts`` inside its posed silhouette; they are suppressed among themselves and
      registered too (0 = off). Session 10, bop_synth AR over registration seeds 0-2 (30 frames,
      development / held-out): off 0.707 / 0.691 -> 0.9 0.719 / 0.712, higher on every seed of
      both sets; 5-15% more pose searches on the real YCB-V frames. Without the silhouette
      exception 0.727 / 0.713 for 13-22% more searches; accepted instances only (no release
      under a rejected one) 0.727 / 0.704 without the exception; 0.8 then 0.725 / 0.697.
    min_visibility: beyond the paper, a proposal whose mask covers less than this fraction of
      the area the object would cover at its depth is dropped: before embedding when it is
      too small for the smallest template silhouette of every prompted object, after
      orientation when too small for each of its top-k templates (a sliver cannot support a
      pose; BOP scores instances visible >= 10%). Proposals without depth go at once.
      0.1 (was 0.05): on the five real YCB-V frames a quarter fewer candidates reach
      registration (66 -> 46 over the five), bop_synth AR unchanged on the
      development set (0.612) and 0.609 -> 0.607 on the held-out set.
    grey_cad_colour: beyond the paper, how an object whose CAD has no colour (grey templates) is
      compared with the proposals: "ignore" compares shape, silhouette and texture only (the
      visual backend's ``colour_free``, where it has one: the handcrafted one does), "match"
      compares the grey too (right only when the real part is plain grey). Measured on
      bop_synth (30 frames, development / held-out set), "match" -> "ignore" (with
      ``colour_free_threshold`` 0.8): every model onboarded grey against coloured scenes
      0.250 -> 0.451 / 0.328 -> 0.503; the sets as shipped (two grey objects, grey in the
      scenes too) 0.612 -> 0.605 / 0.607 -> 0.642. On real YCB-V frames with grey CAD it lets
      more false leads through (39 instances over five frames vs 25, all false either way).
    retry_fit / retry_min_fit / retry_outline / retry_templates: beyond the paper, a verified
      pose whose depth fit lies in [``retry_min_fit``, ``retry_fit``) while its outline matches
      the mask (silhouette fit and mask coverage both >= ``retry_outline``) is searched again
      against the next ``retry_templates`` templates by patch score (``top_k`` per
      registration, every batch's pose verified); the pose with the best depth fit +
      ``colour_weight`` x colour wins (by 0.02, as a flip must). The first search stops at a
      Chamfer distance a wrong view meets too: the points lie on the model, the outline fits,
      but the model is not where the depth is; on bop_synth the true viewpoint of such poses
      ranked 8th-40th of 42 by patch score. The fit floor and the outline keep false leads
      (a model hardly on the depth, or not matching the mask) from paying for a wider search.
      Session 11, bop_synth AR over registration seeds 0-2 (development / held-out): off
      0.719 / 0.712 -> 0.734 / 0.754, higher on every seed of both sets; with no outline test
      0.732 / 0.768 but 1.9x the registrations on the real YCB-V frames (3 objects; +17% with
      it); with no fit floor either 0.734 / 0.767 (2.8x). Off: ``retry_fit`` 0 or
      ``retry_templates`` 0.
    verify_flips: beyond the paper, also try the pose turned 180 degrees about each model axis
      (ICP-refined) and keep whichever explains depth (+ ``colour_weight`` x colour) best;
      ``verify_points`` scene points (a seeded subsample) are used by that ICP. Colour is the
      correlation of model and observed *chromaticity* (:func:`~zeropose.pipeline.verify.colour_agreement`;
      raw RGB before session 9): bop_synth AR over registration seeds 0-2, development 0.693 ->
      0.701, held-out 0.672 -> 0.687, higher on every seed (the textured bottle had been turned to
      its wrong side: 2 / 5 such instances of seed 0 -> 0, benchmarks/funnel.py). colour_weight
      1.0 with raw RGB had lowered AR (seed 0: 0.712 -> 0.701 / 0.675 -> 0.669).
    residual_weight: beyond the paper, verification (the flips, the retry's batches) ranks poses
      by depth fit + ``colour_weight`` x colour - this x the depth residual (the mean |observed -
      model depth| / tolerance of the visible points, capped at 1 each,
      :func:`~zeropose.pipeline.fit.depth_residual`; 0 = off). The depth fit counts the points
      within the tolerance (10 mm, or 5% of the diameter), so a box and its 180-degree turn,
      whose surfaces differ by 2-7 mm (the YCB-V cracker box, the TYO-L basket), fit the same;
      the residual tells them apart. Session 13, bop_synth AR over registration seeds 0 / 1 / 2
      (development / held-out): off 0.741 / 0.755 -> 3.0 0.766 / 0.788, grey CAD 0.633 / 0.650
      -> 0.672 / 0.716, higher on every seed of all four sets (seed 0: 1.0 0.779 / 0.794, 10.0
      0.791 / 0.801; the mean over the points within the tolerance only, at 3.0: 0.786 / 0.800).
    verify_icp: how verification's ICP refines each flip onto the model's surface samples:
      "point_to_point" (before session 14), "point_to_plane" (on the samples' PCA normals,
      :func:`~zeropose.pipeline.verify.model_normals`) or "both" (each flip refined both ways,
      six hypotheses for the same arbiter). The samples lie a few mm apart (the cracker box's
      4096: nearest neighbour 2.5 mm on the median) and point-to-point pulls the scene onto
      them: it left flips 3-8 mm off the truth, which then scored worse than the pose in hand
      although the true turn scores better. Point-to-plane alone turned the real TYO-L basket
      round (MSSD 0.054 -> 0.836 x diameter: on the woven scan its flip scored 0.011 over the
      pose in hand, under the 0.02 margin, where point-to-point's scored 0.022). Session 14,
      bop_synth AR over registration seeds 0 / 1 / 2 (development / held-out; grey CAD):
      point_to_point 0.766 / 0.788 (0.672 / 0.716), point_to_plane 0.777 / 0.815 (0.691 /
      0.722), both 0.779 / 0.815 (0.695 / 0.729): above point_to_point on every seed of the four
      sets. Cost: twice the flip refinements (frame 1 of YCB-V, 3 objects: verification 0.4-0.6
      -> 0.7 s of CPU). Measured, not taken: normals of the 8 nearest within 5 x the spacing
      (point_to_plane, seed 0) 0.781 / 0.830; the 6 nearest for samples with fewer than 6 within
      the radius (point_to_plane, seeds 0-2) 0.768 / 0.815.
    """

    visual_backend: str = "handcrafted"
    proposal_backend: str = "rgbd"
    score_threshold: float = 0.7
    colour_free_threshold: float = 0.8
    id_ranking: str = "frame"
    nms_iou: float = 0.25
    suppress_parts: float = 0.7
    nms_stage: str = "revised"
    pre_nms_iou: float = 0.7
    max_oriented: int = 32
    pose_nms_frac: float = 0.3
    top_k: int = 5
    max_instances: int = 50
    max_proposals: int = 400
    gate_3d: bool = True
    gate_tolerance: float = 0.25
    gate_width: bool = True
    id_alternatives: int = 1
    id_margin: float = 0.12
    viewpoint_filtering: bool = True
    orientation_prior: bool = True
    good_chamfer_voxels: float = 1.0
    max_candidates: int = 10
    weights: ScoreWeights = field(default_factory=ScoreWeights)
    max_scene_points: int = 4000
    depth_fit_tol_mm: float = 10.0
    depth_fit_tol_frac: float = 0.05
    min_quality: float = 0.45
    min_depth_fit: float = 0.0
    quality_weight: float = 0.5
    max_misses_per_object: int = 6
    release_coverage: float = 0.9
    retry_fit: float = 0.8
    retry_min_fit: float = 0.3
    retry_outline: float = 0.9
    retry_templates: int = 20
    verify_flips: bool = True
    colour_weight: float = 0.5
    verify_points: int = 500
    residual_weight: float = 3.0
    verify_icp: str = "both"
    min_score: float = 0.0
    min_visibility: float = 0.1
    grey_cad_colour: str = "ignore"
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.nms_iou <= 1:
            raise ValueError(f"nms_iou must be in [0, 1], got {self.nms_iou}")
        if self.nms_stage not in ("discovery", "revised"):
            raise ValueError(f"nms_stage must be 'discovery' or 'revised', got {self.nms_stage!r}")
        if self.grey_cad_colour not in ("ignore", "match"):
            raise ValueError(f"grey_cad_colour must be 'ignore' or 'match', got {self.grey_cad_colour!r}")
        if self.id_ranking not in ("raw", "frame"):
            raise ValueError(f"id_ranking must be 'raw' or 'frame', got {self.id_ranking!r}")
        for name in ("min_quality", "min_depth_fit", "release_coverage", "retry_fit", "retry_min_fit", "retry_outline"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.top_k < 1:
            raise ValueError(f"top_k must be >= 1, got {self.top_k}")
        if self.retry_templates < 0:
            raise ValueError(f"retry_templates must be >= 0, got {self.retry_templates}")
        if self.max_instances < 1:
            raise ValueError(f"max_instances must be >= 1, got {self.max_instances}")
        if self.id_alternatives < 0:
            raise ValueError(f"id_alternatives must be >= 0, got {self.id_alternatives}")
        if self.verify_icp not in ("both", "point_to_plane", "point_to_point"):
            raise ValueError(f"verify_icp must be 'both', 'point_to_plane' or 'point_to_point', got {self.verify_icp!r}")
        if not self.residual_weight >= 0:
            raise ValueError(f"residual_weight must be >= 0, got {self.residual_weight}")
        if not self.id_margin >= 0:
            raise ValueError(f"id_margin must be >= 0, got {self.id_margin}")

    def depth_tolerance_mm(self, diameter_mm: float) -> float:
        """The depth-fit tolerance (mm) of an object ``diameter_mm`` across: ``depth_fit_tol_mm``,
        or ``depth_fit_tol_frac`` of the diameter when that is larger."""
        return max(self.depth_fit_tol_mm, self.depth_fit_tol_frac * diameter_mm)

    def with_overrides(self, **overrides) -> "PipelineConfig":
        """A copy with some fields replaced; unknown names raise ``ValueError``."""
        known = set(self.__dataclass_fields__)
        bad = sorted(set(overrides) - known)
        if bad:
            raise ValueError(f"unknown pipeline option(s) {bad}; known: {sorted(known)}")
        return replace(self, **overrides)

"""The results and the run config of a BOP evaluation, all frozen dataclasses: what
``evaluate_dataset`` runs (:class:`EvalConfig`), what it measured per image
(:class:`ImageResult`), per matched GT instance (:class:`InstanceError`) and in summary
(:class:`ErrorSummary`), the whole run (:class:`EvalResult`) and a re-scored prefix of it
(:class:`SubsetScores`); plus the method names and the MSSD fraction that counts as a match."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from zeropose.bop.coco_eval import CocoScores
from zeropose.bop.io import PoseRow, SegmentationRow
from zeropose.bop.scores import BopScores

METHODS = ("dor", "baseline")
# Loosest BOP19 MSSD threshold (x diameter): a GT instance with an estimate under it is "matched".
MATCH_MSSD_FRAC = 0.5


@dataclass(frozen=True)
class EvalConfig:
    """What ``evaluate_dataset`` runs and writes.

    split / targets_file: the split folder and the BOP19 targets file (relative to the dataset
      folder, or absolute). out_dir: report folder (None = write nothing). cache_dir: template
      cache (None = ``out_dir/../.cache``; no caching when both are None).
    method: "dor" or "baseline". gt_masks: feed GT ``mask_visib`` masks instead of discovery.
    viewpoint_filtering / normalization / top_k / num_templates: ablations of DOR.
    reference_radius_mm: radius used to turn the normalised registration lengths into mm when
      ``normalization`` is False (None = the median r_O of the target models).
    baseline_voxel_frac: baseline voxel = this x object diameter; baseline_plane_mm: inlier
      distance of the dominant-plane removal (0 = keep the whole cloud); baseline_model_points:
      points sampled on the whole CAD surface for the baseline.
    grey_cad: onboard the models with their colours removed (uniform grey) while the scenes keep
      theirs: what untextured plant CAD meets on coloured real parts (dor only).
    vsd: compute AR_VSD (renders every estimate and GT). max_images: first N target images.
    label: method name in file names and the report (None = derived from the options).
    max_model_points: model vertices used by MSSD / MSPD (deterministic subsample above it).
    gallery_frames: best and worst frames each in the gallery.
    registration_seed: seed of the pipeline's registration (its RANSAC draws; dor only). AR moves
      with it by more than many changes do (bop_synth development set, seeds 0 / 1 / 2: 0.680 /
      0.657 / 0.649), so compare changes over several seeds (``benchmarks/bop_synth.py --seeds``).
    """

    split: str = "test"
    targets_file: str = "test_targets_bop19.json"
    out_dir: str | Path | None = None
    cache_dir: str | Path | None = None
    method: str = "dor"
    num_templates: int = 42
    gt_masks: bool = False
    grey_cad: bool = False
    viewpoint_filtering: bool = True
    normalization: bool = True
    top_k: int = 5
    max_images: int | None = None
    visual_backend: str = "handcrafted"
    proposal_backend: str = "rgbd"
    reference_radius_mm: float | None = None
    baseline_voxel_frac: float = 0.05
    baseline_plane_mm: float = 8.0
    baseline_model_points: int = 8000
    vsd: bool = True
    label: str | None = None
    max_model_points: int = 20000
    gallery_frames: int = 3
    progress: bool = True
    seed: int = 0
    registration_seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.top_k < 1:
            raise ValueError(f"top_k must be >= 1, got {self.top_k}")
        if self.num_templates < 1:
            raise ValueError(f"num_templates must be >= 1, got {self.num_templates}")
        if self.max_images is not None and self.max_images < 1:
            raise ValueError(f"max_images must be >= 1 or None, got {self.max_images}")
        if not self.baseline_voxel_frac > 0:
            raise ValueError(f"baseline_voxel_frac must be > 0, got {self.baseline_voxel_frac}")
        if self.reference_radius_mm is not None and not self.reference_radius_mm > 0:
            raise ValueError(f"reference_radius_mm must be > 0, got {self.reference_radius_mm}")
        if self.method == "baseline" and self.gt_masks:
            raise ValueError("gt_masks applies to the dor method only")
        if self.registration_seed < 0:
            raise ValueError(f"registration_seed must be >= 0, got {self.registration_seed}")
        if self.method == "baseline" and self.grey_cad:
            raise ValueError("grey_cad applies to the dor method only (the baseline uses no appearance)")

    @property
    def method_label(self) -> str:
        """Name used in file names: ``zeropose-dor[-gtmasks][-greycad][-novpf][-nonorm][-topK][-tN][-rsS]``."""
        if self.label:
            return self.label.replace("_", "-")
        if self.method == "baseline":
            return "globalreg-baseline"
        parts = ["zeropose-dor"]
        if self.gt_masks:
            parts.append("gtmasks")
        if self.grey_cad:
            parts.append("greycad")
        if not self.viewpoint_filtering:
            parts.append("novpf")
        if not self.normalization:
            parts.append("nonorm")
        if self.top_k != 5:
            parts.append(f"top{self.top_k}")
        if self.num_templates != 42:
            parts.append(f"t{self.num_templates}")
        if self.registration_seed:
            parts.append(f"rs{self.registration_seed}")
        return "-".join(parts)


@dataclass(frozen=True)
class ImageResult:
    """One target image: seconds per stage, estimates written, and how well it went.

    recall: mean of AR_MSSD and AR_MSPD over this image's valid GT instances (nan if none).
    mean_mssd_frac: mean MSSD / diameter of the GT instances that got an estimate (nan if none).
    """

    scene_id: int
    im_id: int
    discovery_s: float
    orientation_s: float
    registration_s: float
    total_s: float
    num_estimates: int
    recall: float = float("nan")
    mean_mssd_frac: float = float("nan")
    note: str = ""


@dataclass(frozen=True)
class InstanceError:
    """Errors of the estimate assigned to one valid GT instance (greedy, by score).

    matched: MSSD < ``MATCH_MSSD_FRAC`` x diameter. viewpoint_template_deg: angle between the
    chosen template's viewing direction and the GT one (nan for the baseline);
    viewpoint_pose_deg: the same for the estimated pose. Both are minimised over symmetries.
    """

    scene_id: int
    im_id: int
    obj_id: int
    gt_index: int
    visib_fract: float
    score: float
    mssd_mm: float
    mssd_frac: float
    mspd_px: float
    viewpoint_template_deg: float
    viewpoint_pose_deg: float
    matched: bool


@dataclass(frozen=True)
class ErrorSummary:
    """Means / medians over matched instances (nan when none)."""

    n_valid_gt: int
    n_with_estimate: int
    n_matched: int
    mssd_mm_mean: float
    mssd_mm_median: float
    mssd_frac_median: float
    mspd_px_median: float
    viewpoint_template_deg_mean: float
    viewpoint_template_deg_median: float
    viewpoint_pose_deg_mean: float
    viewpoint_pose_deg_median: float


@dataclass(frozen=True)
class EvalResult:
    """Everything ``evaluate_dataset`` measured. ``files`` maps a kind ("csv", "coco",
    "report", ...) to the written path (empty when ``out_dir`` is None)."""

    dataset: str
    label: str
    config: EvalConfig
    scores: BopScores
    segmentation: CocoScores | None
    segmentation_note: str
    images: tuple[ImageResult, ...]
    instance_errors: tuple[InstanceError, ...]
    errors: ErrorSummary
    mean_timings_s: dict[str, float]
    onboarding_s: float
    onboarding_cache_hits: int
    pose_rows: tuple[PoseRow, ...]
    seg_rows: tuple[SegmentationRow, ...]
    settings: dict
    notes: tuple[str, ...] = ()
    files: dict[str, str] = field(default_factory=dict)

    @property
    def seconds_per_image(self) -> float:
        return self.mean_timings_s.get("total", float("nan"))

    @property
    def map(self) -> float:
        """Segmentation mAP, nan when it could not be computed."""
        return float(self.segmentation.map) if self.segmentation is not None and self.segmentation.map >= 0 else float("nan")


@dataclass(frozen=True)
class SubsetScores:
    """Scores of an :class:`EvalResult` restricted to its first ``n_images`` target images."""

    scores: BopScores
    segmentation: CocoScores | None
    seconds_per_image: float
    n_images: int

    @property
    def map(self) -> float:
        return float(self.segmentation.map) if self.segmentation is not None and self.segmentation.map >= 0 else float("nan")

"""One candidate's pose: its search, verified against the frame, and the wider retry of a wrong view.

Pure functions of picklable tasks, so a candidate's whole pose is worked out the same in the
estimator's process or in a worker process (:mod:`zeropose.pipeline.workers`), to the bit:

* :func:`register_candidate` runs a :class:`CandidateTask`: the pose search
  (:func:`~zeropose.pipeline.search.search_pose`) and the verification of its pose
  (:func:`verified_pose`: the flips of :func:`~zeropose.pipeline.verify.verify_pose`, the fit
  measures). It says whether the pose looks like a wrong view (``CandidateOutcome.wrong_view``).
* :func:`retry_candidate` runs a :class:`RetryTask`: the search of the next templates of such a
  candidate, each batch verified, the best kept (its templates travel only with a retry).

Before session 15 only the search ran in the workers; the verification (about 25 ms each, 40
per 3-object YCB-V frame) and the retries (~0.2 s each) ran one after the other in the
estimator's process, which then bounded the frame however many workers there were.
"""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.pipeline.config import PipelineConfig
from zeropose.pipeline.fit import depth_fit, pose_model, silhouette_support
from zeropose.pipeline.results import PoseEstimate
from zeropose.pipeline.search import SearchTask, search_pose
from zeropose.pipeline.shared_frame import FrameArrays, FrameRef, resolve
from zeropose.pipeline.verify import MARGIN, verify_pose
from zeropose.registration.pointcloud import subsample_rows
from zeropose.registration.register import RegistrationResult


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """What verification reads of an object: surface samples (M, 3) float32 mm, their colours
    (M, 3) uint8 or None (grey CAD), their normals (M, 3) float64 or None (needed by a
    point-to-plane ``verify_icp``), the bounding-box centre (3,) mm the flips turn about."""

    points: np.ndarray
    colors: np.ndarray | None
    normals: np.ndarray | None
    center: np.ndarray

    def __post_init__(self) -> None:
        pts = check_shape("points", self.points, (None, 3))
        if self.colors is not None:
            check_shape("colors", self.colors, (len(pts), 3))
        if self.normals is not None:
            check_shape("normals", self.normals, (len(pts), 3))
        check_shape("center", np.asarray(self.center).reshape(-1), (3,))


@dataclass(frozen=True, eq=False)
class CandidateTask:
    """One candidate's pose, all it needs (picklable).

    search: its pose search. frame: the frame's arrays, or a
    :class:`~zeropose.pipeline.shared_frame.FrameRef` to them. mask_offset (x0, y0) and
    mask_box (h, w) bool: the candidate's mask, as its bounding box's part. model: the object
    as verification reads it. tol_mm: the depth-fit tolerance. viewpoints: the top-k templates
    (``PoseEstimate.viewpoint_candidates``). config: the :class:`PipelineConfig` (its verify_*,
    colour, residual and retry_* fields are read).
    """

    search: SearchTask
    frame: FrameArrays | FrameRef
    mask_offset: tuple[int, int]
    mask_box: np.ndarray
    model: ObjectModel
    tol_mm: float
    viewpoints: tuple[int, ...]
    config: PipelineConfig

    def __post_init__(self) -> None:
        check_shape("mask_box", self.mask_box, (None, None))
        if not self.tol_mm > 0:
            raise ValueError(f"tol_mm must be > 0, got {self.tol_mm}")

    def mask(self, height: int, width: int) -> np.ndarray:
        """The candidate's mask (H, W) bool."""
        m = np.zeros((height, width), bool)
        x0, y0 = self.mask_offset
        h, w = self.mask_box.shape
        m[y0:y0 + h, x0:x0 + w] = self.mask_box
        return m


@dataclass(frozen=True)
class CandidateOutcome:
    """A candidate's verified pose (None when the search found none), the figure verification
    ranked it by, how many of the search's templates were tried, and whether it looks like a
    wrong view (fits the outline but not the depth: worth a :class:`RetryTask`)."""

    pose: PoseEstimate | None
    quality: float
    tried: int
    wrong_view: bool


@dataclass(frozen=True, eq=False)
class RetryTask:
    """A wrong view's wider search: ``candidate`` with its ``search`` over the next templates
    (every batch kept), and the pose in hand with its quality."""

    candidate: CandidateTask
    pose: PoseEstimate
    quality: float


def verified_pose(frame: FrameArrays, mask: np.ndarray, model: ObjectModel, tol_mm: float, pts: np.ndarray,
                  res: RegistrationResult, chosen: int, viewpoints: tuple[int, ...],
                  cfg: PipelineConfig) -> tuple[PoseEstimate, float]:
    """A registration's pose (``res``, from template ``chosen``, of the points (N, 3) float32 mm
    lifted from the candidate's mask (H, W) bool), verified: (its estimate, depth fit +
    colour_weight x colour agreement - residual_weight x depth residual, the figure verification
    ranks by)."""
    T = res.cam_from_model
    size = (frame.depth_mm.shape[1], frame.depth_mm.shape[0])
    if cfg.verify_flips:
        inliers = pts[res.inlier_mask] if len(res.inlier_mask) == len(pts) else pts
        hyp = verify_pose(T, subsample_rows(inliers, cfg.verify_points, cfg.seed), model.points, model.colors, model.center,
                          frame.rgb, frame.depth_mm, frame.K, tol_mm, cfg.colour_weight,
                          residual_weight=cfg.residual_weight, icp=cfg.verify_icp,
                          model_normals=None if cfg.verify_icp == "point_to_point" else model.normals)
        T, fit, posed, quality = hyp.cam_from_model, hyp.depth_fit, hyp.posed, hyp.quality
    else:
        posed = pose_model(T, model.points, size, frame.K, tol_mm)
        fit = depth_fit(T, model.points, frame.depth_mm, frame.K, tol_mm, posed=posed)
        quality = fit
    support, coverage = silhouette_support(T, model.points, frame.depth_mm, frame.K, tol_mm, mask=mask, posed=posed)
    pose = PoseEstimate(
        cam_from_model=T,
        depth_fit=fit,
        silhouette_fit=support,
        mask_coverage=coverage,
        chamfer_mm=float(res.chamfer_mm),
        depth_fit_tol_mm=float(tol_mm),
        template_index=int(chosen),
        viewpoint_candidates=tuple(int(k) for k in viewpoints),
    )
    return pose, quality


def _frame_and_mask(task: CandidateTask) -> tuple[FrameArrays, np.ndarray]:
    frame = resolve(task.frame)
    H, W = frame.depth_mm.shape
    return frame, task.mask(H, W)


def register_candidate(task: CandidateTask) -> CandidateOutcome:
    """Search the candidate's pose and verify it."""
    searched = search_pose(task.search)
    if searched.registration is None:
        return CandidateOutcome(None, 0.0, searched.tried, False)
    frame, mask = _frame_and_mask(task)
    cfg = task.config
    pose, quality = verified_pose(frame, mask, task.model, task.tol_mm, task.search.scene_points, searched.registration,
                                  searched.template, task.viewpoints, cfg)
    wrong_view = cfg.retry_min_fit <= pose.depth_fit < cfg.retry_fit and \
        min(pose.silhouette_fit, pose.mask_coverage) >= cfg.retry_outline
    return CandidateOutcome(pose, quality, searched.tried, wrong_view)


def retry_candidate(task: RetryTask) -> PoseEstimate:
    """The best of the pose in hand and the retry's verified batches: a batch replaces it when
    its quality is more than the flips' margin higher."""
    c = task.candidate
    frame, mask = _frame_and_mask(c)
    pose, quality = task.pose, task.quality
    for res, template in search_pose(c.search).batches:
        p, q = verified_pose(frame, mask, c.model, c.tol_mm, c.search.scene_points, res, template, c.viewpoints, c.config)
        if q > quality + MARGIN:  # as a flip must, in verify_pose
            pose, quality = p, q
    return pose

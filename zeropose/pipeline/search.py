"""Pose search of one candidate: registration against its viewpoint-filtered templates.

A pure function of a :class:`SearchTask` (scene points, the object's candidate template
clouds, config), so it runs the same in the estimator's process or in a worker process
(:mod:`zeropose.pipeline.workers`) and gives the same bits in both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.registration.embedding import GeometricEmbedding
from zeropose.registration.errors import RegistrationError
from zeropose.registration.register import RegistrationResult, prepare_scene, register


@dataclass(frozen=True, eq=False)
class SearchTask:
    """What one candidate's pose search needs (all picklable).

    scene_points: (N, 3) float32 mm, the candidate's lifted (subsampled) mask points.
    radius: r_O of the object, mm. templates: indices of the candidate templates, best
    patch score first (the search budget: ``top_k`` at a time). embeddings: their geometric
    embeddings; rotations: (len(templates), 3, 3) float64 cam_from_model rotations of those
    templates (orientation priors), or None for no priors. good_chamfer_mm: stop trying
    further batches once the best Chamfer distance is at most this (-inf: try them all).
    batch: templates per registration call (``PipelineConfig.top_k``). config: the
    registration config. every_batch: also return each batch's registration
    (:attr:`SearchResult.batches`), for a caller that ranks them by something else.
    """

    scene_points: np.ndarray
    radius: float
    templates: tuple[int, ...]
    embeddings: tuple[GeometricEmbedding, ...]
    rotations: np.ndarray | None
    good_chamfer_mm: float
    batch: int
    config: Any  # RegistrationConfig
    every_batch: bool = False

    def __post_init__(self) -> None:
        check_shape("scene_points", self.scene_points, (None, 3))
        if len(self.templates) == 0 or len(self.templates) != len(self.embeddings):
            raise ValueError(f"need one embedding per template (>= 1), got {len(self.templates)} templates, "
                             f"{len(self.embeddings)} embeddings")
        if self.rotations is not None:
            check_shape("rotations", self.rotations, (len(self.templates), 3, 3))
        if self.batch < 1:
            raise ValueError(f"batch must be >= 1, got {self.batch}")


@dataclass(frozen=True)
class SearchResult:
    """The best registration over the tried batches (None when none succeeded), the template
    index it came from (the first candidate template when none) and how many of the task's
    templates were tried (the batches registered, the one that failed included). ``batches``:
    with ``SearchTask.every_batch``, each registered batch's (registration, template), in order.
    """

    registration: RegistrationResult | None
    template: int
    tried: int = 0
    batches: tuple[tuple[RegistrationResult, int], ...] = ()


def _priors(points: np.ndarray, embeddings: Sequence[GeometricEmbedding], rotations: np.ndarray) -> list[np.ndarray]:
    """Each template's rotation, translated so its cloud's centroid lands on the points' median."""
    centroid = np.median(points, axis=0).astype(np.float64)
    out = []
    for emb, R in zip(embeddings, rotations):
        model_centroid = np.asarray(emb.fine_points, np.float64).mean(axis=0) / emb.scale
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = centroid - R @ model_centroid
        out.append(T)
    return out


def search_pose(task: SearchTask) -> SearchResult:
    """Register the task's scene points against its templates, ``batch`` at a time, best
    patch score first, until a batch reaches ``good_chamfer_mm`` or the templates run out;
    keep the lowest Chamfer distance. Scene preparation (outlier removal, embedding) is done
    once for every batch."""
    first = int(task.templates[0])
    try:
        scene = prepare_scene(task.scene_points, task.radius, task.config)
    except RegistrationError:
        return SearchResult(None, first, 0)
    best, chosen, tried, batches = None, first, 0, []
    for start in range(0, len(task.templates), task.batch):
        sl = slice(start, start + task.batch)
        embs = task.embeddings[sl]
        tried += len(embs)
        priors = _priors(task.scene_points, embs, task.rotations[sl]) if task.rotations is not None else None
        try:
            r = register(scene, list(embs), task.radius, task.config, initial_cam_from_model=priors)
        except RegistrationError:
            break
        template = int(task.templates[sl][r.best_index])
        if task.every_batch:
            batches.append((r, template))
        if best is None or r.chamfer_mm < best.chamfer_mm:
            best, chosen = r, template
        if best.chamfer_mm <= task.good_chamfer_mm:
            break
    return SearchResult(best, chosen, tried, tuple(batches))

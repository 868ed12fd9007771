"""The Estimator: holds the configured backends warm and runs DOR on frames."""

from __future__ import annotations

import itertools
import threading
import time
import weakref
from dataclasses import dataclass, replace
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from zeropose.discovery.association import associate, frame_baseline
from zeropose.discovery.base import Proposal
from zeropose.discovery.containment import suppress_contained
from zeropose.discovery.gate import ProposalExtent, max_silhouette_width
from zeropose.discovery.nms import mask_iou, mask_nms
from zeropose.geometry.camera import backproject
from zeropose.orientation.patch_matching import PatchIndex, indexed_patch_scores, top_k
from zeropose.orientation.scoring import revise_score, visibility_estimate
from zeropose.pipeline.candidate import (CandidateTask, ObjectModel, RetryTask, register_candidate, retry_candidate,
                                         verified_pose)
from zeropose.pipeline.config import PipelineConfig
from zeropose.pipeline.embed_task import EmbedTask, concat_embeddings, embed_masks, run_embed_task
from zeropose.pipeline.fit import model_silhouette, pose_model
from zeropose.pipeline.frame import Frame
from zeropose.pipeline.results import FrameResult, Instance, PoseEstimate, StageTimings
from zeropose.pipeline.search import SearchTask
from zeropose.pipeline.shared_frame import FrameArrays, FrameRef, SharedFrame
from zeropose.pipeline.verify import model_normals
from zeropose.pipeline.workers import WorkerPool
from zeropose.registration.embedding import compute_geometric_embedding
from zeropose.registration.errors import RegistrationError
from zeropose.registration.pointcloud import subsample_rows
from zeropose.registration.register import register
from zeropose.render.crop import mask_bounds
from zeropose.visual.base import VisualEmbeddings

_MIN_EMBED_BATCH = 8  # fewer crops than this per worker task are not worth sending
_AHEAD_PER_WORKER = 2  # candidates per worker sent beyond the one awaited (1-2 measured best: benchmarks/README.md)
_WIDTH_MARGIN_PX = 2.0  # the width gate's allowance for mask quantisation, in pixels at the proposal's depth


class BackendMismatchError(ValueError):
    """Templates were made by another visual backend (or version) than the estimator's."""


@dataclass(frozen=True)
class _Candidate:
    """A proposal that survived discovery (internal)."""

    mask: np.ndarray
    object_pos: int  # index into the prompted template sets
    score: float
    best_template: int
    proposal_index: int


@dataclass(frozen=True, eq=False)
class _TemplateView:
    """One object's templates as compared: image (R, C) float32 and the packed patches."""

    image: np.ndarray
    index: PatchIndex


class _Comparable:
    """A batch's embeddings as each prompted object compares them: as they are, or without
    colour where ``free[n]`` (image vectors made at once, a proposal's patches on first need:
    only candidates reach orientation); and each object's template view (internal)."""

    def __init__(self, full: VisualEmbeddings, free: tuple[bool, ...], views: tuple[_TemplateView, ...], backend: Any) -> None:
        self.full, self.free, self.views, self._backend = full, free, views, backend
        self._image_cf = None
        if any(free):
            no_patches = VisualEmbeddings(full.image, full.patches[:, :0], full.patch_valid[:, :0])
            self._image_cf = backend.colour_free(no_patches).image
        self._patches_cf: dict[int, np.ndarray] = {}

    def image(self, n: int) -> np.ndarray:
        """(B, C) float32 image vectors as object n compares them."""
        return self._image_cf if self.free[n] else self.full.image

    def patches(self, n: int, i: int) -> np.ndarray:
        """(P, C) float32 patch vectors of crop i as object n compares them."""
        if not self.free[n]:
            return self.full.patches[i]
        hit = self._patches_cf.get(i)
        if hit is None:
            one = VisualEmbeddings(self.full.image[i : i + 1], self.full.patches[i : i + 1], self.full.patch_valid[i : i + 1])
            hit = self._patches_cf[i] = self._backend.colour_free(one).patches[0]
        return hit


class Estimator:
    """Discovery -> Orientation -> Registration with warm backends.

    ``estimate`` is thread-safe when the backends' ``propose`` / ``embed`` are (the built-in
    ones are: they keep no per-call state); the estimator itself only caches per template set
    (packed template patches, whole-model embeddings for the no-viewpoint-filtering
    ablation), under a lock.
    """

    def __init__(self, config: PipelineConfig | None = None, *, visual: Any = None, proposals: Any = None,
                 workers: WorkerPool | int | None = None) -> None:
        self.config = config or PipelineConfig()
        # candidates' poses (search, verification) in worker processes: a shared WorkerPool, or a count for a
        # pool of our own (closed by close()); None / 0: in this process, one after the other
        self._owns_workers = False
        self._workers: WorkerPool | None = None
        if isinstance(workers, WorkerPool):
            self._workers = workers
        elif isinstance(workers, int) and not isinstance(workers, bool) and workers >= 0:
            self._owns_workers = workers > 0
            self._workers = WorkerPool(workers) if workers > 0 else None
        elif workers is not None:
            raise ValueError(f"workers must be a WorkerPool, a process count >= 0 or None, got {workers!r}")
        if visual is None:
            from zeropose.visual import create_visual_backend

            visual = create_visual_backend(self.config.visual_backend)
        if proposals is None:
            from zeropose.discovery import create_proposal_backend

            proposals = create_proposal_backend(self.config.proposal_backend)
        self.visual_backend = visual
        self.proposal_backend = proposals
        # keyed by the template set itself, weakly (TemplateSet compares by identity)
        self._full_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._patch_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._width_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._normal_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._lock = threading.Lock()

    def close(self) -> None:
        """Stop the worker processes this estimator started (a shared pool is left alone)."""
        if self._owns_workers and self._workers is not None:
            self._workers.close()

    def __enter__(self) -> "Estimator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def backends(self) -> dict:
        return {
            "visual": f"{self.visual_backend.name}@{self.visual_backend.version}",
            "proposals": f"{self.proposal_backend.name}@{self.proposal_backend.version}",
        }

    def check_templates(self, template_sets: Sequence[Any]) -> None:
        """Refuse templates made by another visual backend or version."""
        v = self.visual_backend
        bad = [ts.object_id for ts in template_sets if (ts.visual_backend, ts.visual_version) != (v.name, v.version)]
        if bad:
            made = {(ts.visual_backend, ts.visual_version) for ts in template_sets if ts.object_id in bad}
            raise BackendMismatchError(
                f"objects {bad} were onboarded with visual backend {sorted(made)} but this estimator uses "
                f"{v.name}@{v.version}; re-onboard them with {v.name!r} or configure the backend they were made with"
            )

    # -- stages ----------------------------------------------------------------------------
    def _embed_masks(self, rgb: np.ndarray, masks: Sequence[np.ndarray]):
        """Crops and embeddings of masks (H, W) bool; in the worker processes (a few batches,
        same bits) when there are workers and the visual backend is ``process_safe``."""
        backend = self.visual_backend
        n = len(masks)
        if self._workers is None or not getattr(backend, "process_safe", False) or n < 2 * _MIN_EMBED_BATCH:
            return embed_masks(backend, rgb, masks)
        parts = min(2 * self._workers.processes, n // _MIN_EMBED_BATCH)
        bounds = np.linspace(0, n, parts + 1).round().astype(int)
        tasks = [EmbedTask.from_masks(backend, rgb, masks[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
        return concat_embeddings(self._workers.map(run_embed_task, tasks))

    def _discover(self, frame: Frame, sets: Sequence[Any], cfg: PipelineConfig, timing: dict):
        t0 = time.perf_counter()
        proposals: list[Proposal] = self.proposal_backend.propose(frame.rgb, frame.depth_mm, frame.K)
        proposals = proposals[: cfg.max_proposals]
        timing["proposals"] = time.perf_counter() - t0
        if cfg.min_visibility > 0:
            proposals = [p for p in proposals if _max_visibility(p.mask, frame, sets) >= cfg.min_visibility]
        if not proposals:
            timing["embedding"] = 0.0
            return [], None, 0
        t1 = time.perf_counter()
        emb = self._comparable(self._embed_masks(frame.rgb, [p.mask for p in proposals]), sets, cfg)
        timing["embedding"] = time.perf_counter() - t1
        assoc = associate([emb.image(n) for n in range(len(sets))], [v.image for v in emb.views])
        baseline = frame_baseline(assoc.object_scores) if cfg.id_ranking == "frame" and len(sets) > 1 else None
        # colour-free cosines run higher (fewer dims tell things apart): their own threshold
        thresholds = [cfg.colour_free_threshold if f else cfg.score_threshold for f in emb.free]
        cands: list[_Candidate] = []
        alternatives: list[_Candidate] = []  # runner-up ids of a proposal, for registration to settle
        fx = float(frame.intrinsics.fx)
        for i, p in enumerate(proposals):
            extent = None  # the proposal's 3D extent, made on first need, judged per object
            ranked = assoc.object_scores[i] - (baseline if baseline is not None else 0.0)
            first_rank, picked = None, 0
            for n in assoc.ranked_objects(i, baseline):
                if first_rank is not None and first_rank - ranked[n] > cfg.id_margin:
                    break  # the rest rank too far below the proposal's id
                score = float(assoc.object_scores[i, n])
                if score < thresholds[n]:
                    continue
                if cfg.gate_3d:
                    if extent is None:
                        extent = ProposalExtent(_lifted(frame, p.mask, 2000, cfg.seed))
                    if not extent.fits(sets[n].diameter, cfg.gate_tolerance):
                        continue
                    if cfg.gate_width and not extent.fits_width(
                            self._max_width(sets[n]), cfg.gate_tolerance, _WIDTH_MARGIN_PX * extent.depth_mm / fx):
                        continue
                cand = _Candidate(p.mask, int(n), score, int(assoc.object_template_index[i, n]), i)
                if first_rank is None:
                    cands.append(cand)
                    first_rank = float(ranked[n])
                else:
                    alternatives.append(cand)
                picked += 1
                if picked > cfg.id_alternatives:
                    break
        if cands and cfg.nms_stage == "discovery":
            cands = self._suppress(cands, [c.mask for c in cands], np.array([c.score for c in cands]), cfg)
        elif cands:
            # near-duplicates go now (cheap); parts vs wholes are settled on the revised score
            scores = np.array([c.score for c in cands])
            keep = mask_nms(np.stack([c.mask for c in cands]), scores, cfg.pre_nms_iou)
            cands = [cands[k] for k in keep[: cfg.max_oriented]]
        if alternatives and cands:
            kept = {c.proposal_index for c in cands}
            cands += [a for a in alternatives if a.proposal_index in kept]
        return cands, emb, len(proposals)

    @staticmethod
    def _suppress(items: list, masks: list[np.ndarray], scores: np.ndarray, cfg: PipelineConfig) -> list:
        """Mask NMS (IoU ``nms_iou``) then part suppression of ``items`` (one mask each), best first."""
        if not items:
            return items
        stack = np.stack(masks)
        keep = mask_nms(stack, scores, cfg.nms_iou)
        if cfg.suppress_parts < 1.0:
            keep = keep[suppress_contained(stack[keep], scores[keep], cfg.suppress_parts)]
        return [items[k] for k in keep]

    def _per_set(self, cache: weakref.WeakKeyDictionary, ts: Any, key: Any, make: Callable[[], Any]) -> Any:
        """``make()`` once per template set and key. The cache holds the set weakly, so an evicted
        set and its entries are freed together; ``make`` runs outside the lock (two threads may
        both make an entry: the same value)."""
        with self._lock:
            hit = cache.setdefault(ts, {}).get(key)
        if hit is None:
            hit = make()
            with self._lock:
                cache[ts][key] = hit
        return hit

    def _view(self, ts: Any, colour_free: bool) -> "_TemplateView":
        """The object's template embeddings as compared (with or without colour) and its packed
        valid template patches (once per template set and view)."""

        def make() -> _TemplateView:
            if colour_free:
                cf = self.visual_backend.colour_free(VisualEmbeddings(ts.image_emb, ts.patch_emb, ts.patch_valid))
                return _TemplateView(cf.image, PatchIndex.build(cf.patches, ts.patch_valid))
            return _TemplateView(ts.image_emb, PatchIndex.build(ts.patch_emb, ts.patch_valid))

        return self._per_set(self._patch_cache, ts, colour_free, make)

    def _comparable(self, emb: VisualEmbeddings, sets: Sequence[Any], cfg: PipelineConfig) -> "_Comparable":
        """Proposal embeddings as each prompted object compares them: without colour for an
        object whose CAD has none (``grey_cad_colour`` "ignore", a backend with ``colour_free``)."""
        free = [cfg.grey_cad_colour == "ignore" and not ts.has_colors and hasattr(self.visual_backend, "colour_free")
                for ts in sets]
        return _Comparable(emb, tuple(free), tuple(self._view(ts, f) for ts, f in zip(sets, free)), self.visual_backend)

    def _max_width(self, ts: Any) -> float:
        """The object's :func:`~zeropose.discovery.gate.max_silhouette_width` (mm), once per set."""
        return self._per_set(self._width_cache, ts, None, lambda: max_silhouette_width(ts.model_points))

    def _model_normals(self, ts: Any) -> np.ndarray:
        """Normals (M, 3) float64 of the object's surface samples (verification's point-to-plane
        ICP), once per set."""
        return self._per_set(self._normal_cache, ts, None, lambda: model_normals(ts.model_points))

    def _full_model_embedding(self, ts: Any, cfg: PipelineConfig):
        return self._per_set(self._full_cache, ts, cfg.registration,
                             lambda: compute_geometric_embedding(ts.model_points, ts.radius, cfg.registration))

    # -- public ----------------------------------------------------------------------------
    def estimate(
        self,
        frame: Frame,
        template_sets: Sequence[Any],
        config_overrides: dict | None = None,
        *,
        masks: Sequence[tuple[str, np.ndarray]] | None = None,
    ) -> FrameResult:
        """Find every instance of the prompted objects in ``frame`` and estimate its pose.

        ``template_sets``: the onboarded objects (those in ``frame.object_ids`` are used when
        it is set). ``config_overrides``: per-call changes of :class:`PipelineConfig` fields.
        ``masks``: (object_id, mask (H, W) bool) pairs to use instead of discovery (e.g.
        ground-truth or external detector masks); each is then scored by orientation only.
        """
        cfg = self.config.with_overrides(**config_overrides) if config_overrides else self.config
        t_start = time.perf_counter()
        sets = list(template_sets)
        if frame.object_ids is not None:
            by_id = {ts.object_id: ts for ts in sets}
            missing = [o for o in frame.object_ids if o not in by_id]
            if missing:
                raise ValueError(f"object_ids {missing} have no templates")
            sets = [by_id[o] for o in frame.object_ids]
        if not sets:
            raise ValueError("no objects to look for: template_sets is empty")
        self.check_templates(sets)
        H, W = frame.depth_mm.shape
        timing: dict[str, float] = {}

        # Discovery
        t0 = time.perf_counter()
        if masks is None:
            cands, emb, n_props = self._discover(frame, sets, cfg, timing)
        else:
            pos = {ts.object_id: i for i, ts in enumerate(sets)}
            cands = []
            for j, (oid, m) in enumerate(masks):
                m = np.asarray(m, bool)
                if m.shape != (H, W):
                    raise ValueError(f"mask {j} must have shape {(H, W)}, got {m.shape}")
                if oid not in pos:
                    raise ValueError(f"mask {j} names object {oid!r}, which is not prompted")
                if m.sum() >= 16:
                    cands.append(_Candidate(m, pos[oid], 1.0, 0, j))
            n_props = len(masks)
            emb = None
        t_disc = time.perf_counter() - t0

        # Orientation
        t1 = time.perf_counter()
        oriented = []
        suppressed = None  # (kept, suppressed) representatives and all ids by proposal (release_coverage)
        if cands:
            if masks is None and emb is not None:
                emb_idx = [c.proposal_index for c in cands]
            else:
                emb = self._comparable(self._embed_masks(frame.rgb, [c.mask for c in cands]), sets, cfg)
                emb_idx = list(range(len(cands)))
            for c, ei in zip(cands, emb_idx):
                ts = sets[c.object_pos]
                view = emb.views[c.object_pos]
                area, depth = _mask_depth(c.mask, frame.depth_mm)

                def visibility(k: int) -> float:
                    return _template_visibility(area, depth, frame, ts, k)

                # a sliver too small for even the smallest view of the object is not scored on
                gate = masks is None and cfg.min_visibility > 0 and depth > 0
                if gate and visibility(int(np.argmin(ts.mask_area))) < cfg.min_visibility:
                    continue
                sp = indexed_patch_scores(emb.patches(c.object_pos, ei), emb.full.patch_valid[ei], view.index)
                k_idx = top_k(sp, len(sp))  # full ranking; the first top_k are the candidates
                best = int(k_idx[0])
                disc_score = c.score if masks is None else float(np.dot(emb.image(c.object_pos)[ei], view.image[best]))
                vis_k = [visibility(int(k)) for k in k_idx[: cfg.top_k]]
                vis = vis_k[0]
                # the most lenient of the candidate viewpoints decides whether it is too small
                if gate and max(vis_k) < cfg.min_visibility:
                    continue
                score = revise_score(disc_score, float(sp[best]), vis, cfg.weights)
                oriented.append((c, k_idx, float(sp[best]), vis, score, disc_score))
        if oriented and masks is None and cfg.nms_stage == "revised":
            # alternatives of one proposal share its mask: suppress proposals (by their best
            # revised score), keep every id of the ones that stay
            kept, dropped, groups = self._suppress_by_proposal(oriented, cfg)
            if cfg.release_coverage > 0:
                suppressed = (kept, dropped, groups)
            oriented = [o for r in kept for o in groups[r[0].proposal_index]]
        oriented = _ranked(oriented, cfg)
        t_orient = time.perf_counter() - t1

        # Registration
        t2 = time.perf_counter()
        by_id = {ts.object_id: ts for ts in sets}
        rejected: set[int] = set()
        found = self._register_all(frame, oriented, sets, cfg, given=masks is not None, rejected=rejected)
        if suppressed is not None:
            released = self._released(frame, found, rejected, suppressed, by_id, cfg)
            if released:
                found += self._register_all(frame, released, sets, cfg, given=False)
        instances = [inst for inst, _ in found]
        sources = [src for _, src in found]
        if cfg.id_alternatives > 0:  # one id per proposal: the best final score (registered fit included)
            top: dict[int, int] = {}
            for j, src in enumerate(sources):
                if src not in top or instances[j].score > instances[top[src]].score:
                    top[src] = j
            instances = [instances[j] for j in sorted(top.values())]
        instances = _dedup_poses(instances, by_id, cfg.pose_nms_frac)
        t_reg = time.perf_counter() - t2
        total = time.perf_counter() - t_start
        timings = StageTimings(
            discovery=t_disc, orientation=t_orient, registration=t_reg, total=total,
            proposals=timing.get("proposals", 0.0), embedding=timing.get("embedding", 0.0),
        )
        return FrameResult(tuple(instances), timings, self.backends, n_props)

    def _register_all(self, frame: Frame, oriented: list, sets: Sequence[Any], cfg: PipelineConfig,
                      *, given: bool, rejected: set[int] | None = None) -> list[tuple[Instance, int]]:
        """Register and verify the oriented candidates, best first: (instance, source proposal;
        -1 - n for the n-th given mask) of each one kept. ``given``: the masks are the caller's
        (none is rejected). ``rejected``: gets the proposals registered and rejected."""
        out: list[tuple[Instance, int]] = []
        misses: dict[int, int] = {}  # each object's rejections in a row

        def skipped(n: int) -> bool:  # the miss rule; once true for a candidate it stays true
            return misses.get(oriented[n][0].object_pos, 0) >= cfg.max_misses_per_object

        tasks: list[Any] = [None] * len(oriented)
        outcomes: Iterator[Any] = itertools.repeat(None)  # in-process: each candidate runs in _register
        parallel = self._workers is not None and cfg.viewpoint_filtering and len(oriented) > 1
        shared = SharedFrame(FrameArrays.of(frame)) if parallel else None
        try:
            if parallel:
                # each candidate's whole pose (search, verification) in the workers, a few ahead
                # of the one awaited here; a candidate the miss rule skips is not sent (the
                # instances are the same bits as in-process)
                tasks = [self._candidate_task(shared.ref, frame, o[0], sets[o[0].object_pos], o[1], cfg) for o in oriented]
                outcomes = self._workers.imap(register_candidate, tasks, ahead=_AHEAD_PER_WORKER * self._workers.processes,
                                              keep=lambda n: not skipped(n))
            for n, (c, k_idx, sp_best, vis, score, disc_score) in enumerate(oriented):
                outcome = next(outcomes)
                if skipped(n):
                    continue
                ts = sets[c.object_pos]
                pose = self._register(frame, c, ts, k_idx, cfg, tasks[n], outcome, run=outcomes.run if parallel else None)
                bad = pose is None or pose.quality < cfg.min_quality or pose.depth_fit < cfg.min_depth_fit
                if bad and not given:  # given masks are objects by the caller's word: keep them
                    misses[c.object_pos] = misses.get(c.object_pos, 0) + 1
                    if rejected is not None:
                        rejected.add(c.proposal_index)
                    continue
                misses[c.object_pos] = 0
                quality = pose.quality if pose is not None else 0.0
                final = score * (1.0 - cfg.quality_weight + cfg.quality_weight * quality)
                x0, y0, x1, y1 = mask_bounds(c.mask)
                bbox = (x0, y0, x1 - x0, y1 - y0)
                inst = Instance(ts.object_id, final, c.mask, bbox, pose, discovery_score=disc_score, patch_score=sp_best,
                                visibility=vis)
                out.append((inst, -1 - n if given else c.proposal_index))
        finally:
            if parallel:  # drop the candidates not started (an exception ended the loop)
                outcomes.close()
            if shared is not None:
                shared.close()
        return out

    def _released(self, frame: Frame, found: list[tuple[Instance, int]], rejected: set[int], suppressed: tuple,
                  by_id: dict, cfg: PipelineConfig) -> list:
        """The suppressed candidates to register after all. A proposal whose pose covers less
        than ``release_coverage`` of its mask may span two objects, so the proposals it
        suppressed go on, except those lying more than ``suppress_parts`` inside its posed
        silhouette (parts of the object found); one whose every id was rejected explains none
        of its mask: all of them go on. Suppressed among themselves, best first."""
        partial: dict[int, Instance | None] = {}
        for inst, src in found:  # of a proposal's ids, the best-scored partial one
            if inst.pose is not None and inst.pose.mask_coverage < cfg.release_coverage:
                if src not in partial or inst.score > partial[src].score:
                    partial[src] = inst
        accepted = {src for _, src in found}
        partial.update((src, None) for src in rejected - accepted)
        if not partial:
            return []
        kept, dropped, groups = suppressed
        held = _held_by(kept, dropped, cfg)
        size = (frame.depth_mm.shape[1], frame.depth_mm.shape[0])
        released = []
        for src, inst in sorted(partial.items()):
            if not held.get(src):
                continue
            sil = None
            if inst is not None:
                ts, pose = by_id[inst.object_id], inst.pose
                sil = model_silhouette(pose_model(pose.cam_from_model, ts.model_points, size, frame.K, pose.depth_fit_tol_mm), size)
            for r in held[src]:
                m = r[0].mask
                if sil is None or (m & sil).sum() <= cfg.suppress_parts * m.sum():
                    released += groups[r[0].proposal_index]
        if not released:
            return []
        kept, _, groups = self._suppress_by_proposal(released, cfg)  # among themselves
        return _ranked([o for r in kept for o in groups[r[0].proposal_index]], cfg)

    def _suppress_by_proposal(self, oriented: list, cfg: PipelineConfig) -> tuple[list, list, dict[int, list]]:
        """Revised-score suppression of oriented candidates. The ids of one proposal share its
        mask, so proposals are suppressed by their best revised score: (kept representatives,
        suppressed representatives, every candidate by proposal index)."""
        groups: dict[int, list] = {}
        for o in oriented:
            groups.setdefault(o[0].proposal_index, []).append(o)
        reps = [max(g, key=lambda o: o[4]) for g in groups.values()]
        kept = self._suppress(reps, [o[0].mask for o in reps], np.array([o[4] for o in reps]), cfg)
        kept_ids = {id(k) for k in kept}
        return kept, [r for r in reps if id(r) not in kept_ids], groups

    def _object_model(self, ts: Any, cfg: PipelineConfig) -> ObjectModel:
        """The object as verification reads it (its normals only for a point-to-plane ICP)."""
        normals = self._model_normals(ts) if cfg.verify_flips and cfg.verify_icp != "point_to_point" else None
        return ObjectModel(ts.model_points, ts.model_colors if ts.has_colors else None, normals, ts.info.center)

    def _candidate_task(self, frame_data: FrameArrays | FrameRef, frame: Frame, c: _Candidate, ts: Any, k_idx: np.ndarray,
                        cfg: PipelineConfig) -> CandidateTask:
        """The candidate's pose: its lifted points searched against its best templates, then
        verified against the frame (``frame_data``: the frame's arrays or a reference to them)."""
        pts = _lifted(frame, c.mask, cfg.max_scene_points, cfg.seed)
        budget = max(cfg.top_k, min(cfg.max_candidates, len(k_idx)))
        x0, y0, x1, y1 = mask_bounds(c.mask)
        return CandidateTask(_templates_task(pts, ts, k_idx[:budget], cfg), frame_data, (x0, y0),
                             np.ascontiguousarray(c.mask[y0:y1, x0:x1]), self._object_model(ts, cfg),
                             cfg.depth_tolerance_mm(ts.diameter), tuple(int(k) for k in k_idx[: cfg.top_k]), cfg)

    def _register(self, frame: Frame, c: _Candidate, ts: Any, k_idx: np.ndarray, cfg: PipelineConfig,
                  task: CandidateTask | None = None, outcome: Any = None,
                  run: Callable[[Callable, Any], Any] | None = None) -> PoseEstimate | None:
        """Pose of one candidate (``outcome``: its :func:`register_candidate`, already run by the
        workers), verified; one that explains the depth poorly gets a wider search (``retry_fit``),
        by ``run(retry_candidate, task)`` when given (the workers' stream), else here."""
        if not cfg.viewpoint_filtering:
            pts = _lifted(frame, c.mask, cfg.max_scene_points, cfg.seed)
            try:
                res = register(pts, [self._full_model_embedding(ts, cfg)], ts.radius, cfg.registration)
            except RegistrationError:
                return None
            return verified_pose(FrameArrays.of(frame), c.mask, self._object_model(ts, cfg), cfg.depth_tolerance_mm(ts.diameter),
                                 pts, res, int(k_idx[0]), tuple(int(k) for k in k_idx[: cfg.top_k]), cfg)[0]
        task = task if task is not None else self._candidate_task(FrameArrays.of(frame), frame, c, ts, k_idx, cfg)
        outcome = outcome if outcome is not None else register_candidate(task)
        if outcome.pose is None or not outcome.wrong_view:
            return outcome.pose
        # the best templates by patch score need not hold the viewpoint (a wrong view explains the
        # points and the outline but not the depth): search the next ones, each batch verified
        rest = k_idx[outcome.tried: outcome.tried + cfg.retry_templates]
        if len(rest) == 0:
            return outcome.pose
        search = replace(_templates_task(task.search.scene_points, ts, rest, cfg), good_chamfer_mm=-np.inf, every_batch=True)
        retry = RetryTask(replace(task, search=search), outcome.pose, outcome.quality)
        return run(retry_candidate, retry) if run is not None else retry_candidate(retry)


def _templates_task(pts: np.ndarray, ts: Any, ks: np.ndarray, cfg: PipelineConfig) -> SearchTask:
    """A pose search of points (N, 3) float32 mm against templates ``ks`` of ``ts``, ``top_k``
    at a time, best first."""
    ks = tuple(int(k) for k in ks)
    rotations = np.stack([ts.cam_from_model[k][:3, :3] for k in ks]).astype(np.float64) if cfg.orientation_prior else None
    good = cfg.good_chamfer_voxels * cfg.registration.fine_voxel * (ts.radius if cfg.registration.normalize else 1.0)
    return SearchTask(pts, float(ts.radius), ks, tuple(ts.geometric[k] for k in ks), rotations, float(good),
                      cfg.top_k, cfg.registration)


def _lifted(frame: Frame, mask: np.ndarray, cap: int, seed: int) -> np.ndarray:
    """A mask's (H, W) bool observed points in the camera frame, (N <= cap, 3) float32 mm (a
    seeded subsample when there are more)."""
    return subsample_rows(backproject(frame.depth_mm, frame.K, mask), cap, seed)


def _mask_depth(mask: np.ndarray, depth_mm: np.ndarray) -> tuple[float, float]:
    """(area px, median observed depth mm, 0 when none) of a mask (H, W) bool, read in its box."""
    bounds = mask_bounds(mask)
    if bounds is None:
        return 0.0, 0.0
    x0, y0, x1, y1 = bounds
    m = mask[y0:y1, x0:x1]
    d = depth_mm[y0:y1, x0:x1][m]
    d = d[d > 0]
    return float(m.sum()), float(np.median(d)) if len(d) else 0.0


def _template_visibility(area: float, depth: float, frame: Frame, ts: Any, k: int) -> float:
    """Visible fraction of a mask (``area`` px, median depth ``depth`` mm) against template k of
    ``ts``; 0 when the mask has no depth (``depth`` 0)."""
    if depth <= 0:
        return 0.0
    return visibility_estimate(area, depth, float(frame.intrinsics.fx), float(ts.mask_area[k]),
                               float(np.linalg.norm(ts.cam_from_model[k][:3, 3])), float(ts.K[0, 0]), ts.radius)


def _max_visibility(mask: np.ndarray, frame: Frame, sets: Sequence[Any]) -> float:
    """The most lenient visibility estimate of a mask (H, W) bool: against the smallest template
    silhouette of any prompted object (0 when the mask has no depth)."""
    area, depth = _mask_depth(mask, frame.depth_mm)
    return max(_template_visibility(area, depth, frame, ts, int(np.argmin(ts.mask_area))) for ts in sets)


def _ranked(oriented: list, cfg: PipelineConfig) -> list:
    """Oriented candidates best first (revised score), those under ``min_score`` left out, at
    most ``max_instances``."""
    return [o for o in sorted(oriented, key=lambda o: -o[4]) if o[4] >= cfg.min_score][: cfg.max_instances]


def _held_by(kept: list, dropped: list, cfg: PipelineConfig) -> dict[int, list]:
    """Which kept candidate holds each suppressed one: the best-scored kept one (``kept`` is best
    first, as :meth:`Estimator._suppress` returns it) whose mask overlaps it past ``nms_iou`` or
    holds more than ``suppress_parts`` of it; proposal index -> the dropped entries (orientation
    tuples) it holds. A dropped one held by none is left out."""
    if not kept or not dropped:
        return {}
    km = np.stack([o[0].mask for o in kept])
    dm = np.stack([o[0].mask for o in dropped])
    iou = mask_iou(dm, km)  # (D, K)
    area_d = dm.reshape(len(dm), -1).sum(1).astype(np.float64)[:, None]
    area_k = km.reshape(len(km), -1).sum(1).astype(np.float64)[None, :]
    inside = iou * (area_d + area_k) / (1.0 + iou) / np.maximum(area_d, 1.0)  # |d & k| / |d|
    holds = (iou > cfg.nms_iou) | (inside > cfg.suppress_parts)
    out: dict[int, list] = {}
    for d in np.flatnonzero(holds.any(axis=1)):
        out.setdefault(kept[int(holds[d].argmax())][0].proposal_index, []).append(dropped[d])
    return out


def _dedup_poses(instances: list[Instance], by_id: dict, frac: float) -> list[Instance]:
    """Keep one instance per physical object: of two instances of the same object whose
    model centres land within ``frac`` x diameter, keep the better one (score x fit)."""
    if frac <= 0:
        return instances

    def quality(inst: Instance) -> float:
        return inst.score * (inst.pose.depth_fit if inst.pose is not None else 0.0)

    kept: list[Instance] = []
    for inst in sorted(instances, key=quality, reverse=True):
        if inst.pose is not None:
            ts = by_id[inst.object_id]
            c = inst.pose.cam_from_model[:3, :3] @ ts.info.center + inst.pose.cam_from_model[:3, 3]
            clash = False
            for k in kept:
                if k.object_id != inst.object_id or k.pose is None:
                    continue
                ck = k.pose.cam_from_model[:3, :3] @ ts.info.center + k.pose.cam_from_model[:3, 3]
                if np.linalg.norm(c - ck) < frac * ts.diameter:
                    clash = True
                    break
            if clash:
                continue
        kept.append(inst)
    kept.sort(key=lambda i: -i.score)
    return kept

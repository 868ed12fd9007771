"""One candidate's pose as a task: the same bits wherever it runs, and the retry's margin rule."""

import numpy as np
import pytest

from zeropose.geometry import backproject
from zeropose.pipeline import PipelineConfig
from zeropose.pipeline.candidate import CandidateTask, ObjectModel, RetryTask, register_candidate, retry_candidate
from zeropose.pipeline.search import SearchTask
from zeropose.pipeline.shared_frame import FrameArrays, SharedFrame
from zeropose.pipeline.workers import WorkerPool
from zeropose.registration.pointcloud import subsample_rows


def _task(world, frame, templates=tuple(range(10)), every_batch=False, cfg=None):
    sets, scene, truth, K = world
    cfg = cfg or PipelineConfig()
    ts = next(s for s in sets if s.object_id == truth[0][0])
    mask = scene.instance == 1
    pts = subsample_rows(backproject(scene.depth.astype(np.float32), K, mask), cfg.max_scene_points, 0)
    rotations = np.stack([ts.cam_from_model[k][:3, :3] for k in templates]).astype(np.float64)
    search = SearchTask(pts, float(ts.radius), tuple(templates), tuple(ts.geometric[k] for k in templates), rotations,
                        -np.inf if every_batch else 0.0, cfg.top_k, cfg.registration, every_batch=every_batch)
    ys, xs = np.nonzero(mask)
    box = mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    from zeropose.pipeline.verify import model_normals

    model = ObjectModel(ts.model_points, ts.model_colors if ts.has_colors else None, model_normals(ts.model_points),
                        ts.info.center)
    return CandidateTask(search, frame, (int(xs.min()), int(ys.min())), box, model, cfg.depth_tolerance_mm(ts.diameter),
                         tuple(templates[: cfg.top_k]), cfg)


def _frame(world) -> FrameArrays:
    sets, scene, truth, K = world
    return FrameArrays(scene.rgb, scene.depth.astype(np.float32), np.asarray(K, np.float64))


def _key(outcome):
    p = outcome.pose
    return (p.cam_from_model.tobytes(), p.depth_fit, p.silhouette_fit, p.mask_coverage, p.template_index, outcome.quality,
            outcome.tried, outcome.wrong_view)


def test_a_candidate_gives_the_same_bits_inline_through_shared_memory_and_in_a_worker(world):
    sets, scene, truth, K = world
    frame = _frame(world)
    task = _task(world, frame)
    assert np.array_equal(task.mask(*frame.depth_mm.shape), scene.instance == 1)
    here = register_candidate(task)
    assert here.pose is not None and here.pose.depth_fit > 0.9  # the true object, well fitted
    T = truth[0][1]
    assert np.linalg.norm(here.pose.t - T[:3, 3]) < 5.0
    with SharedFrame(frame) as sf, WorkerPool(1) as pool:
        assert sf.shared
        shared = _task(world, sf.ref)
        assert _key(register_candidate(shared)) == _key(here)
        assert _key(pool.run(register_candidate, shared)) == _key(here)


def test_a_retry_keeps_the_pose_in_hand_unless_a_batch_beats_it_by_the_margin(world):
    frame = _frame(world)
    first = register_candidate(_task(world, frame))
    retry = _task(world, frame, templates=tuple(range(10, 20)), every_batch=True)
    kept = retry_candidate(RetryTask(retry, first.pose, np.inf))  # nothing beats it
    assert kept is first.pose
    taken = retry_candidate(RetryTask(retry, first.pose, -np.inf))  # any verified batch beats it
    assert taken is not first.pose and taken.template_index in range(10, 20)
    assert taken.viewpoint_candidates == retry.viewpoints


def test_bad_candidate_inputs_are_refused(world):
    frame = _frame(world)
    task = _task(world, frame)
    m = task.model
    with pytest.raises(ValueError, match="colors"):
        ObjectModel(m.points, np.zeros((3, 3), np.uint8), None, m.center)
    with pytest.raises(ValueError, match="normals"):
        ObjectModel(m.points, None, np.zeros((len(m.points), 2)), m.center)
    with pytest.raises(ValueError, match="tol_mm"):
        CandidateTask(task.search, frame, task.mask_offset, task.mask_box, m, 0.0, task.viewpoints, task.config)
    with pytest.raises(ValueError, match="mask_box"):
        CandidateTask(task.search, frame, task.mask_offset, task.mask_box[0], m, 5.0, task.viewpoints, task.config)

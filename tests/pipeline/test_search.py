"""Pose search of one candidate: batches, the Chamfer stop, and how many templates it tried."""

import numpy as np
import pytest

from zeropose.geometry import backproject
from zeropose.pipeline import PipelineConfig
from zeropose.pipeline.search import SearchTask, search_pose


def _task(world, templates, good_chamfer_mm, batch=5):
    sets, scene, truth, K = world
    ts = next(s for s in sets if s.object_id == truth[0][0])
    pts = backproject(scene.depth.astype(np.float32), K, scene.instance == 1)
    pts = pts[np.random.default_rng(0).permutation(len(pts))[:2000]]
    rotations = np.stack([ts.cam_from_model[k][:3, :3] for k in templates]).astype(np.float64)
    return SearchTask(pts, float(ts.radius), tuple(templates), tuple(ts.geometric[k] for k in templates), rotations,
                      good_chamfer_mm, batch, PipelineConfig().registration)


@pytest.mark.parametrize("good, tried", [(np.inf, 5), (-1.0, 12)])
def test_search_stops_at_a_good_chamfer_and_says_how_many_templates_it_tried(world, good, tried):
    """A Chamfer bound every pose meets stops after the first batch; one none meets tries every
    template (the last batch short: 5 + 5 + 2); either way the pose comes from a tried one."""
    templates = list(range(12))
    res = search_pose(_task(world, templates, good))
    assert res.registration is not None
    assert res.tried == tried
    assert res.template in templates[:tried]


def test_search_of_more_batches_is_never_worse_in_chamfer(world):
    """Trying every batch keeps the lowest Chamfer distance over them, so it is at most the
    first batch's."""
    first = search_pose(_task(world, list(range(5)), np.inf))
    every = search_pose(_task(world, list(range(15)), -1.0))
    assert every.registration.chamfer_mm <= first.registration.chamfer_mm

import math

import numpy as np
import pytest

from zeropose.bop.dataset import Target
from zeropose.bop.gt import GtInstance, ImageGt
from zeropose.bop.io import PoseRow
from zeropose.bop.scores import BOP19_FRACTIONS, BOP19_MSPD_PX, BopEvalConfig, evaluate_poses

from bop_test_helpers import (
    box_corners,
    box_surface_points,
    compose_depth,
    cylinder_points,
    make_K,
    pose,
    render_points_depth,
    rot_x,
    rot_y,
    rot_z,
)

BOX = (60.0, 40.0, 30.0)
CYL = (25.0, 60.0)  # radius, height
MODELS_INFO = {
    1: {"diameter": float(np.sqrt(60**2 + 40**2 + 30**2))},
    2: {"diameter": float(np.hypot(50, 60)), "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]},
}
DENSE = {1: box_surface_points(*BOX, step=1.0), 2: cylinder_points(*CYL, n_around=360, n_up=80)}
POINTS = {1: box_surface_points(*BOX, step=6.0), 2: cylinder_points(*CYL, n_around=60, n_up=8)}


def render(obj_id, T, K, size):
    return render_points_depth(DENSE[obj_id], T, K, size)


def test_thresholds_are_the_bop19_ones():
    assert len(BOP19_FRACTIONS) == 10 and BOP19_FRACTIONS[0] == 0.05 and BOP19_FRACTIONS[1] == 0.1
    assert np.isclose(BOP19_FRACTIONS[-1], 0.5)
    assert BOP19_MSPD_PX == tuple(float(x) for x in range(5, 51, 5))


# --- a small synthetic scene, rendered with a point z-buffer ---------------------------------

W, H = 200, 150
K = make_K(fx=400.0, cx=100.0, cy=75.0)


@pytest.fixture(scope="module")
def scene():
    poses = {
        (1, 1): [(1, pose(rot_x(30) @ rot_z(20), [-60.0, 0.0, 700.0]), 0.95), (2, pose(rot_x(-40), [60.0, 10.0, 750.0]), 0.7)],
        (1, 2): [
            (1, pose(rot_y(50), [-70.0, -20.0, 800.0]), 0.5),
            (1, pose(rot_x(70) @ rot_y(-20), [50.0, 30.0, 650.0]), 0.2),
            (2, pose(rot_y(90), [0.0, -40.0, 900.0]), 0.05),  # too occluded: not a target instance
        ],
    }
    gts, depths, targets = {}, {}, []
    background = np.full((H, W), 1500.0, np.float32)
    for (s, i), insts in poses.items():
        gts[(s, i)] = ImageGt(s, i, K, W, H, tuple(GtInstance(o, T, v) for o, T, v in insts))
        depths[(s, i)] = compose_depth(background, *[render(o, T, K, (W, H)) for o, T, _ in insts])
        counts = {}
        for o, _, v in insts:
            if v >= 0.1:
                counts[o] = counts.get(o, 0) + 1
        targets += [Target(s, i, o, n) for o, n in counts.items()]
    ests = [
        PoseRow.from_transform(s, i, o, 1.0 - 0.1 * k, T, time=0.25 * i)
        for (s, i), insts in poses.items()
        for k, (o, T, _) in enumerate(insts)
    ]
    return gts, depths, targets, ests


def test_gt_as_estimates_scores_perfectly(scene):
    gts, depths, targets, ests = scene
    res = evaluate_poses(ests, gts, targets, MODELS_INFO, POINTS, render_depth=render, depth_tests=depths)
    assert res.ar == 1.0 and res.ar_vsd == 1.0 and res.ar_mssd == 1.0 and res.ar_mspd == 1.0
    assert res.n_targets == 4  # the 0.05-visible instance does not count
    assert res.n_estimates == 4  # only the top inst_count estimates per image and object
    assert set(res.per_object) == {1, 2}
    assert all(b.ar == 1.0 for b in res.per_object.values())
    assert res.per_object[1].n_targets == 3
    buckets = res.per_visibility
    assert list(buckets) == ["[0.1,0.3)", "[0.3,0.6)", "[0.6,1]"]
    assert [b.n_targets for b in buckets.values()] == [1, 1, 2]
    assert all(b.ar == 1.0 for b in buckets.values())
    assert np.all(res.vsd_recalls == 1.0) and res.vsd_recalls.shape == (10, 10)
    for c in res.curves.values():
        assert np.all(c.recalls == 1.0) and len(c.thresholds) == 10
    assert math.isclose(res.average_time_per_image, (0.25 + 0.5) / 2)


def test_depth_tests_as_callable_and_renderers_as_mapping(scene):
    gts, depths, targets, ests = scene
    per_obj = {o: (lambda T, K_, size, o=o: render(o, T, K_, size)) for o in DENSE}
    res = evaluate_poses(ests, gts, targets, MODELS_INFO, POINTS, render_depth=per_obj, depth_tests=lambda s, i: depths[(s, i)])
    assert res.ar == 1.0


def test_one_wrong_pose_lowers_its_object_and_bucket(scene):
    gts, depths, targets, ests = scene
    # move the 0.2-visible box (scene 1, image 2, second box) far away
    bad = [
        PoseRow.from_transform(e.scene_id, e.im_id, e.obj_id, e.score, pose(e.R, e.t + [0, 0, 300.0]), e.time)
        if (e.im_id == 2 and e.obj_id == 1 and e.score < 1.0)
        else e
        for e in ests
    ]
    res = evaluate_poses(bad, gts, targets, MODELS_INFO, POINTS, render_depth=render, depth_tests=depths)
    assert res.ar_mssd == 0.75 and res.ar_mspd == 0.75 and res.ar_vsd == 0.75
    assert res.per_object[2].ar == 1.0
    assert math.isclose(res.per_object[1].ar, 2 / 3)
    assert res.per_visibility["[0.1,0.3)"].ar == 0.0
    assert res.per_visibility["[0.6,1]"].ar == 1.0


# --- single-image cases with errors known by hand ----------------------------------------------


def _image(instances, width=640, height=480, K_=None):
    K_ = make_K() if K_ is None else K_
    return {(1, 1): ImageGt(1, 1, K_, width, height, tuple(instances))}


def _row(T, score=1.0, obj=1):
    return PoseRow.from_transform(1, 1, obj, score, T)


CUBE_INT = box_corners(20, 20, 20)  # integer coordinates: pure translations give exact errors
INFO_100 = {1: {"diameter": 100.0}}


@pytest.mark.parametrize("shift,expected", [(7.0, 0.9), (10.0, 0.8), (10.5, 0.8), (50.0, 0.0), (49.0, 0.1), (0.0, 1.0)])
def test_mssd_recall_for_translation_errors(shift, expected):
    # error/diameter = shift/100; a threshold counts only when error < threshold.
    T_g = pose(np.eye(3), [0.0, 0.0, 500.0])
    T_e = pose(np.eye(3), [shift, 0.0, 500.0])
    res = evaluate_poses([_row(T_e)], _image([GtInstance(1, T_g)]), [Target(1, 1, 1, 1)], INFO_100, {1: CUBE_INT})
    assert res.ar_mssd == expected
    assert math.isnan(res.ar_vsd) and math.isnan(res.ar)


SQUARE = np.array([[x, y, 0.0] for x in (-20.0, 0.0, 20.0) for y in (-20.0, 0.0, 20.0)])


@pytest.mark.parametrize("width,expected", [(640, 0.8), (320, 0.6), (1280, 0.9)])
def test_mspd_recall_for_a_pixel_shift(width, expected):
    # planar square facing the camera at 500 mm, fx 500: a 12 mm sideways shift is 12 px;
    # thresholds are in px at 640 px width, so the error counts x 640 / width
    # (12, 24, 6 px: thresholds above them are 8, 6, 9 of the 10).
    T_g = pose(np.eye(3), [0.0, 0.0, 500.0])
    T_e = pose(np.eye(3), [12.0, 0.0, 500.0])
    res = evaluate_poses([_row(T_e)], _image([GtInstance(1, T_g)], width=width), [Target(1, 1, 1, 1)], INFO_100, {1: SQUARE})
    assert res.ar_mspd == expected


def _plate_renderer(obj_id, T, K_, size):
    # analytic fronto-parallel plate with a fixed footprint near the principal point
    w, h = size
    d = np.zeros((h, w), np.float32)
    d[230:250, 310:330] = T[2, 3]
    return d


def test_vsd_mssd_mspd_for_a_depth_error():
    # estimate 12 mm behind the GT, diameter 100:
    # VSD: pixel error 0.12 (x distance factor < 1.0004) -> error 1 for tau 0.05, 0.1, else 0
    #      -> recall 8/10 of the taus at every threshold;
    # MSSD: 0.12 -> 8/10 thresholds; MSPD: 500 * 20 * (1/500 - 1/512) * sqrt(2) = 0.66 px -> 1.
    T_g = pose(np.eye(3), [0.0, 0.0, 500.0])
    T_e = pose(np.eye(3), [0.0, 0.0, 512.0])
    depth = np.full((480, 640), 1000.0, np.float32)
    depth[230:250, 310:330] = 500.0
    res = evaluate_poses(
        [_row(T_e)], _image([GtInstance(1, T_g)]), [Target(1, 1, 1, 1)], INFO_100, {1: SQUARE},
        render_depth=_plate_renderer, depth_tests={(1, 1): depth},
    )
    assert math.isclose(res.ar_vsd, 0.8)
    assert math.isclose(res.ar_mssd, 0.8)
    assert res.ar_mspd == 1.0
    assert math.isclose(res.ar, (0.8 + 0.8 + 1.0) / 3)
    assert np.allclose(res.vsd_recalls[:2], 0.0) and np.allclose(res.vsd_recalls[2:], 1.0)


def test_continuous_symmetry_rotation_about_axis_is_perfect():
    T_g = pose(rot_x(40), [10.0, 0.0, 600.0])
    T_e = T_g @ pose(rot_z(123.4), [0, 0, 0])
    res = evaluate_poses([_row(T_e, obj=2)], _image([GtInstance(2, T_g)]), [Target(1, 1, 2, 1)], MODELS_INFO, POINTS)
    assert res.ar_mssd == 1.0 and res.ar_mspd == 1.0
    no_sym = {2: {"diameter": MODELS_INFO[2]["diameter"]}}
    res2 = evaluate_poses([_row(T_e, obj=2)], _image([GtInstance(2, T_g)]), [Target(1, 1, 2, 1)], no_sym, POINTS)
    assert res2.ar_mssd == 0.0


def test_discrete_half_turn_symmetry_is_perfect():
    flip = pose(rot_z(180), [0, 0, 0])
    info = {1: {"diameter": MODELS_INFO[1]["diameter"], "symmetries_discrete": [flip.reshape(-1).tolist()]}}
    T_g = pose(rot_x(20) @ rot_y(10), [0.0, 0.0, 600.0])
    T_e = T_g @ flip
    args = ([_row(T_e)], _image([GtInstance(1, T_g)]), [Target(1, 1, 1, 1)])
    res = evaluate_poses(*args, info, {1: box_corners(*BOX)})
    assert res.ar_mssd == 1.0 and res.ar_mspd == 1.0
    # without it the corners move by 2 * hypot(30, 20) = 72 mm = 0.92 diameters
    assert evaluate_poses(*args, {1: {"diameter": info[1]["diameter"]}}, {1: box_corners(*BOX)}).ar_mssd == 0.0


T_GT = pose(np.eye(3), [0.0, 0.0, 500.0])
T_WRONG = pose(rot_x(90), [100.0, 0.0, 700.0])


def test_low_score_wrong_estimate_does_not_hurt():
    res = evaluate_poses([_row(T_GT, 0.9), _row(T_WRONG, 0.1)], _image([GtInstance(1, T_GT)]), [Target(1, 1, 1, 1)], INFO_100, {1: CUBE_INT})
    assert res.ar_mssd == 1.0 and res.ar_mspd == 1.0 and res.n_estimates == 1


def test_high_score_wrong_estimate_takes_the_slot():
    res = evaluate_poses([_row(T_GT, 0.9), _row(T_WRONG, 0.95)], _image([GtInstance(1, T_GT)]), [Target(1, 1, 1, 1)], INFO_100, {1: CUBE_INT})
    assert res.ar_mssd == 0.0 and res.ar_mspd == 0.0


def test_equal_scores_keep_file_order():
    gts, tg = _image([GtInstance(1, T_GT)]), [Target(1, 1, 1, 1)]
    assert evaluate_poses([_row(T_GT, 0.5), _row(T_WRONG, 0.5)], gts, tg, INFO_100, {1: CUBE_INT}).ar_mssd == 1.0
    assert evaluate_poses([_row(T_WRONG, 0.5), _row(T_GT, 0.5)], gts, tg, INFO_100, {1: CUBE_INT}).ar_mssd == 0.0


def test_each_gt_is_matched_once():
    T_b = pose(np.eye(3), [200.0, 0.0, 500.0])
    gts = _image([GtInstance(1, T_GT), GtInstance(1, T_b)])
    tg = [Target(1, 1, 1, 2)]
    # both estimates sit on the first instance: only one of them can count
    res = evaluate_poses([_row(T_GT, 0.9), _row(T_GT, 0.8)], gts, tg, INFO_100, {1: CUBE_INT})
    assert res.ar_mssd == 0.5 and res.n_targets == 2
    # one on each: all found, whatever the order
    res2 = evaluate_poses([_row(T_b, 0.9), _row(T_GT, 0.8), _row(T_WRONG, 0.1)], gts, tg, INFO_100, {1: CUBE_INT})
    assert res2.ar_mssd == 1.0 and res2.n_estimates == 2


def test_barely_visible_gt_is_not_counted():
    T_hidden = pose(np.eye(3), [200.0, 0.0, 500.0])
    gts = _image([GtInstance(1, T_GT, 0.8), GtInstance(1, T_hidden, 0.05)])
    tg = [Target(1, 1, 1, 1)]
    res = evaluate_poses([_row(T_GT)], gts, tg, INFO_100, {1: CUBE_INT})
    assert res.ar_mssd == 1.0 and res.n_targets == 1
    res2 = evaluate_poses([_row(T_hidden)], gts, tg, INFO_100, {1: CUBE_INT})
    assert res2.ar_mssd == 0.0 and res2.n_targets == 1
    # a stricter visibility floor removes the target altogether: recall 0 by convention
    res3 = evaluate_poses([_row(T_GT)], gts, tg, INFO_100, {1: CUBE_INT}, config=BopEvalConfig(visib_gt_min=0.9))
    assert res3.n_targets == 0 and res3.ar_mssd == 0.0


def test_estimates_outside_the_targets_are_ignored():
    gts = _image([GtInstance(1, T_GT), GtInstance(2, T_GT)])
    ests = [_row(T_GT), PoseRow.from_transform(1, 1, 2, 1.0, T_WRONG), PoseRow.from_transform(1, 7, 1, 1.0, T_GT)]
    res = evaluate_poses(ests, gts, [Target(1, 1, 1, 1)], {**INFO_100, 2: {"diameter": 100.0}}, {1: CUBE_INT, 2: CUBE_INT})
    assert res.ar_mssd == 1.0 and res.n_estimates == 1 and res.n_targets == 1


def test_missing_inputs_raise():
    gts, tg = _image([GtInstance(1, T_GT)]), [Target(1, 1, 1, 1)]
    with pytest.raises(ValueError, match="no GT"):
        evaluate_poses([], gts, [Target(1, 2, 1, 1)], INFO_100, {1: CUBE_INT})
    with pytest.raises(ValueError, match="depth_tests"):
        evaluate_poses([], gts, tg, INFO_100, {1: CUBE_INT}, render_depth=_plate_renderer)
    with pytest.raises(ValueError, match="models_info"):
        evaluate_poses([], gts, tg, {}, {1: CUBE_INT})
    with pytest.raises(ValueError, match="inst_count"):
        evaluate_poses([], gts, [Target(1, 1)], INFO_100, {1: CUBE_INT})
    with pytest.raises(ValueError, match=r"\(480, 640\)"):
        evaluate_poses([_row(T_GT)], gts, tg, INFO_100, {1: CUBE_INT}, render_depth=_plate_renderer, depth_tests={(1, 1): np.zeros((4, 4))})


def test_targets_as_dicts_and_no_estimates():
    res = evaluate_poses([], _image([GtInstance(1, T_GT)]), [{"scene_id": 1, "im_id": 1, "obj_id": 1, "inst_count": 1}], INFO_100, {1: CUBE_INT})
    assert res.ar_mssd == 0.0 and res.n_targets == 1 and res.average_time_per_image == -1.0

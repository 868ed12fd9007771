import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zeropose.bop import io as bop_io
from zeropose.bop.io import PoseRow, SegmentationRow, read_bop_csv, read_coco_results, write_bop_csv, write_coco_results
from zeropose.bop.rle import rle_to_mask

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    vals=st.lists(st.tuples(st.lists(finite, min_size=9, max_size=9), st.lists(finite, min_size=3, max_size=3), finite), min_size=1, max_size=6),
    time=st.floats(0, 1e4),
)
def test_csv_round_trip_is_exact(tmp_path_factory, vals, time):
    rows = [PoseRow(3, 7 + k % 2, 1 + k, s, np.array(R), np.array(t), time) for k, (R, t, s) in enumerate(vals)]
    path = tmp_path_factory.mktemp("csv") / "res.csv"
    write_bop_csv(path, rows)
    back = read_bop_csv(path)
    assert back == rows
    for a, b in zip(rows, back):
        assert (a.scene_id, a.im_id, a.obj_id) == (b.scene_id, b.im_id, b.obj_id)
        assert a.score == b.score and a.time == b.time
        assert np.array_equal(a.R, b.R) and np.array_equal(a.t, b.t)


def test_csv_layout(tmp_path):
    R = np.arange(9, dtype=float).reshape(3, 3)
    write_bop_csv(tmp_path / "a.csv", [PoseRow(1, 2, 3, 0.5, R, [1.0, 2.0, 3.5], 0.25)])
    lines = (tmp_path / "a.csv").read_text().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time"
    assert lines[1] == "1,2,3,0.5,0.0 1.0 2.0 3.0 4.0 5.0 6.0 7.0 8.0,1.0 2.0 3.5,0.25"


def test_csv_without_time_column(tmp_path):
    p = tmp_path / "old.csv"
    p.write_text("scene_id,im_id,obj_id,score,R,t\n1,2,3,0.9,1 0 0 0 1 0 0 0 1,0 0 500\n")
    (row,) = read_bop_csv(p)
    assert row.time == -1.0 and np.array_equal(row.R, np.eye(3)) and row.t.tolist() == [0, 0, 500]


def test_csv_times_must_agree_per_image(tmp_path):
    rows = [PoseRow(1, 2, 3, 0.5, np.eye(3), [0, 0, 1], 0.1), PoseRow(1, 2, 4, 0.5, np.eye(3), [0, 0, 1], 0.3)]
    with pytest.raises(ValueError, match="different times"):
        write_bop_csv(tmp_path / "x.csv", rows)
    p = tmp_path / "bad.csv"
    p.write_text("scene_id,im_id,obj_id,score,R,t,time\n1,2,3,0.9,1 0 0 0 1 0 0 0,0 0 500,1\n")
    with pytest.raises(ValueError, match=":2"):
        read_bop_csv(p)


def test_pose_row_checks_and_transform():
    T = np.eye(4)
    T[:3, 3] = [1, 2, 3]
    r = PoseRow.from_transform(1, 1, 1, 0.5, T)
    assert np.array_equal(r.cam_from_model, T)
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        PoseRow(1, 1, 1, 0.5, np.eye(2), [0, 0, 0])
    with pytest.raises(ValueError, match="3 values"):
        PoseRow(1, 1, 1, 0.5, np.eye(3), [0, 0])


def test_coco_results_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    masks = [rng.random((12, 17)) < 0.3 for _ in range(3)]
    rows = [SegmentationRow.from_mask(2, 5, 1 + k, 0.3 * k, m, time=1.5) for k, m in enumerate(masks)]
    write_coco_results(tmp_path / "seg.json", rows)
    data = json.loads((tmp_path / "seg.json").read_text())
    assert set(data[0]) == {"scene_id", "image_id", "category_id", "score", "bbox", "segmentation", "time"}
    back = read_coco_results(tmp_path / "seg.json")
    assert back == rows
    for r, m in zip(back, masks):
        assert np.array_equal(rle_to_mask(r.rle), m)
        ys, xs = np.nonzero(m)
        assert r.bbox == (xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)


# --- dataset readers on the real TYO-L frame --------------------------------------------------

REAL = Path("/work/shared/data/real/tyol-scene19-frame10")
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason="real TYO-L frame not available")


@needs_real
def test_loaders_read_the_real_tyol_frame():
    split = REAL / "test"
    cams = bop_io.load_scene_camera(split / "000019" / "scene_camera.json")
    assert list(cams) == [10]
    assert cams[10]["cam_K"].shape == (3, 3) and cams[10]["depth_scale"] == 1.0
    assert np.isclose(cams[10]["cam_K"][0, 0], 542.0634155273438)
    gt = bop_io.load_scene_gt(split / "000019" / "scene_gt.json")
    (g,) = gt[10]
    assert g["obj_id"] == 19
    R = g["cam_R_m2c"]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.isclose(g["cam_t_m2c"][2], 662.028)
    targets = bop_io.load_targets(REAL / "test_targets_bop19.json")
    assert targets == [bop_io.Target(scene_id=19, im_id=10, obj_id=19, inst_count=1)]
    info = bop_io.load_models_info(REAL / "models" / "models_info.json")
    assert list(info) == [19] and np.isclose(info[19]["diameter"], 253.3006)
    rgb = bop_io.rgb_path(split, 19, 10)
    assert rgb.suffix == ".png" and bop_io.load_rgb(rgb).shape == (480, 640, 3)
    depth = bop_io.load_depth(bop_io.depth_path(split, 19, 10), cams[10]["depth_scale"])
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    assert 300 < np.median(depth[depth > 0]) < 3000  # mm
    gts = bop_io.load_split_gts(split, targets)
    img = gts[(19, 10)]
    assert (img.width, img.height) == (640, 480) and img.instances[0].visib_fract == 1.0
    assert np.allclose(img.instances[0].R, R)
    assert bop_io.model_path(REAL / "models", 19).is_file()


@needs_real
def test_gt_as_estimate_on_the_real_frame(tmp_path):
    # End to end on real data: the GT pose as the estimate scores AR 1, VSD included (model
    # vertices z-buffered, against the real sensor depth).
    import trimesh

    from zeropose.bop.scores import evaluate_poses

    from bop_test_helpers import render_points_depth

    split = REAL / "test"
    targets = bop_io.load_targets(REAL / "test_targets_bop19.json")
    gts = bop_io.load_split_gts(split, targets)
    info = bop_io.load_models_info(REAL / "models" / "models_info.json")
    verts = np.asarray(trimesh.load(bop_io.model_path(REAL / "models", 19), process=False).vertices, dtype=np.float64)
    img = gts[(19, 10)]
    est = PoseRow.from_transform(19, 10, 19, 1.0, img.instances[0].cam_from_model, time=0.5)
    write_bop_csv(tmp_path / "gt_zeropose-test.csv", [est])
    ests = read_bop_csv(tmp_path / "gt_zeropose-test.csv")
    depth = bop_io.load_depth(bop_io.depth_path(split, 19, 10))
    res = evaluate_poses(
        ests, gts, targets, info, {19: verts[::4]},
        render_depth={19: lambda T, K, size: render_points_depth(verts, T, K, size)},
        depth_tests={(19, 10): depth},
    )
    assert res.ar == 1.0 and res.n_targets == 1 and res.average_time_per_image == 0.5


def test_rgb_path_finds_jpg_and_reports_missing(tmp_path):
    d = tmp_path / "000001" / "rgb"
    d.mkdir(parents=True)
    (d / "000004.jpg").write_bytes(b"")
    assert bop_io.rgb_path(tmp_path, 1, 4).name == "000004.jpg"
    with pytest.raises(FileNotFoundError, match="000005"):
        bop_io.rgb_path(tmp_path, 1, 5)


@needs_real
def test_split_gts_use_gt_info_when_present(tmp_path):
    split = tmp_path / "test"
    shutil.copytree(REAL / "test", split)
    (split / "000019" / "scene_gt_info.json").write_text(json.dumps({"10": [{"visib_fract": 0.42, "px_count_visib": 10}]}))
    gts = bop_io.load_split_gts(split, [bop_io.Target(19, 10, 19, 1)])
    assert gts[(19, 10)].instances[0].visib_fract == 0.42
    infos = bop_io.load_scene_gt_info(split / "000019" / "scene_gt_info.json")
    assert infos == {10: [{"visib_fract": 0.42, "px_count_visib": 10}]}

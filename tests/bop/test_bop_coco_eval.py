import numpy as np
import pytest

from zeropose.bop.coco_eval import GtMask, evaluate_segmentation
from zeropose.bop.io import SegmentationRow, read_coco_results, write_coco_results


def _square(h, w, y, x, s):
    m = np.zeros((h, w), bool)
    m[y : y + s, x : x + s] = True
    return m


@pytest.fixture()
def gt_masks():
    out = []
    for im_id in (1, 2):
        out.append(GtMask(1, im_id, 1, _square(60, 80, 5 + im_id, 10, 20)))
        out.append(GtMask(1, im_id, 2, _square(60, 80, 30, 45, 20)))
    return out


def test_gt_masks_as_predictions_give_map_one(gt_masks, tmp_path):
    preds = [SegmentationRow.from_mask(g.scene_id, g.im_id, g.obj_id, 0.9, g.mask) for g in gt_masks]
    write_coco_results(tmp_path / "seg.json", preds)
    res = evaluate_segmentation(gt_masks, read_coco_results(tmp_path / "seg.json"))
    assert res.map == 1.0 and res.ap50 == 1.0 and res.ap75 == 1.0
    assert res.n_gt == 4 and res.n_predictions == 4


def test_shifted_masks_lose_the_strict_thresholds(gt_masks):
    # 20x20 squares shifted by 2 px: IoU = 360 / 440 = 0.818 -> matched at IoU 0.50 .. 0.80
    # (7 of the 10 COCO thresholds), missed at 0.85 .. 0.95.
    preds = [SegmentationRow.from_mask(g.scene_id, g.im_id, g.obj_id, 0.9, np.roll(g.mask, 2, axis=1)) for g in gt_masks]
    res = evaluate_segmentation(gt_masks, preds)
    assert np.isclose(res.map, 0.7)
    assert res.ap50 == 1.0 and res.ap75 == 1.0
    far = [SegmentationRow.from_mask(g.scene_id, g.im_id, g.obj_id, 0.9, np.roll(g.mask, 8, axis=1)) for g in gt_masks]
    res_far = evaluate_segmentation(gt_masks, far)
    assert res_far.map < res.map and res_far.ap75 == 0.0  # IoU 12/28 = 0.43


def test_wrong_category_or_nothing_scores_zero(gt_masks):
    wrong = [SegmentationRow.from_mask(g.scene_id, g.im_id, g.obj_id + 10, 0.9, g.mask) for g in gt_masks]
    assert evaluate_segmentation(gt_masks, wrong).map == 0.0
    assert evaluate_segmentation(gt_masks, []).map == 0.0


def test_predictions_on_other_images_are_dropped(gt_masks):
    preds = [SegmentationRow.from_mask(g.scene_id, g.im_id, g.obj_id, 0.9, g.mask) for g in gt_masks]
    preds.append(SegmentationRow.from_mask(9, 9, 1, 1.0, gt_masks[0].mask))
    res = evaluate_segmentation(gt_masks, preds)
    assert res.map == 1.0 and res.n_predictions == 4


def test_mask_size_mismatch_raises(gt_masks):
    with pytest.raises(ValueError, match="mask size"):
        evaluate_segmentation(gt_masks, [SegmentationRow.from_mask(1, 1, 1, 0.9, np.ones((10, 10), bool))])


def test_load_gt_masks_from_a_bop_folder(tmp_path, gt_masks):
    import json

    import cv2

    from zeropose.bop.coco_eval import load_gt_masks
    from zeropose.bop.rle import mask_to_rle

    scene = tmp_path / "000001"
    (scene / "mask_visib").mkdir(parents=True)
    gt = {}
    for g in gt_masks:
        k = len(gt.setdefault(str(g.im_id), []))
        gt[str(g.im_id)].append({"obj_id": g.obj_id, "cam_R_m2c": np.eye(3).ravel().tolist(), "cam_t_m2c": [0, 0, 500]})
        cv2.imwrite(str(scene / "mask_visib" / f"{g.im_id:06d}_{k:06d}.png"), g.mask.astype(np.uint8) * 255)
    (scene / "scene_gt.json").write_text(json.dumps(gt))
    loaded = load_gt_masks(tmp_path, 1, [1, 2])
    assert [(m.im_id, m.obj_id) for m in loaded] == [(g.im_id, g.obj_id) for g in gt_masks]
    assert all(np.array_equal(a.mask, b.mask) for a, b in zip(loaded, gt_masks))
    # GT given as RLE works the same
    as_rle = [GtMask(m.scene_id, m.im_id, m.obj_id, mask_to_rle(m.mask)) for m in loaded]
    preds = [SegmentationRow.from_mask(g.scene_id, g.im_id, g.obj_id, 0.5, g.mask) for g in gt_masks]
    assert evaluate_segmentation(as_rle, preds).map == 1.0

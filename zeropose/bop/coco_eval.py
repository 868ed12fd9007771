"""Instance segmentation mAP (IoU 0.50:0.95) with pycocotools' COCOeval, as the BOP
toolkit's ``eval_bop22_coco.py`` (``iouType="segm"``, default COCO parameters)."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from zeropose.bop.io import SegmentationRow
from zeropose.bop.rle import mask_to_rle, rle_to_mask


@dataclass(frozen=True)
class GtMask:
    """A GT instance mask (BOP ``mask_visib``): mask (H, W) bool or an RLE dict."""

    scene_id: int
    im_id: int
    obj_id: int
    mask: np.ndarray | dict


@dataclass(frozen=True)
class CocoScores:
    """COCO segmentation scores; ``stats`` (12,) is COCOeval's summary vector (-1 = undefined)."""

    map: float
    ap50: float
    ap75: float
    stats: np.ndarray
    n_gt: int
    n_predictions: int


def _cocotools():
    try:
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval
    except ImportError as exc:  # pragma: no cover - core dependency
        raise ImportError("zeropose.bop.coco_eval needs pycocotools: pip install pycocotools==2.0.11") from exc
    return COCO, COCOeval


def _as_rle(m) -> dict:
    if isinstance(m, dict):
        return {"size": [int(s) for s in m["size"]], "counts": m["counts"]}
    arr = np.asarray(m)
    if arr.ndim != 2:
        raise ValueError(f"GT mask must have shape (H, W), got {arr.shape}")
    return mask_to_rle(arr)


def evaluate_segmentation(
    gt_masks: Sequence[GtMask],
    predictions: Iterable[SegmentationRow],
    extra_images: Iterable[tuple[int, int, int, int]] = (),
) -> CocoScores:
    """Segmentation mAP / AP50 / AP75 of ``predictions`` against ``gt_masks``.

    The evaluated images are those with a GT mask plus ``extra_images`` given as
    (scene_id, im_id, W, H) (target images without any GT). Predictions on other images
    are dropped, as the toolkit keeps only target images. Empty GT masks are skipped.
    """
    COCO, COCOeval = _cocotools()
    images: dict[tuple[int, int], dict] = {}

    def image_id(scene_id: int, im_id: int, w: int, h: int) -> int:
        key = (int(scene_id), int(im_id))
        if key not in images:
            images[key] = {"id": len(images) + 1, "width": int(w), "height": int(h)}
        elif (images[key]["width"], images[key]["height"]) != (int(w), int(h)):
            raise ValueError(f"scene {scene_id} im {im_id}: masks of different sizes")
        return images[key]["id"]

    anns, cats = [], set()
    for g in gt_masks:
        rle = _as_rle(g.mask)
        h, w = rle["size"]
        iid = image_id(g.scene_id, g.im_id, w, h)
        mask = rle_to_mask(rle)
        area = int(mask.sum())
        if area == 0:
            continue
        ys, xs = np.nonzero(mask)
        bbox = [float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1)]
        anns.append({"id": len(anns) + 1, "image_id": iid, "category_id": int(g.obj_id), "segmentation": rle,
                     "area": area, "bbox": bbox, "iscrowd": 0})
        cats.add(int(g.obj_id))
    for scene_id, im_id, w, h in extra_images:
        image_id(scene_id, im_id, w, h)

    dets = []
    for p in predictions:
        key = (p.scene_id, p.im_id)
        if key not in images:
            continue
        rle = _as_rle(p.rle)
        if [images[key]["height"], images[key]["width"]] != rle["size"]:
            raise ValueError(f"prediction on scene {key[0]} im {key[1]} has mask size {rle['size']}, image is "
                             f"{[images[key]['height'], images[key]['width']]}")
        dets.append({"image_id": images[key]["id"], "category_id": p.obj_id, "score": p.score, "segmentation": rle})
        cats.add(p.obj_id)

    if not anns:
        stats = np.full(12, -1.0)
        return CocoScores(map=-1.0, ap50=-1.0, ap75=-1.0, stats=stats, n_gt=0, n_predictions=len(dets))
    if not dets:
        stats = np.zeros(12)
        return CocoScores(map=0.0, ap50=0.0, ap75=0.0, stats=stats, n_gt=len(anns), n_predictions=0)

    dataset = {
        "images": [dict(v) for v in images.values()],
        "annotations": anns,
        "categories": [{"id": c, "name": str(c)} for c in sorted(cats)],
    }
    with contextlib.redirect_stdout(StringIO()):
        coco_gt = COCO()
        coco_gt.dataset = dataset
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(dets)
        ev = COCOeval(coco_gt, coco_dt, iouType="segm")
        ev.params.imgIds = sorted(coco_gt.getImgIds())
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    stats = np.asarray(ev.stats, dtype=np.float64)
    return CocoScores(map=float(stats[0]), ap50=float(stats[1]), ap75=float(stats[2]), stats=stats,
                      n_gt=len(anns), n_predictions=len(dets))


def load_gt_masks(split_dir: str | Path, scene_id: int, im_ids: Iterable[int]) -> list[GtMask]:
    """GT visible masks (``mask_visib``) of the given images of one scene, one per GT instance."""
    from zeropose.bop.dataset import load_mask, load_scene_gt, mask_visib_path, scene_gt_path

    gts = load_scene_gt(scene_gt_path(split_dir, scene_id))
    out = []
    for im_id in im_ids:
        for gt_id, g in enumerate(gts[int(im_id)]):
            out.append(GtMask(int(scene_id), int(im_id), g["obj_id"], load_mask(mask_visib_path(split_dir, scene_id, im_id, gt_id))))
    return out

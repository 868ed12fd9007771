"""BOP evaluation: pose errors (VSD, MSSD, MSPD, ADD, ADI), BOP19 matching and average
recalls, results files (BOP19 CSV, COCO JSON), RLE masks, dataset readers, COCO mAP.

Names are imported lazily, so ``import zeropose.bop`` stays cheap.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "mask_to_rle": "rle",
    "rle_to_mask": "rle",
    "symmetry_transforms": "symmetries",
    "mssd": "errors",
    "mspd": "errors",
    "vsd": "errors",
    "vsd_from_poses": "errors",
    "add": "errors",
    "adi": "errors",
    "viewpoint_error_deg": "errors",
    "match_greedy": "matching",
    "match_object": "matching",
    "gt_valid_mask": "matching",
    "top_n_order": "matching",
    "GtInstance": "gt",
    "ImageGt": "gt",
    "image_gts_from_scene": "gt",
    "BopEvalConfig": "scores",
    "BopScores": "scores",
    "RecallBreakdown": "scores",
    "RecallCurve": "scores",
    "evaluate_poses": "scores",
    "PoseRow": "io",
    "SegmentationRow": "io",
    "write_bop_csv": "io",
    "read_bop_csv": "io",
    "write_coco_results": "io",
    "read_coco_results": "io",
    "Target": "dataset",
    "load_scene_camera": "dataset",
    "load_scene_gt": "dataset",
    "load_scene_gt_info": "dataset",
    "load_targets": "dataset",
    "load_models_info": "dataset",
    "load_split_gts": "dataset",
    "load_depth": "dataset",
    "rgb_path": "dataset",
    "depth_path": "dataset",
    "GtMask": "coco_eval",
    "CocoScores": "coco_eval",
    "evaluate_segmentation": "coco_eval",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'zeropose.bop' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"zeropose.bop.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(list(globals()) + __all__)

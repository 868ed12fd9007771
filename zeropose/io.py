"""Reading frames and parsing intrinsics from files (shared by the CLI, eval and benchmarks)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def read_rgb(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB from an image file."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def read_depth(path: str | Path) -> np.ndarray:
    """(H, W) depth in the file's units: a 16-bit PNG (uint16) or a .npy float array."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        return np.load(path, allow_pickle=False)
    import cv2

    d = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH)
    if d is None:
        raise ValueError(f"cannot read depth image {path}")
    return d


def parse_K(text: str) -> np.ndarray:
    """K (3, 3) from "fx,fy,cx,cy", 9 comma/space-separated values, or a JSON file path
    (a BOP ``scene_camera.json`` entry ``cam_K``, a ``{"fx":..}`` dict, or a 3x3 list)."""
    p = Path(text)
    if p.suffix == ".json" and p.exists():
        d = json.loads(p.read_text())
        if isinstance(d, dict) and "cam_K" not in d and len(d) and all(k.isdigit() for k in d):
            d = d[sorted(d, key=int)[0]]
        if isinstance(d, dict) and "cam_K" in d:
            return np.asarray(d["cam_K"], float).reshape(3, 3)
        if isinstance(d, dict) and "fx" in d:
            return np.array([[d["fx"], 0, d["cx"]], [0, d["fy"], d["cy"]], [0, 0, 1.0]])
        return np.asarray(d, float).reshape(3, 3)
    vals = [float(v) for v in text.replace(",", " ").split()]
    if len(vals) == 4:
        fx, fy, cx, cy = vals
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    if len(vals) == 9:
        return np.asarray(vals).reshape(3, 3)
    raise ValueError(f"K must be 4 values (fx,fy,cx,cy), 9 values or a JSON file, got {text!r}")


def result_to_json(result, include_masks: bool = True) -> dict:
    """A JSON-able dict of a :class:`~zeropose.pipeline.FrameResult` (RLE masks, R, t in mm)."""
    out = []
    for inst in result.instances:
        d = {
            "object_id": inst.object_id,
            "score": round(inst.score, 5),
            "discovery_score": round(inst.discovery_score, 5),
            "patch_score": round(inst.patch_score, 5),
            "visibility": round(inst.visibility, 5),
            "bbox": list(inst.bbox),
        }
        if include_masks:
            d["mask_rle"] = inst.rle()
        if inst.pose is not None:
            T = inst.pose.cam_from_model
            d.update(
                R=T[:3, :3].round(8).tolist(), t_mm=T[:3, 3].round(4).tolist(), cam_from_model=T.round(8).tolist(),
                depth_fit=round(inst.pose.depth_fit, 4), silhouette_fit=round(inst.pose.silhouette_fit, 4),
                mask_coverage=round(inst.pose.mask_coverage, 4), quality=round(inst.pose.quality, 4),
                chamfer_mm=round(inst.pose.chamfer_mm, 3),
                depth_fit_tol_mm=inst.pose.depth_fit_tol_mm, template_index=inst.pose.template_index,
                viewpoint_candidates=list(inst.pose.viewpoint_candidates),
            )
        else:
            d["pose"] = None
        out.append(d)
    t = result.timings
    return {
        "instances": out,
        "timings_s": {k: round(getattr(t, k), 4) for k in ("discovery", "proposals", "embedding", "orientation", "registration", "total")},
        "backends": result.backends,
        "num_proposals": result.num_proposals,
    }

"""An overlay image a person can check: masks, posed model points, axes and labels."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from zeropose.geometry.camera import project
from zeropose.geometry.transforms import apply_transform

_PALETTE = np.array(
    [[230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48], [145, 30, 180],
     [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 190]], dtype=np.uint8,
)


_FONT, _SCALE = cv2.FONT_HERSHEY_SIMPLEX, 0.45


def label_origin(text: str, bbox: Sequence[int], size: tuple[int, int]) -> tuple[int, int]:
    """Where ``text`` starts (x, y of its baseline) so that it sits just above ``bbox`` (x, y, w, h)
    and inside an image of ``size`` (W, H): shifted left at the right edge, and into the box's top
    where there is no room above it."""
    (tw, th), base = cv2.getTextSize(text, _FONT, _SCALE, 3)
    W, H = size
    x, y = int(bbox[0]), int(bbox[1])
    x = min(max(x, 0), max(W - tw - 1, 0))
    y = y - 4 if y - 4 - th >= 0 else min(y + th + 4, H - base - 1)
    return x, max(y, th)


def draw_overlay(frame: Any, result: Any, template_sets: Sequence[Any], alpha: float = 0.4,
                 names: Mapping[str, str] | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB: the frame with each instance's mask tinted, its model surface points
    drawn at the estimated pose, the model axes (x red, y green, z blue) and a label inside the
    image: the object's name (``names``: object id -> name; the id where none is given), score
    and depth fit."""
    names = names or {}
    img = frame.rgb.copy()
    by_id = {ts.object_id: ts for ts in template_sets}
    ids = sorted({inst.object_id for inst in result.instances})
    colour_of = {oid: _PALETTE[i % len(_PALETTE)] for i, oid in enumerate(ids)}
    H, W = img.shape[:2]
    K = frame.K
    for inst in result.instances:
        col = colour_of[inst.object_id].astype(np.float32)
        m = inst.mask
        img[m] = (img[m] * (1 - alpha) + col * alpha).astype(np.uint8)
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, contours, -1, tuple(int(c) for c in col), 1)
    labels = []
    for inst in result.instances:
        ts = by_id.get(inst.object_id)
        col = tuple(int(c) for c in colour_of[inst.object_id])
        label = f"{names.get(inst.object_id, inst.object_id)} {inst.score:.2f}"
        if inst.pose is not None and ts is not None:
            T = inst.pose.cam_from_model
            pts = apply_transform(T, ts.model_points.astype(np.float64))
            front = pts[:, 2] > 1
            uv = np.round(project(pts[front], K)).astype(int)
            ok = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
            uv = uv[ok][::2]
            img[uv[:, 1], uv[:, 0]] = (255, 255, 255)
            L = 0.5 * ts.diameter
            c = np.asarray(ts.info.center, dtype=np.float64)
            axes = np.array([c, c + [L, 0, 0], c + [0, L, 0], c + [0, 0, L]])
            ax_cam = apply_transform(T, axes)
            if (ax_cam[:, 2] > 1).all():
                a = np.round(project(ax_cam, K)).astype(int)
                for j, ac in zip((1, 2, 3), ((255, 0, 0), (0, 255, 0), (0, 0, 255))):
                    cv2.line(img, tuple(a[0]), tuple(a[j]), ac, 2)
            label += f" fit {inst.pose.depth_fit:.2f}"
        labels.append((label, label_origin(label, inst.bbox, (W, H)), col))
    for label, at, col in labels:  # last, so no instance's points or axes cross another's label
        cv2.putText(img, label, at, _FONT, _SCALE, (0, 0, 0), 3)
        cv2.putText(img, label, at, _FONT, _SCALE, col, 1)
    return img

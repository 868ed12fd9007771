"""Crop and embed a batch of proposals: a picklable task, run in the estimator or a worker.

A frame's proposals are cropped (:func:`zeropose.render.crop.crop_square`) and embedded by the
visual backend. With worker processes (:mod:`zeropose.pipeline.workers`) and a backend that
declares ``process_safe = True`` (pure, light to pickle: the weight-free ``handcrafted`` one),
the estimator splits them into a few :class:`EmbedTask` and runs those in the workers; each
crop's embedding does not depend on its batch, so the result is the same bits as in-process.
Neural backends hold weights on a device and stay in the estimator's process.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from zeropose.geometry.checks import check_shape
from zeropose.render.crop import Crop, crop_square, crop_square_box, mask_bounds
from zeropose.visual.base import VisualEmbeddings


@dataclass(frozen=True, eq=False)
class EmbedTask:
    """What one batch needs: the backend, the frame's rgb (H, W, 3) uint8 and the masks, each
    as its bounding box's part (h_i, w_i) bool with that box's top-left (x0, y0) in ``offsets``
    (a full-frame mask is ~300 KB, its box a few KB)."""

    backend: Any
    rgb: np.ndarray
    offsets: tuple[tuple[int, int], ...]
    boxes: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        check_shape("rgb", self.rgb, (None, None, 3))
        if len(self.offsets) != len(self.boxes):
            raise ValueError(f"need one offset per mask box, got {len(self.offsets)} offsets, {len(self.boxes)} boxes")

    @classmethod
    def from_masks(cls, backend: Any, rgb: np.ndarray, masks: Sequence[np.ndarray]) -> "EmbedTask":
        """A task of full-frame masks (H, W) bool (none may be empty)."""
        offsets, boxes = [], []
        for i, m in enumerate(masks):
            b = mask_bounds(m)
            if b is None:
                raise ValueError(f"mask {i} is empty")
            x0, y0, x1, y1 = b
            offsets.append((x0, y0))
            boxes.append(np.ascontiguousarray(m[y0:y1, x0:x1], dtype=bool))
        return cls(backend, rgb, tuple(offsets), tuple(boxes))


def _embed_crops(backend: Any, crops: Sequence[Crop]) -> VisualEmbeddings:
    S = backend.crop_size
    rgb = np.zeros((len(crops), S, S, 3), np.uint8)
    mask = np.zeros((len(crops), S, S), bool)
    for i, c in enumerate(crops):
        rgb[i], mask[i] = c.rgb, c.mask
    return backend.embed(rgb, mask)


def embed_masks(backend: Any, rgb: np.ndarray, masks: Sequence[np.ndarray]) -> VisualEmbeddings:
    """Crop ``rgb`` (H, W, 3) uint8 around each mask (H, W) bool the way templates are cropped
    and embed the crops with ``backend`` (B = len(masks) >= 0)."""
    return _embed_crops(backend, [crop_square(rgb, m, backend.crop_size) for m in masks])


def run_embed_task(task: EmbedTask) -> VisualEmbeddings:
    """The task's embeddings, in mask order (the same crops as :func:`embed_masks` of the
    frame-size masks, cut from the boxes directly)."""
    S = task.backend.crop_size
    return _embed_crops(task.backend, [crop_square_box(task.rgb, box, xy, S) for xy, box in zip(task.offsets, task.boxes)])


def concat_embeddings(parts: Sequence[VisualEmbeddings]) -> VisualEmbeddings:
    """One VisualEmbeddings of several batches, in order (at least one part)."""
    if len(parts) == 1:
        return parts[0]
    return VisualEmbeddings(
        image=np.concatenate([p.image for p in parts]),
        patches=np.concatenate([p.patches for p in parts]),
        patch_valid=np.concatenate([p.patch_valid for p in parts]),
    )

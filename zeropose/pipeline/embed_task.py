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
from zeropose.render.crop import crop_square, mask_bounds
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


def embed_masks(backend: Any, rgb: np.ndarray, masks: Sequence[np.ndarray]) -> VisualEmbeddings:
    """Crop ``rgb`` (H, W, 3) uint8 around each mask (H, W) bool the way templates are cropped
    and embed the crops with ``backend`` (B = len(masks) >= 0)."""
    S = backend.crop_size
    crops = np.zeros((len(masks), S, S, 3), np.uint8)
    cmask = np.zeros((len(masks), S, S), bool)
    for i, m in enumerate(masks):
        c = crop_square(rgb, m, S)
        crops[i], cmask[i] = c.rgb, c.mask
    return backend.embed(crops, cmask)


def run_embed_task(task: EmbedTask) -> VisualEmbeddings:
    """The task's embeddings, in mask order (the masks are rebuilt at frame size first)."""
    H, W = task.rgb.shape[:2]
    masks = []
    for (x0, y0), box in zip(task.offsets, task.boxes):
        m = np.zeros((H, W), bool)
        m[y0 : y0 + box.shape[0], x0 : x0 + box.shape[1]] = box
        masks.append(m)
    return embed_masks(task.backend, task.rgb, masks)


def concat_embeddings(parts: Sequence[VisualEmbeddings]) -> VisualEmbeddings:
    """One VisualEmbeddings of several batches, in order (at least one part)."""
    if len(parts) == 1:
        return parts[0]
    return VisualEmbeddings(
        image=np.concatenate([p.image for p in parts]),
        patches=np.concatenate([p.patches for p in parts]),
        patch_valid=np.concatenate([p.patch_valid for p in parts]),
    )

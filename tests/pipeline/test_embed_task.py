"""Crop-and-embed tasks: a task of bounding-box masks gives the bits of the full-frame masks."""

import numpy as np
import pytest

from zeropose.pipeline.embed_task import EmbedTask, concat_embeddings, embed_masks, run_embed_task
from zeropose.visual.handcrafted import HandcraftedBackend


def _frame_and_masks(seed: int, n: int = 5):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    masks = []
    for _ in range(n):
        m = np.zeros((120, 160), bool)
        y, x = rng.integers(0, 100), rng.integers(0, 140)
        m[y : y + rng.integers(5, 40), x : x + rng.integers(5, 50)] = True
        m[rng.integers(0, 120), rng.integers(0, 160)] = True  # a stray pixel: boxes of any shape
        masks.append(m)
    return rgb, masks


@pytest.mark.parametrize("seed", range(3))
def test_task_of_mask_boxes_gives_the_full_mask_bits(seed):
    backend = HandcraftedBackend()
    rgb, masks = _frame_and_masks(seed)
    want = embed_masks(backend, rgb, masks)
    task = EmbedTask.from_masks(backend, rgb, masks)
    assert sum(b.size for b in task.boxes) < sum(m.size for m in masks)
    got = run_embed_task(task)
    for k in ("image", "patches", "patch_valid"):
        assert np.array_equal(getattr(got, k), getattr(want, k))
    # split in two batches and joined again: the same bits (an embedding does not depend on its batch)
    halves = [run_embed_task(EmbedTask.from_masks(backend, rgb, masks[a:b])) for a, b in ((0, 2), (2, 5))]
    joined = concat_embeddings(halves)
    for k in ("image", "patches", "patch_valid"):
        assert np.array_equal(getattr(joined, k), getattr(want, k))


def test_bad_tasks_say_what_is_wrong():
    backend = HandcraftedBackend()
    rgb, masks = _frame_and_masks(0, 2)
    masks[1][:] = False
    with pytest.raises(ValueError, match="mask 1 is empty"):
        EmbedTask.from_masks(backend, rgb, masks)
    with pytest.raises(ValueError, match="one offset per mask box"):
        EmbedTask(backend, rgb, ((0, 0),), ())
    with pytest.raises(ValueError, match="rgb"):
        EmbedTask(backend, rgb[..., 0], (), ())

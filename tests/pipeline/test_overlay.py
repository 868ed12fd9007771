"""The overlay's labels: the object's name, kept inside the image."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from zeropose.pipeline.overlay import _FONT, _SCALE, label_origin


def _text_box(text: str, at: tuple[int, int]) -> tuple[int, int, int, int]:
    (tw, th), base = cv2.getTextSize(text, _FONT, _SCALE, 3)
    return at[0], at[1] - th, at[0] + tw, at[1] + base  # x0, y0, x1, y1


@pytest.mark.parametrize("seed", range(5))
def test_a_label_stays_inside_the_image_wherever_its_box_is(seed):
    rng = np.random.default_rng(seed)
    W, H = 640, 480
    for _ in range(200):
        text = "x" * int(rng.integers(1, 40)) + " 0.84 fit 0.81"
        w, h = (int(v) for v in rng.integers(1, 200, 2))
        bbox = (int(rng.integers(0, W - w + 1)), int(rng.integers(0, H - h + 1)), w, h)
        x0, y0, x1, y1 = _text_box(text, label_origin(text, bbox, (W, H)))
        assert 0 <= x0 and x1 < W and 0 <= y0 and y1 < H, (text, bbox)


def test_a_label_sits_just_above_its_box_where_there_is_room():
    text = "basket 0.64 fit 0.81"
    x0, y0, x1, y1 = _text_box(text, label_origin(text, (100, 200, 50, 60), (640, 480)))
    assert x0 == 100 and y1 <= 200 + 2 and y0 > 200 - 30  # just above the box's top edge
    # at the top edge: inside the box's top instead; at the right edge: shifted left, whole
    x0, y0, x1, y1 = _text_box(text, label_origin(text, (600, 0, 40, 60), (640, 480)))
    assert y0 >= 0 and x1 < 640 and x0 < 600

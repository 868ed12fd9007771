"""The segmenter on a real YCB-Video frame (sensor noise, holes, clutter) with a GT mask."""

import numpy as np
import pytest

from zeropose.discovery.nms import mask_iou
from zeropose.discovery.rgbd_segmenter import RGBDSegmenter

K_YCBV = np.array([[1066.778, 0.0, 312.9869], [0.0, 1067.487, 241.3109], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def sugar_box(real_data):
    cv2 = pytest.importorskip("cv2")
    folder = real_data / "ycbv-frames-no-gt" / "sugar_box"
    if not (folder / "rgb.png").is_file():
        pytest.skip(f"{folder} not found")
    rgb = cv2.cvtColor(cv2.imread(str(folder / "rgb.png"), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    depth = cv2.imread(str(folder / "depth.png"), cv2.IMREAD_UNCHANGED).astype(np.float32) * 0.1  # 0.1 mm -> mm
    gt = cv2.imread(str(folder / "mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    return rgb, depth, gt


def test_sugar_box_is_proposed(sugar_box):
    rgb, depth, gt = sugar_box
    props = RGBDSegmenter().propose(rgb, depth, K_YCBV)
    assert 5 <= len(props) <= 300
    masks = np.stack([p.mask for p in props])
    assert mask_iou(masks, gt[None]).max() >= 0.5

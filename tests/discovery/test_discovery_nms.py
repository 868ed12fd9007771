import numpy as np
import pytest

from zeropose.discovery.nms import mask_iou, mask_nms


def _row_mask(width: int, start: int, length: int) -> np.ndarray:
    m = np.zeros((1, width), dtype=bool)
    m[0, start : start + length] = True
    return m


def _brute_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros((len(a), len(b)))
    for i in range(len(a)):
        for j in range(len(b)):
            union = np.logical_or(a[i], b[j]).sum()
            out[i, j] = np.logical_and(a[i], b[j]).sum() / union if union else 0.0
    return out


def test_mask_iou_hand_computed():
    a = np.zeros((1, 6, 6), dtype=bool)
    b = np.zeros((1, 6, 6), dtype=bool)
    a[0, 0:4, 0:4] = True  # 16 px
    b[0, 0:4, 2:6] = True  # 16 px, overlap 4 x 2 = 8
    assert mask_iou(a, b)[0, 0] == pytest.approx(8 / 24)
    assert mask_iou(a, a)[0, 0] == pytest.approx(1.0)


@pytest.mark.parametrize("seed", range(4))
def test_mask_iou_matches_brute_force_and_is_symmetric(seed):
    rng = np.random.default_rng(seed)
    a = rng.random((5, 17, 13)) < rng.uniform(0.05, 0.6, size=(5, 1, 1))
    b = rng.random((7, 17, 13)) < rng.uniform(0.05, 0.6, size=(7, 1, 1))
    a[0] = False  # an empty mask
    iou_ab = mask_iou(a, b)
    assert iou_ab.shape == (5, 7)
    np.testing.assert_allclose(iou_ab, _brute_iou(a, b), atol=1e-12)
    np.testing.assert_allclose(mask_iou(b, a), iou_ab.T, atol=1e-12)
    self_iou = mask_iou(a, a)
    np.testing.assert_allclose(np.diag(self_iou)[1:], 1.0)
    assert self_iou[0, 0] == 0.0
    assert np.all((iou_ab >= 0) & (iou_ab <= 1))


def test_mask_iou_accepts_non_bool_and_empty_sets():
    a = np.zeros((2, 4, 4), dtype=np.uint8)
    a[0, :2] = 255
    a[1, 2:] = 1
    iou = mask_iou(a, a)
    np.testing.assert_allclose(iou, np.eye(2))
    assert mask_iou(a[:0], a).shape == (0, 2)


def test_mask_iou_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        mask_iou(np.zeros((4, 4), bool), np.zeros((1, 4, 4), bool))
    with pytest.raises(ValueError, match="share"):
        mask_iou(np.zeros((1, 4, 4), bool), np.zeros((1, 4, 5), bool))


def test_nms_suppresses_duplicates_and_keeps_the_higher_score():
    m = np.zeros((3, 10, 10), dtype=bool)
    m[0, 2:6, 2:6] = True
    m[1, 2:6, 2:6] = True  # exact duplicate of 0
    m[2, 7:10, 7:10] = True  # disjoint
    keep = mask_nms(m, np.array([0.5, 0.9, 0.1]))
    assert keep.tolist() == [1, 2]
    assert keep.dtype == np.int64


def test_nms_keeps_disjoint_masks_sorted_by_score():
    m = np.zeros((4, 4, 16), dtype=bool)
    for i in range(4):
        m[i, :, 4 * i : 4 * i + 4] = True
    scores = np.array([0.2, 0.8, 0.5, 0.9])
    assert mask_nms(m, scores).tolist() == [3, 1, 2, 0]


@pytest.mark.parametrize(
    ("start", "expected_iou", "kept"),
    [
        (6, 4 / 16, True),  # IoU exactly 0.25: not greater, so kept
        (5, 5 / 15, False),
        (7, 3 / 17, True),
    ],
)
def test_nms_threshold_boundary_is_strictly_greater(start, expected_iou, kept):
    masks = np.stack([_row_mask(20, 0, 10), _row_mask(20, start, 10)])
    assert mask_iou(masks[:1], masks[1:])[0, 0] == pytest.approx(expected_iou)
    keep = mask_nms(masks, np.array([1.0, 0.5]), iou_threshold=0.25)
    assert keep[0] == 0
    assert (1 in keep.tolist()) == kept


def test_nms_is_greedy_over_chains():
    # a overlaps b, b overlaps c, a and c are disjoint: a suppresses b, so c survives
    a, b, c = _row_mask(30, 0, 10), _row_mask(30, 5, 10), _row_mask(30, 12, 10)
    keep = mask_nms(np.stack([a, b, c]), np.array([0.9, 0.8, 0.7]))
    assert keep.tolist() == [0, 2]


@pytest.mark.parametrize("seed", range(3))
def test_nms_kept_masks_are_pairwise_below_threshold(seed):
    rng = np.random.default_rng(seed)
    masks = np.zeros((30, 40, 40), dtype=bool)
    for i in range(30):
        y, x = rng.integers(0, 30, size=2)
        hh, ww = rng.integers(4, 12, size=2)
        masks[i, y : y + hh, x : x + ww] = True
    scores = rng.random(30)
    keep = mask_nms(masks, scores, iou_threshold=0.25)
    iou = mask_iou(masks[keep], masks[keep])
    np.fill_diagonal(iou, 0)
    assert np.all(iou <= 0.25)
    assert np.all(np.diff(scores[keep]) <= 0)
    # every suppressed mask overlaps a kept, higher-scored mask by more than the threshold
    dropped = np.setdiff1d(np.arange(30), keep)
    cross = mask_iou(masks[dropped], masks[keep])
    for r, d in enumerate(dropped):
        assert np.any((cross[r] > 0.25) & (scores[keep] >= scores[d]))


def test_nms_validates_inputs():
    m = np.zeros((2, 4, 4), dtype=bool)
    assert mask_nms(m[:0], np.zeros(0)).shape == (0,)
    with pytest.raises(ValueError, match=r"\(3,\)"):
        mask_nms(m, np.zeros(3))
    with pytest.raises(ValueError, match="iou_threshold"):
        mask_nms(m, np.zeros(2), iou_threshold=1.5)
    with pytest.raises(ValueError, match="NaN"):
        mask_nms(m, np.array([0.1, np.nan]))

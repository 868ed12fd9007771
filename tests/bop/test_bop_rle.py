import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zeropose.bop.rle import mask_to_rle, rle_to_mask


@settings(max_examples=60, deadline=None, derandomize=True)
@given(h=st.integers(1, 40), w=st.integers(1, 40), seed=st.integers(0, 2**31 - 1), p=st.floats(0.0, 1.0))
def test_rle_round_trip_random_masks(h, w, seed, p):
    mask = np.random.default_rng(seed).random((h, w)) < p
    rle = mask_to_rle(mask)
    assert rle["size"] == [h, w]
    assert isinstance(rle["counts"], str)
    back = rle_to_mask(json.loads(json.dumps(rle)))
    assert back.dtype == bool
    assert back.shape == (h, w)
    assert np.array_equal(back, mask)


def test_rle_accepts_non_bool_and_bytes_counts():
    mask = np.zeros((6, 9), dtype=np.uint8)
    mask[2:5, 1:7] = 255
    rle = mask_to_rle(mask)
    assert np.array_equal(rle_to_mask(rle), mask > 0)
    as_bytes = {"size": rle["size"], "counts": rle["counts"].encode("ascii")}
    assert np.array_equal(rle_to_mask(as_bytes), mask > 0)


def test_uncompressed_counts_decode_column_major():
    # 3x2 mask, column-major runs: 1 off, 2 on, 1 off, 2 on.
    mask = rle_to_mask({"size": [3, 2], "counts": [1, 2, 1, 2]})
    assert np.array_equal(mask, np.array([[False, False], [True, True], [True, True]]))


def test_all_on_and_all_off():
    for mask in (np.ones((4, 5), bool), np.zeros((4, 5), bool)):
        assert np.array_equal(rle_to_mask(mask_to_rle(mask)), mask)


@pytest.mark.parametrize("bad", [np.zeros((3,), bool), np.zeros((2, 3, 4), bool)])
def test_mask_shape_is_checked(bad):
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        mask_to_rle(bad)


def test_bad_rle_raises():
    with pytest.raises(ValueError):
        rle_to_mask({"counts": "abc"})
    with pytest.raises(ValueError):
        rle_to_mask({"size": [2, 2], "counts": [1, 2]})

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zeropose.registration import chamfer_distance


def test_identical_clouds_have_zero_distance():
    pts = np.random.default_rng(0).normal(size=(500, 3))
    assert chamfer_distance(pts, pts) == 0.0
    assert chamfer_distance(pts, pts, one_sided=True) == 0.0


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 300), m=st.integers(1, 300))
def test_symmetric_and_non_negative(seed, n, m):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(n, 3)), rng.normal(size=(m, 3)) + 0.5
    d_ab, d_ba = chamfer_distance(a, b), chamfer_distance(b, a)
    assert d_ab == pytest.approx(d_ba, rel=1e-12)
    assert d_ab >= 0
    one_ab = chamfer_distance(a, b, one_sided=True)
    one_ba = chamfer_distance(b, a, one_sided=True)
    assert d_ab == pytest.approx(0.5 * (one_ab + one_ba), rel=1e-12)


def test_one_sided_is_zero_for_a_subset_but_not_the_reverse():
    b = np.random.default_rng(1).normal(size=(400, 3))
    a = b[:100]
    assert chamfer_distance(a, b, one_sided=True) == 0.0
    assert chamfer_distance(b, a, one_sided=True) > 0.0


def test_known_offset():
    a = np.zeros((1, 3))
    b = np.array([[3.0, 4.0, 0.0]])
    assert chamfer_distance(a, b) == pytest.approx(5.0)
    grid = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0), [0.0]), -1).reshape(-1, 3)
    shifted = grid + np.array([0.0, 0.0, 2.0])  # planes 2 apart: every nearest neighbour at 2
    assert chamfer_distance(grid, shifted) == pytest.approx(2.0)


def test_bad_inputs():
    with pytest.raises(ValueError, match=r"\(0, 3\)"):
        chamfer_distance(np.zeros((0, 3)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        chamfer_distance(np.zeros((4, 3)), np.zeros((4, 2)))

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zeropose.bop.matching import gt_valid_mask, match_greedy, match_object, top_n_order

INF = np.inf


def test_error_equal_to_threshold_is_not_a_match():
    errs = np.array([[0.1]])
    assert match_greedy(errs, 0.1).tolist() == [-1]
    assert match_greedy(errs, np.nextafter(0.1, 1.0)).tolist() == [0]


def test_lowest_error_gt_wins_and_each_gt_is_used_once():
    # est 0 is closest to gt 1; est 1 also fits gt 1 best but it is taken, so it gets gt 0.
    errs = np.array([[0.3, 0.1], [0.2, 0.05]])
    assert match_greedy(errs, 0.5).tolist() == [1, 0]
    # with a tighter threshold est 1 has nothing left
    assert match_greedy(errs, 0.25).tolist() == [1, 0]
    assert match_greedy(errs, 0.15).tolist() == [1, -1]


def test_invalid_gt_is_never_matched():
    errs = np.array([[0.01, 0.2]])
    assert match_greedy(errs, 0.5, np.array([False, True])).tolist() == [1]
    assert match_greedy(errs, 0.1, np.array([False, True])).tolist() == [-1]


def test_tie_goes_to_lower_gt_index():
    assert match_greedy(np.array([[0.2, 0.2]]), 0.5).tolist() == [0]


def test_no_gt_or_no_estimates():
    assert match_greedy(np.zeros((2, 0)), 0.5).tolist() == [-1, -1]
    assert match_greedy(np.zeros((0, 3)), 0.5).tolist() == []


def test_top_n_order_is_stable_for_ties():
    scores = np.array([0.5, 0.9, 0.5, 0.7, 0.9])
    assert top_n_order(scores, None).tolist() == [1, 4, 3, 0, 2]
    assert top_n_order(scores, 2).tolist() == [1, 4]
    assert top_n_order(scores, 0).tolist() == [1, 4, 3, 0, 2]


def test_match_object_keeps_only_top_n():
    # The wrong estimate has the higher score and takes the only slot.
    scores = np.array([0.2, 0.9])
    errs = np.array([[0.01], [INF]])
    m = match_object(scores, errs, np.array([0.1, 0.5]), np.array([True]), n_top=1)
    assert m.kept.tolist() == [1]
    assert not m.gt_matched.any()
    # with two slots the correct one is considered too
    m2 = match_object(scores, errs, np.array([0.1, 0.5]), np.array([True]), n_top=2)
    assert m2.gt_matched.all()
    assert m2.matched_gt.tolist() == [[-1, 0], [-1, 0]]


def test_gt_valid_mask_bop19():
    obj = np.array([1, 1, 2, 3])
    vis = np.array([0.5, 0.05, 0.1, 0.9])
    assert gt_valid_mask(obj, vis, {1: 1, 2: 1}).tolist() == [True, False, True, False]
    # toolkit alternative: the inst_count most visible instances of each target object
    assert gt_valid_mask(obj, vis, {1: 1, 2: 1}, visib_gt_min=-1).tolist() == [True, False, True, False]
    assert gt_valid_mask(obj, vis, {1: 2}, visib_gt_min=-1).tolist() == [True, True, False, False]


@settings(max_examples=80, deadline=None, derandomize=True)
@given(
    n_est=st.integers(0, 6),
    n_gt=st.integers(0, 5),
    seed=st.integers(0, 10**6),
    th=st.floats(0.01, 1.0),
)
def test_match_properties(n_est, n_gt, seed, th):
    rng = np.random.default_rng(seed)
    errs = rng.random((n_est, n_gt))
    valid = rng.random(n_gt) < 0.7
    m = match_greedy(errs, th, valid)
    used = m[m >= 0]
    assert len(set(used.tolist())) == len(used)  # each GT at most once
    assert len(used) <= min(n_est, int(valid.sum()))
    for e, g in enumerate(m):
        if g >= 0:
            assert valid[g] and errs[e, g] < th
            # nothing better was free when e chose
            taken_before = set(m[:e][m[:e] >= 0].tolist())
            free = [j for j in range(n_gt) if valid[j] and j not in taken_before]
            assert errs[e, g] == min(errs[e, j] for j in free)
        else:
            taken_before = set(m[:e][m[:e] >= 0].tolist())
            assert all(errs[e, j] >= th for j in range(n_gt) if valid[j] and j not in taken_before)


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="gt_valid"):
        match_greedy(np.zeros((2, 3)), 0.5, np.ones(2, bool))
    with pytest.raises(ValueError, match="errors"):
        match_object(np.zeros(2), np.zeros((3, 1)), np.array([0.5]), np.ones(1, bool), None)

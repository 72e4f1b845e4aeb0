"""Eq 34-35 (AP), Kendall's tau, first-pick safety and the paired bootstrap (order_metrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasp_fce_evaluator.order_metrics import (
    average_precision,
    correct_count,
    first_pick_safe,
    first_pick_safety,
    kendall_tau,
    paired_bootstrap,
)


def test_correct_count_counts_equal_positions_only():
    assert correct_count([1, 2, 3, 4], [1, 3, 2, 4]) == 2
    assert correct_count([4, 3, 2, 1], [1, 2, 3, 4]) == 0
    with pytest.raises(ValueError, match="not permutations"):
        correct_count([1, 2], [1, 3])
    with pytest.raises(ValueError, match="not permutations"):
        correct_count([1, 1, 2], [1, 2, 2])


def test_average_precision_pools_clusters_over_evaluations():
    # 2 of 4 right plus 3 of 3 right: AP = 5 / 7 (pooled, not the mean of 0.5 and 1.0)
    ap = average_precision([[1, 2, 3, 4], [7, 8, 9]], [[1, 3, 2, 4], [7, 8, 9]])
    assert ap == pytest.approx(5 / 7)
    assert math.isnan(average_precision([], []))


def test_kendall_tau_extremes_and_one_swap():
    assert kendall_tau([4, 3, 2, 1], [1, 2, 3, 4]) == -1.0
    assert kendall_tau([1, 2, 3, 4], [1, 2, 3, 4]) == 1.0
    assert kendall_tau([2, 1, 3], [1, 2, 3]) == pytest.approx(1 / 3)   # 2 of 3 pairs concordant
    assert kendall_tau([5], [5]) == 1.0


def test_first_pick_safety_counts_only_evaluations_with_a_clean_pick():
    assert first_pick_safe([3, 1], {3}) is True
    assert first_pick_safe([1, 3], {3}) is False
    assert first_pick_safe([1, 3], set()) is None
    # three evaluations: safe, unsafe, no clean pick (not counted) -> 1/2
    assert first_pick_safety([[3, 1], [1, 3], [2]], [{3}, {3}, set()]) == 0.5
    assert math.isnan(first_pick_safety([[1]], [set()]))


def test_paired_bootstrap_difference_and_interval():
    rng = np.random.default_rng(3)
    n = rng.integers(3, 9, size=60).astype(float)
    a = np.minimum(n, rng.integers(0, 6, size=60))
    b = np.minimum(n, rng.integers(0, 3, size=60))
    d, lo, hi = paired_bootstrap(a, b, n, resamples=3000, seed=1)
    assert d == pytest.approx((a.sum() - b.sum()) / n.sum())
    assert lo < d < hi
    assert paired_bootstrap(a, a, n) == (0.0, 0.0, 0.0)     # a method against itself: no spread
    # strictly better in every evaluation: the whole interval is above zero
    d, lo, hi = paired_bootstrap(n, np.zeros(60), n)
    assert d == 1.0 and lo == 1.0 and hi == 1.0

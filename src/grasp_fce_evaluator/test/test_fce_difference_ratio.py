"""Eq 31-33 reproduce Table 5, group 1, from Table 1's absolute values."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from grasp_fce_evaluator.difference_ratio import difference_ratio, difference_ratios

TABLE5_GROUP1 = {
    "e21": 1.344, "e22": 1.071, "e23": 1.180, "e24": 0.222, "e25": 0.290, "e26": 0.377, "e27": 0.102,
    "e28": 0.667, "e29": 0.498, "x210": 2.057, "y210": 1.672, "z210": 2.511, "e210": 2.080,
    "x211": 2.516, "y211": 3.700, "z211": 1.257, "theta211": 1.942, "e211": 2.354,
}
ROUNDED = ("x210", "y210", "z210", "e210")


def test_table5_group1_unrounded_factors(table1):
    ratios = difference_ratios(table1["absolute"], table1["leaves"])
    for name, published in TABLE5_GROUP1.items():
        if name not in ROUNDED:
            assert ratios[name] == pytest.approx(published, abs=6e-4), name


def test_table5_group1_rounded_direction_components_within_rounding(table1):
    """The direction components are printed to two decimals; the published ratio must lie in the
    range the ratio takes over all values that round to the printed ones."""
    leaves = table1["leaves"]
    for name in ("x210", "y210", "z210"):
        column = table1["absolute"][:, leaves.index(name)]
        hi, lo = column.max(), column.min()
        shifts = itertools.product((-0.005, 0.005), repeat=2)
        corners = [difference_ratio(np.array([hi + dh, lo + dl])) for dh, dl in shifts]
        assert min(corners) - 5e-4 <= TABLE5_GROUP1[name] <= max(corners) + 5e-4, name
    ratios = difference_ratios(table1["absolute"], leaves)
    assert ratios["e210"] == pytest.approx(np.mean([ratios["x210"], ratios["y210"], ratios["z210"]]))
    assert ratios["x210"] == pytest.approx(2.057, abs=0.01)
    assert ratios["y210"] == pytest.approx(1.672, abs=0.01)


def test_zero_maximum():
    assert difference_ratio(np.array([0.0, -1.0])) == float("inf")
    assert difference_ratio(np.array([0.0, 0.0])) == 0.0

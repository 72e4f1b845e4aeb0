"""pile_order.lying_on: the region higher along a shared border lies on the other; apart or level: nothing."""

from __future__ import annotations

import numpy as np

from grasp_fce_perception.pile_order import lying_on


def _two_regions(h_left: float, h_right: float, gap: int = 0):
    labels = np.zeros((80, 160), np.int32)
    labels[10:70, 10:80] = 1
    labels[10:70, 80 + gap:150] = 2
    heights = np.where(labels == 1, h_left, np.where(labels == 2, h_right, 0.0)).astype(np.float32)
    return labels, heights


def test_the_higher_side_of_the_border_lies_on_the_other():
    labels, heights = _two_regions(40.0, 70.0)
    assert lying_on(labels, heights, [1, 2], band_px=4, min_step_mm=5.0) == {1: {2}, 2: set()}
    labels, heights = _two_regions(90.0, 70.0)
    assert lying_on(labels, heights, [1, 2], band_px=4, min_step_mm=5.0) == {1: set(), 2: {1}}


def test_only_the_border_counts_not_the_whole_region():
    """Region 1 is high far from the border (a tall cluster's far side) but level with 2 at it: nothing."""
    labels, heights = _two_regions(50.0, 50.0)
    heights[10:70, 10:40] = 120.0
    assert lying_on(labels, heights, [1, 2], band_px=4, min_step_mm=5.0) == {1: set(), 2: set()}


def test_level_apart_unmatched_or_unlisted_regions_give_nothing():
    labels, heights = _two_regions(50.0, 53.0)                       # 3 mm: below the step
    assert lying_on(labels, heights, [1, 2], band_px=4, min_step_mm=5.0) == {1: set(), 2: set()}
    labels, heights = _two_regions(40.0, 70.0, gap=12)                # 12 px apart, band 4 px
    assert lying_on(labels, heights, [1, 2], band_px=4, min_step_mm=5.0) == {1: set(), 2: set()}
    labels, heights = _two_regions(40.0, 70.0)
    heights[labels == 2] = np.nan                                     # no stereo match on one side
    assert lying_on(labels, heights, [1, 2], band_px=4, min_step_mm=5.0) == {1: set(), 2: set()}
    labels, heights = _two_regions(40.0, 70.0)
    assert lying_on(labels, heights, [1], band_px=4, min_step_mm=5.0) == {1: set()}   # 2 not published

"""e24 from stereo (stereo_occlusion.py): the share of the outline a higher neighbour covers."""

import math

import numpy as np
import pytest

from grasp_fce_perception.stereo_occlusion import covered_ring_share, e24_stereo


def _two_discs(h_left: float, h_right: float) -> tuple[np.ndarray, np.ndarray]:
    """Two touching discs (labels 1 left, 2 right) of radius 40 px at the given heights (mm)."""
    vv, uu = np.mgrid[0:200, 0:300]
    labels = np.zeros((200, 300), np.int32)
    labels[(uu - 100) ** 2 + (vv - 100) ** 2 <= 40 ** 2] = 1
    labels[((uu - 178) ** 2 + (vv - 100) ** 2 <= 40 ** 2) & (labels == 0)] = 2
    heights = np.where(labels == 1, h_left, np.where(labels == 2, h_right, 0.0)).astype(np.float32)
    return labels, heights


def test_a_higher_neighbour_covers_part_of_the_ring_and_a_lower_one_none():
    labels, heights = _two_discs(40.0, 90.0)          # the right disc lies 50 mm higher
    under = covered_ring_share(labels, 1, heights, ring_px=4, min_step_mm=15.0)
    over = covered_ring_share(labels, 2, heights, ring_px=4, min_step_mm=15.0)
    assert 0.05 < under < 0.5                         # only where the discs touch
    assert over == 0.0                                # the lower neighbour never covers the upper one
    assert e24_stereo(labels, 1, heights, 4, 15.0) == pytest.approx(100.0 * (1.0 - under))
    assert e24_stereo(labels, 2, heights, 4, 15.0) == 100.0


def test_equal_heights_and_small_steps_are_not_occlusion():
    labels, heights = _two_discs(50.0, 60.0)          # 10 mm apart: below the 15 mm step
    assert covered_ring_share(labels, 1, heights, 4, 15.0) == 0.0
    assert covered_ring_share(labels, 1, heights, 4, 5.0) > 0.05   # the step is the threshold


def test_unmatched_heights_never_count_as_higher_and_a_missing_label_is_nan():
    labels, heights = _two_discs(40.0, 90.0)
    heights[labels == 2] = np.nan
    assert covered_ring_share(labels, 1, heights, 4, 15.0) == 0.0
    assert math.isnan(covered_ring_share(labels, 7, heights, 4, 15.0))
    assert math.isnan(e24_stereo(labels, 7, heights, 4, 15.0))


def test_the_bounding_box_gives_the_same_share_as_the_whole_frame():
    labels, heights = _two_discs(40.0, 90.0)
    vs, us = np.nonzero(labels == 1)
    box = (int(us.min()), int(vs.min()), int(np.ptp(us)) + 1, int(np.ptp(vs)) + 1)
    assert covered_ring_share(labels, 1, heights, 4, 15.0, box) == covered_ring_share(labels, 1, heights, 4, 15.0)

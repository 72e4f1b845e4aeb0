"""A stalk lying over the very region its foot enters (the top cluster merged with the one under it).

foot_region takes such a run only when it rises far above the berries beside it, and picks as its
foot the end whose continuation lies at the run's height; stalk_from_run makes the region's stalk
from it (docs/perception.md, "Eighth round")."""

import numpy as np

from grasp_fce_perception.overlying_stalks import OverlyingStalk, foot_region, stalk_from_run


def _scene():
    """One region (label 1, 120 x 100 px): lower berries at 50 mm, the top cluster's body (x >= 80)
    at 86 mm; a run over the lower berries from its tip (20, 50) to its foot (70, 50) at 82-86 mm."""
    labels = np.zeros((140, 160), np.int32)
    labels[20:120, 10:130] = 1
    heights = np.full(labels.shape, np.nan, np.float32)
    heights[labels == 1] = 50.0
    heights[20:120, 80:130] = 86.0
    us = np.arange(20, 71)
    pixels = np.column_stack([np.concatenate([us, us, us]),
                              np.concatenate([np.full_like(us, 69), np.full_like(us, 70), np.full_like(us, 71)])])
    poly = np.array([[20.0, 70.0], [45.0, 70.0], [70.0, 70.0]])
    return labels, heights, pixels, poly


def _run(rise_mm, poly, pixels):
    return OverlyingStalk(p0=poly[0].copy(), p1=poly[-1].copy(), pixels=pixels.astype(np.int32), height_mm=84.0,
                          rise_mm=rise_mm, ends_height_mm=(82.0, 86.0), polyline=poly)


def test_a_run_over_its_own_region_is_refused_unless_it_rises_far_enough():
    labels, heights, pixels, poly = _scene()
    run = _run(34.0, poly, pixels)
    assert foot_region(run, labels, {1}, heights, 10.0) is None                     # rule off (default)
    assert foot_region(run, labels, {1}, heights, 10.0, own_region_min_rise_mm=40.0) is None
    assert foot_region(_run(15.0, poly, pixels), labels, {1}, heights, 10.0, own_region_min_rise_mm=20.0) is None


def test_the_foot_is_the_end_that_continues_at_the_runs_height():
    labels, heights, pixels, poly = _scene()
    assert foot_region(_run(34.0, poly, pixels), labels, {1}, heights, 10.0, own_region_min_rise_mm=20.0) == (1, 1)
    # the same run drawn the other way round: the foot is still the end next to the high body
    rev = poly[::-1].copy()
    run = OverlyingStalk(p0=rev[0].copy(), p1=rev[-1].copy(), pixels=pixels.astype(np.int32), height_mm=84.0,
                         rise_mm=34.0, ends_height_mm=(86.0, 82.0), polyline=rev)
    assert foot_region(run, labels, {1}, heights, 10.0, own_region_min_rise_mm=20.0) == (1, 0)


def test_stalk_from_run_puts_b_at_the_foot_and_takes_the_run_out_of_the_body():
    labels, _heights, pixels, poly = _scene()
    box = (10, 20, 120, 100)
    mask = labels[20:120, 10:130] == 1
    st = stalk_from_run(mask, box, _run(34.0, poly, pixels), 1, max_width_px=8.0)
    np.testing.assert_allclose(st.p_b, [70.0, 70.0])
    np.testing.assert_allclose(st.p_a, [20.0, 70.0])
    np.testing.assert_allclose(st.direction, [-1.0, 0.0])
    assert st.width_px == 153 / 50.0                   # 153 run pixels over 50 px of run
    assert not st.has_node
    assert st.body_mask.shape == mask.shape
    assert st.body_mask.sum() == mask.sum() - 153
    assert not st.body_mask[70 - 20, 45 - 10]         # a run pixel is no body pixel
    np.testing.assert_allclose(np.linalg.norm(st.p_b1 - st.p_b2), st.width_px)

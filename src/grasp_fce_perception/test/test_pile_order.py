"""pile_order.lying_on: the region higher along a shared border lies on the other; apart or level: nothing."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from grasp_fce_perception.pile_order import lying_on, stalk_over

CONFIG = Path(__file__).resolve().parents[3] / "config"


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


def test_region_step_a_small_border_step_with_a_higher_body_lies_on_the_other():
    """pile_order.region_step_mm: region 2 is 2 mm higher at the border (under the 5 mm step) and its
    body 25 mm higher: with region_step_mm 12 it lies on 1, with 0 (the default) or 30 (above the rise)
    nothing. A higher body with the border step the other way round names nothing."""
    labels, heights = _two_regions(50.0, 52.0)
    heights[10:70, 100:150] = 75.0                                    # 2's far side: its body is higher
    assert lying_on(labels, heights, [1, 2], band_px=4, min_step_mm=5.0) == {1: set(), 2: set()}
    assert lying_on(labels, heights, [1, 2], band_px=4, min_step_mm=5.0, region_step_mm=12.0) == {1: {2}, 2: set()}
    assert lying_on(labels, heights, [1, 2], band_px=4, min_step_mm=5.0, region_step_mm=30.0) == {1: set(), 2: set()}
    labels, heights = _two_regions(52.0, 50.0)                        # 1 higher at the border, 2's body higher
    heights[10:70, 100:150] = 75.0
    assert lying_on(labels, heights, [1, 2], band_px=4, min_step_mm=5.0, region_step_mm=12.0) == {1: set(), 2: set()}


def _observation(oid: int, centre: tuple[float, float], lying_on_it: tuple[int, ...] = ()):
    from grasp_fce_perception.pipeline import ClusterObservation

    u, v = centre
    contour = np.array([[u - 20, v - 20], [u + 20, v - 20], [u + 20, v + 20], [u - 20, v + 20]], np.int32)
    p = np.zeros(3)
    return ClusterObservation(id=oid, values=np.zeros(16), grasp_point=p, grasp_yaw=0.0, stalk_a=p, stalk_b=p,
                              stalk_e=p, has_node=False, category=1, centroid_px=np.array(centre),
                              bbox=(int(u - 20), int(v - 20), 40, 40), contour=contour, berry_count=0,
                              berry_centres_px=np.zeros((0, 2)), visible_area_px=1600.0,
                              stalk_a_px=np.array([u, v - 18.0]), stalk_b_px=np.array([u, v - 10.0]),
                              depth_source="stalk", lying_on_it=lying_on_it)


def test_the_debug_image_draws_an_arrow_from_the_upper_cluster_to_the_one_it_lies_on():
    from grasp_fce_perception.debug_drawing import annotate
    from grasp_fce_perception.pipeline import PipelineResult

    base = np.full((200, 320, 3), 90, np.uint8)
    labels = np.zeros((200, 320), np.int32)

    def drawn(on: tuple[int, ...]) -> np.ndarray:
        obs = [_observation(1, (60.0, 100.0), on), _observation(2, (260.0, 100.0))]
        return annotate(base, PipelineResult(observations=obs, rejected=[], labels=labels, timings={}))

    with_arrow, without = drawn((2,)), drawn(())
    mid = with_arrow[98:103, 150:170].reshape(-1, 3)
    assert any(tuple(px) == (255, 140, 0) for px in mid)          # the arrow 2 -> 1 crosses the gap
    assert (without[98:103, 150:170] == 90).all()                  # nothing there without the relation


def test_a_region_that_is_not_published_lying_on_a_cluster_is_counted_not_named():
    """Region 2 (not published: say its stalk is hidden) lies on 1, and 3 (published) lies on 2: cluster 1
    names no published cluster but counts one unpublished region on it; 3 carries nothing."""
    from grasp_fce_perception.pipeline import PerceptionConfig, _Scale, _with_pile_order
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel

    labels = np.zeros((80, 240), np.int32)
    labels[10:70, 10:80], labels[10:70, 80:150], labels[10:70, 150:230] = 1, 2, 3
    heights = np.select([labels == 1, labels == 2, labels == 3], [40.0, 70.0, 100.0], 0.0).astype(np.float32)
    obs = [replace(_observation(1, (45.0, 40.0)), region_label=1), replace(_observation(2, (190.0, 40.0)),
                                                                          region_label=3)]
    scale = _Scale(StereoCameraModel.load(CONFIG / "camera.yaml"))
    cfg = replace(PerceptionConfig(), pile_order_shoulder_rise_mm=0.0)    # the border relation alone
    out = {o.id: o for o in _with_pile_order(obs, labels, heights, cfg, scale, [1, 2, 3])}
    assert (out[1].lying_on_it, out[1].unpublished_lying_on_it) == ((), 1)
    assert (out[2].lying_on_it, out[2].unpublished_lying_on_it) == ((), 0)
    labels[labels == 2] = 0                    # without region 2, 3 and 1 lie apart: nothing on 1
    out = {o.id: o for o in _with_pile_order(obs, labels, heights, cfg, scale, [1, 3])}
    assert out[1].unpublished_lying_on_it == 0


def test_shoulder_rise_sees_a_surface_raised_over_the_foot_away_from_the_stalk_only():
    """pile_order.shoulder_rise_mm: the 90th percentile of the heights round B (away from A) minus B's height."""
    from grasp_fce_perception.pile_order import shoulder_rise_mm

    heights = np.full((100, 100), 40.0, np.float32)
    b, a = np.array([50.0, 50.0]), np.array([50.0, 10.0])          # the stalk runs up from B to A
    assert shoulder_rise_mm(heights, b, a, 40.0, 20.0) == pytest.approx(0.0)
    over_foot = heights.copy()
    over_foot[52:75, 35:65] = 95.0                                  # berries of another cluster below B
    assert shoulder_rise_mm(over_foot, b, a, 40.0, 20.0) == pytest.approx(55.0)
    on_stalk_side = heights.copy()
    on_stalk_side[30:47, 35:65] = 95.0                              # as high, but along the stalk
    assert shoulder_rise_mm(on_stalk_side, b, a, 40.0, 20.0) == pytest.approx(0.0)
    far = heights.copy()
    far[75:100, :] = 95.0                                           # beyond the radius
    assert shoulder_rise_mm(far, b, a, 40.0, 20.0) == pytest.approx(0.0)
    assert shoulder_rise_mm(np.full((100, 100), np.nan, np.float32), b, a, 40.0, 20.0) == float("-inf")
    assert shoulder_rise_mm(heights, np.array([500.0, 500.0]), a, 40.0, 20.0) == float("-inf")   # off the image


def test_a_raised_shoulder_counts_one_more_unseen_cluster_on_the_target_when_switched_on():
    """With pile_order.shoulder_rise_mm > 0, a cluster whose foot has a surface that much higher beside it
    carries one more unpublished cluster lying on it (the robot takes it after those nothing lies on);
    0 leaves the counts alone."""
    from grasp_fce_perception.pipeline import PerceptionConfig, _Scale, _with_pile_order
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel

    labels = np.zeros((80, 240), np.int32)
    labels[10:70, 10:110], labels[10:70, 130:230] = 1, 2                 # apart: no border relation
    heights = np.where(labels > 0, 40.0, 0.0).astype(np.float32)
    heights[45:70, 30:90] = 100.0                                          # raised under cluster 1's foot
    b = np.array([0.0, 0.0, 0.040])
    obs = [replace(_observation(1, (60.0, 40.0)), region_label=1, stalk_b=b), replace(_observation(2, (180.0, 40.0)),
                                                                                      region_label=2, stalk_b=b)]
    scale = _Scale(StereoCameraModel.load(CONFIG / "camera.yaml"))

    def counts(rise_mm: float) -> dict[int, int]:
        cfg = replace(PerceptionConfig(), pile_order_shoulder_rise_mm=rise_mm)
        return {o.id: o.unpublished_lying_on_it for o in _with_pile_order(obs, labels, heights, cfg, scale, [1, 2])}

    assert counts(0.0) == {1: 0, 2: 0}
    assert counts(40.0) == {1: 1, 2: 0}
    high = counts(70.0)
    assert high == {1: 0, 2: 0}                                            # the 60 mm rise is under 70


def test_the_pile_order_parameters_reach_the_pipeline_config():
    """Each declared pile_order.* parameter, set to another valid value, arrives in PerceptionConfig
    (a dropped one would be accepted by the node and bench_line --set and then ignored)."""
    from grasp_fce_perception.perception_params import perception_config

    for name, field_name, value in (("pile_order.min_step_mm", "pile_order_step_mm", 7.5),
                                    ("pile_order.band_mm", "pile_order_band_mm", 4.5),
                                    ("pile_order.region_step_mm", "pile_order_region_step_mm", 12.0),
                                    ("pile_order.shoulder_rise_mm", "pile_order_shoulder_rise_mm", 45.0),
                                    ("pile_order.shoulder_radius_mm", "pile_order_shoulder_radius_mm", 30.0),
                                    ("pile_order.stalk_over_share", "pile_order_stalk_over_share", 0.4),
                                    ("pile_order.stalk_over_min_height_mm", "pile_order_stalk_over_min_height_mm",
                                     15.0)):
        assert getattr(perception_config({name: value}), field_name) == value, name


def _stalk_scene():
    """Region 1 (a cluster, its foot B at the right edge of it) and region 2 to its right; cluster 1's
    stalk runs right from B at (60, 40) to A at (160, 40): over region 2 (rows 20-60, columns 90-140)."""
    labels = np.zeros((80, 200), np.int32)
    labels[20:60, 10:60] = 1
    labels[20:60, 90:140] = 2
    labels[38:43, 60:161] = 1                         # the stalk itself, part of its own region
    return labels, np.array([160.0, 40.0]), np.array([60.0, 40.0])


def test_a_stalk_over_another_region_is_found_and_one_beside_or_on_the_belt_is_not():
    labels, a, b = _stalk_scene()
    args = dict(side_px=(4.0, 10.0), foot_px=10.0, min_height_mm=10.0)
    # 50 of the 90 chord points past the foot have region 2 on both sides: over it at a share up to 0.55
    assert stalk_over(labels, 1, a, b, 40.0, 40.0, min_share=0.5, **args) == {2}
    assert stalk_over(labels, 1, a, b, 40.0, 40.0, min_share=0.6, **args) == set()
    assert stalk_over(labels, 1, a, b, 5.0, 5.0, min_share=0.5, **args) == set()       # on the belt: too low
    assert stalk_over(labels, 1, a, b, 40.0, 40.0, min_share=0.0, **args) == set()     # off
    beside = labels.copy()
    beside[20:38, :] = np.where(beside[20:38, :] == 2, 0, beside[20:38, :])          # region 2 below the stalk only
    assert stalk_over(beside, 1, a, b, 40.0, 40.0, min_share=0.2, **args) == set()
    between = labels.copy()
    between[20:38, 90:140] = 3                                                         # another region above it
    assert stalk_over(between, 1, a, b, 40.0, 40.0, min_share=0.2, **args) == set()
    # the stalk's own region on both sides does not count, nor a chord no longer than its foot
    assert stalk_over(labels, 2, a, b, 40.0, 40.0, min_share=0.1, **args) == set()
    assert stalk_over(labels, 1, b + np.array([5.0, 0.0]), b, 40.0, 40.0, min_share=0.1, **args) == set()


def test_a_published_cluster_whose_stalk_lies_over_another_lies_on_it_when_switched_on():
    """With pile_order.stalk_over_share > 0, cluster 1 (its stalk over cluster 2) is named lying on 2,
    so the robot takes 1 first; 0 leaves lying_on_it to the border test (level here: nothing)."""
    from grasp_fce_perception.pipeline import PerceptionConfig, _Scale, _with_pile_order
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel

    labels, a, b = _stalk_scene()
    heights = np.where(labels > 0, 40.0, 0.0).astype(np.float32)
    high = np.array([0.0, 0.0, 0.040])
    obs = [replace(_observation(1, (35.0, 40.0)), region_label=1, stalk_a_px=a, stalk_b_px=b, stalk_a=high,
                   stalk_b=high),
           replace(_observation(2, (115.0, 40.0)), region_label=2)]
    scale = _Scale(StereoCameraModel.load(CONFIG / "camera.yaml"))
    cfg = replace(PerceptionConfig(), pile_order_shoulder_rise_mm=0.0)

    def named(share: float) -> dict[int, tuple[int, ...]]:
        out = _with_pile_order(obs, labels, heights, replace(cfg, pile_order_stalk_over_share=share), scale, [1, 2])
        return {o.id: o.lying_on_it for o in out}

    assert named(0.0) == {1: (), 2: ()}
    assert named(0.25) == {1: (), 2: (1,)}
    with pytest.raises(ValueError, match="pile_order_stalk_over_share"):
        replace(PerceptionConfig(), pile_order_stalk_over_share=1.5).validate()

"""Per-stalk split (stalk_split.py) on small synthetic masks and height maps with known answers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from grasp_fce_perception.perception_params import check_params, perception_config
from grasp_fce_perception.pipeline import PerceptionConfig
from grasp_fce_perception.stalk_detection import StalkConfig, detect_stalk, stalk_candidates, stalk_feet
from grasp_fce_perception.stalk_split import (
    StalkSplitConfig,
    distinct_stalks,
    geodesic_voronoi,
    height_barrier,
    split_by_stalk_seeds,
)

STALK = StalkConfig(max_width_px=14.0, min_length_px=12.0)


def _disc(shape: tuple[int, int], centre: tuple[int, int], r: int) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    cv2.circle(m, centre, r, 1, -1)
    return m.astype(bool)


def _stalk(shape: tuple[int, int], p0: tuple[int, int], p1: tuple[int, int], w: int = 5) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    cv2.line(m, p0, p1, 1, w)
    return m.astype(bool)


def _pile() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A big flat cluster (disc r=70) and a small one lying on it (r=45, 40 mm higher), one stalk each.

    The small cluster's stalk foot is much nearer the big cluster's centre than the big
    cluster's own foot, so the straight-line bisector between the feet cuts the big cluster.
    """
    shape = (260, 360)
    big = _disc(shape, (150, 130), 70)
    small = _disc(shape, (235, 130), 45)
    s_big = _stalk(shape, (80, 130), (40, 130))          # leaves the big one to the left
    s_small = _stalk(shape, (235, 85), (235, 40))        # leaves the small one upwards
    mask = big | small | s_big | s_small
    height = np.where(small | s_small, 70.0, 30.0).astype(np.float32)
    height[~mask] = np.nan
    return mask, height, big & ~small, small


def test_candidates_give_foot_and_direction_into_the_body() -> None:
    mask, _, _, _ = _pile()
    cands = stalk_candidates(mask, STALK)
    assert len(cands) == 2
    left = min(cands, key=lambda c: c.foot[0])
    up = max(cands, key=lambda c: c.foot[0])
    assert left.inward @ np.array([1.0, 0.0]) > 0.95        # from the free end (left) into the body
    assert up.inward @ np.array([0.0, 1.0]) > 0.95
    assert abs(left.foot[0] - 80) < 6 and abs(up.foot[1] - 85) < 6


def test_a_nodes_two_arms_are_one_stalk_when_their_free_ends_meet() -> None:
    """Two arms entering one cluster 60 px apart (farther than same_stalk_px) and leaving it towards one
    node (their far ends 10 px apart) are one stalk with same_node_px; two stalks whose free ends lie
    apart stay two whatever same_node_px is, and same_node_px 0 keeps the arms apart as before."""
    shape = (220, 240)
    body = _disc(shape, (120, 150), 62)
    arms = body | _stalk(shape, (90, 92), (115, 28)) | _stalk(shape, (150, 92), (125, 28))
    cands = stalk_candidates(arms, STALK)
    assert len(cands) == 2
    assert np.linalg.norm(cands[0].foot - cands[1].foot) > 45 and np.linalg.norm(cands[0].tip - cands[1].tip) < 16
    assert len(distinct_stalks(cands, 28.0)) == 2
    assert len(distinct_stalks(cands, 28.0, same_node_px=25.0)) == 1
    assert split_by_stalk_seeds(arms, None, STALK, StalkSplitConfig(seed_depth_px=40, min_piece_px=500,
                                                                    same_node_px=25.0)).max() == 1
    assert split_by_stalk_seeds(arms, None, STALK, StalkSplitConfig(seed_depth_px=40, min_piece_px=500)).max() == 2
    apart = body | _stalk(shape, (90, 92), (60, 28)) | _stalk(shape, (150, 92), (180, 28))
    assert len(distinct_stalks(stalk_candidates(apart, STALK), 28.0, same_node_px=25.0)) == 2
    with pytest.raises(ValueError, match="same_node_px"):
        StalkSplitConfig(same_node_px=-1.0).validate()


def test_seeded_split_follows_the_height_jump_not_the_bisector() -> None:
    mask, height, big_only, small = _pile()
    cfg = StalkSplitConfig(seed_depth_px=40, min_piece_px=500)
    lab = split_by_stalk_seeds(mask, height, STALK, cfg)
    assert lab.max() == 2
    k_small = np.bincount(lab[small]).argmax()
    k_big = np.bincount(lab[big_only]).argmax()
    assert k_small != k_big
    assert (lab[small] == k_small).mean() > 0.97      # the upper cluster whole, cut along its outline
    assert (lab[big_only] == k_big).mean() > 0.95     # the lower one keeps what is not covered


def test_without_heights_the_split_still_gives_each_stalk_its_own_piece() -> None:
    mask, _, _, _ = _pile()
    lab = split_by_stalk_seeds(mask, None, STALK, StalkSplitConfig(seed_depth_px=40, min_piece_px=500))
    assert lab.max() == 2
    assert lab[130, 45] != lab[45, 235]          # the two stalks' free ends


def test_one_stalk_is_one_cluster() -> None:
    shape = (200, 200)
    mask = _disc(shape, (100, 120), 60) | _stalk(shape, (100, 60), (100, 15))
    lab = split_by_stalk_seeds(mask, None, STALK, StalkSplitConfig())
    assert lab.max() == 1 and (lab[mask] == 1).all()


def test_node_arms_close_together_are_one_stalk() -> None:
    shape = (220, 220)
    mask = _disc(shape, (110, 140), 60)
    mask |= _stalk(shape, (100, 82), (100, 30)) | _stalk(shape, (122, 82), (122, 30))
    cands = stalk_candidates(mask, STALK)
    assert len(distinct_stalks(cands, 40.0)) == 1
    lab = split_by_stalk_seeds(mask, None, STALK, StalkSplitConfig(same_stalk_px=40.0))
    assert lab.max() == 1


def test_geodesic_voronoi_walks_around_walls() -> None:
    allowed = np.ones((50, 100), bool)
    allowed[:45, 50] = False              # a wall with a gap at the bottom
    markers = np.zeros(allowed.shape, np.int32)
    markers[0, 45] = 1                    # right next to the wall, left side
    markers[0, 99] = 2                    # far away on the right side
    lab = geodesic_voronoi(markers, allowed)
    assert lab[0, 55] == 2                # straight-line nearer to 1, but 1 must walk around the wall


def test_geodesic_voronoi_gives_the_same_labels_on_its_uint8_and_its_float_path() -> None:
    """Up to 255 seeds the growth runs on uint8 images (grow_labels_into); more take the float32 loop.
    The same layout with labels 1..3 and 301..303 must give the same pieces, ties to the larger label,
    and leave a pocket that no path reaches unlabelled."""
    allowed = np.ones((40, 60), bool)
    allowed[:30, 20] = False                  # a wall with a gap at the bottom
    allowed[5:10, 40:45] = False
    allowed[6:9, 41:44] = True                # a pocket walled in on every side
    markers = np.zeros(allowed.shape, np.int32)
    markers[0, 10], markers[0, 30], markers[39, 59] = 1, 2, 3
    markers[20, 25] = 2
    small = geodesic_voronoi(markers, allowed)
    big = geodesic_voronoi(np.where(markers > 0, markers + 300, 0), allowed)
    assert np.array_equal(np.where(big > 0, big - 300, 0), small)
    assert (small[6:9, 41:44] == 0).all() and (small[~allowed] == 0).all()
    assert set(np.unique(small[allowed])) == {0, 1, 2, 3}
    # a pixel as far from 1 as from 2 (by 8-connected steps) takes the larger label
    tie = np.zeros((1, 5), np.int32)
    tie[0, 0], tie[0, 4] = 1, 2
    assert geodesic_voronoi(tie, np.ones((1, 5), bool)).tolist() == [[1, 1, 2, 2, 2]]


def test_height_barrier_marks_the_step_only() -> None:
    mask = np.ones((60, 60), bool)
    h = np.zeros((60, 60), np.float32)
    h[:, 30:] = 40.0
    b = height_barrier(mask, h, 2.5)
    assert b[:, 27:33].any(axis=1).all() and not b[:, :20].any() and not b[:, 40:].any()
    assert not height_barrier(mask, None, 2.5).any()


def test_config_option_is_validated() -> None:
    assert perception_config({"stalk.split_method": "nearest_foot"}).stalk_split_method == "nearest_foot"
    assert check_params({"stalk.split_method": "voronoi"})
    assert check_params({"stalk.seed_depth_mm": -1.0})
    assert check_params({"stalk.same_node_mm": -1.0})
    assert perception_config({"stalk.same_node_mm": 20.0}).stalk_same_node_mm == 20.0
    with pytest.raises(ValueError, match="stalk_same_node_mm"):
        PerceptionConfig(stalk_same_node_mm=float("nan")).validate()
    with pytest.raises(ValueError, match="stalk_split_method"):
        PerceptionConfig(stalk_split_method="x").validate()
    with pytest.raises(ValueError, match="seed_depth_px"):
        StalkSplitConfig(seed_depth_px=-1).validate()


def test_darkness_test_drops_a_sliver_of_berries_that_reaches_further() -> None:
    shape = (220, 260)
    body = _disc(shape, (130, 140), 60)
    stalk = _stalk(shape, (130, 80), (130, 40))                 # 40 px, dark
    sliver = _stalk(shape, (190, 140), (250, 140), 7)           # 60 px, berry-coloured
    mask = body | stalk | sliver
    light = np.where(stalk, 90.0, 200.0).astype(np.float32)
    plain = StalkConfig(max_width_px=14.0, min_length_px=12.0)
    dark = StalkConfig(max_width_px=14.0, min_length_px=12.0, min_darkening=20.0)
    assert len(stalk_candidates(mask, plain, light)) == 2        # off: both thin parts qualify
    only = stalk_candidates(mask, dark, light)
    assert len(only) == 1 and abs(only[0].foot[1] - 80) < 6
    st_plain = detect_stalk(mask, (0, 0), plain, light)
    st_dark = detect_stalk(mask, (0, 0), dark, light)
    assert st_plain is not None and st_plain.p_a[0] > 230        # the sliver reaches further: wrong stalk
    assert st_dark is not None and abs(st_dark.p_a[1] - 40) < 4 and abs(st_dark.p_a[0] - 130) < 4
    assert stalk_feet(mask, dark, light) and len(stalk_feet(mask, dark, light)) == 1
    assert check_params({"stalk.min_darkening": -1.0})
    assert perception_config({"stalk.min_darkening": 0.0}).stalk_min_darkening == 0.0

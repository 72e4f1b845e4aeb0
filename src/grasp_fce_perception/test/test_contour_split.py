"""The article's segmentation-point split (contour_split.py) on synthetic masks with known answers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from grasp_fce_perception.cluster_segmentation import SegmentationConfig, split_region
from grasp_fce_perception.contour_split import (
    ContourSplitConfig,
    concave_points,
    direction_change,
    is_junction,
    segmentation_cuts,
    split_at_segmentation_points,
)
from grasp_fce_perception.perception_params import check_params, perception_config

CFG = ContourSplitConfig(window_px=9, arc_px=25, max_cut_px=110.0, min_piece_px=1500)


def _discs(shape: tuple[int, int], discs: list[tuple[int, int, int]]) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    for u, v, r in discs:
        cv2.circle(m, (u, v), r, 1, -1)
    return m.astype(bool)


def _contour(mask: np.ndarray) -> np.ndarray:
    cnts, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return max(cnts, key=cv2.contourArea).reshape(-1, 2)


def test_direction_change_of_a_circle_is_convex_and_sums_to_a_full_turn() -> None:
    c = _contour(_discs((200, 200), [(100, 100, 60)]))
    turn = direction_change(c, 9, 3.0)
    assert (turn > 0).all()
    # from the middle of the back chord to the middle of the forward one: 9 steps of the outline
    assert turn.sum() / 9 == pytest.approx(2 * np.pi, rel=0.05)


def test_two_overlapping_clusters_are_cut_at_their_two_junctions() -> None:
    mask = _discs((200, 300), [(100, 100, 60), (195, 100, 60)])
    c = _contour(mask)
    idx = concave_points(c, CFG)
    junctions = [i for i in idx if is_junction(c, i, mask, CFG.arc_px)]
    assert len(junctions) == 2
    cuts = segmentation_cuts(mask, CFG)
    assert len(cuts) == 1
    (p, q) = cuts[0]
    assert abs(p[0] - 147.5) < 5 and abs(q[0] - 147.5) < 5      # the vertical chord where the discs meet
    lab = split_at_segmentation_points(mask, CFG)
    assert lab.max() == 2 and lab[100, 60] != lab[100, 240]
    left = lab == lab[100, 60]
    assert abs(left.sum() - mask[:, :148].sum()) < 0.03 * mask.sum()


def test_berry_bulges_are_not_junctions() -> None:
    """A cluster outline of berry bumps: concave notches between berries, but every arc's ellipse
    centre is inside the cluster, so nothing is cut."""
    ring = [(int(100 + 62 * np.cos(a)), int(100 + 62 * np.sin(a)), 14) for a in np.linspace(0, 2 * np.pi, 13)[:-1]]
    mask = _discs((200, 200), [(100, 100, 62), *ring])
    c = _contour(mask)
    assert len(concave_points(c, CFG)) >= 6                     # the notches are there
    assert not segmentation_cuts(mask, CFG)
    assert split_at_segmentation_points(mask, CFG).max() == 1


def test_a_pair_whose_segment_leaves_the_region_is_not_matched() -> None:
    # an L of two overlapping discs with a third: the junction pairs on the outside of the bend
    # would cross the background, and must not be joined
    mask = _discs((260, 260), [(80, 80, 50), (80, 170, 50)]) & ~_discs((260, 260), [(150, 125, 40)])
    for p, q in segmentation_cuts(mask, CFG):
        t = np.linspace(0.1, 0.9, 20)
        pts = np.round(p[None] + t[:, None] * (q - p)[None]).astype(int)
        assert mask[pts[:, 1], pts[:, 0]].all()


def test_split_options_dispatch_and_validate() -> None:
    mask = _discs((200, 300), [(100, 100, 60), (195, 100, 60)])
    for mode in ("contour", "both", "watershed"):
        assert split_region(mask, SegmentationConfig(split=mode, min_cluster_area_px=1500)).max() == 2
    assert split_region(mask, SegmentationConfig(split="none")).max() == 1
    with pytest.raises(ValueError, match="split must be"):
        SegmentationConfig(split="ellipse").validate()
    with pytest.raises(ValueError, match="min_turn_deg"):
        ContourSplitConfig(min_turn_deg=0.0).validate()
    assert perception_config({"segmentation.split": "both"}).segmentation.split == "both"
    assert check_params({"segmentation.split": "ellipse"})
    assert check_params({"segmentation.contour_min_turn_deg": 200.0})

"""Height-jump split of stacked clusters and the rectification step, on synthetic data."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from grasp_fce_perception.cluster_segmentation import SegmentationConfig
from grasp_fce_perception.depth_split import DepthSplitConfig, height_map, pile_top_mm, split_by_height
from grasp_fce_perception.pipeline import rectify_pair
from grasp_fce_perception.stereo_camera_model import PinholeCamera, StereoCameraModel

SEG = SegmentationConfig(split_min_distance_px=20, split_min_peak_px=8, min_cluster_area_px=800)


def _two_ovals(h_left: float, h_right: float):
    mask = np.zeros((160, 300), np.uint8)
    cv2.ellipse(mask, (100, 80), (80, 55), 0, 0, 360, 1, -1)
    cv2.ellipse(mask, (190, 80), (80, 55), 0, 0, 360, 1, -1)
    mask = mask.astype(bool)
    height = np.full(mask.shape, np.nan, np.float32)
    yy, xx = np.mgrid[0:160, 0:300]
    right_on_top = ((xx - 190) / 80.0) ** 2 + ((yy - 80) / 55.0) ** 2 <= 1.0
    height[mask] = h_left
    height[right_on_top] = h_right     # the right oval lies on the left one
    ab = np.zeros((*mask.shape, 2), np.float32)
    return mask, height, ab, right_on_top


def test_a_cluster_lying_on_another_is_cut_along_its_outline():
    mask, height, ab, top = _two_ovals(20.0, 60.0)
    parts = split_by_height(mask, height, ab, DepthSplitConfig(), SEG)
    assert parts.max() == 2
    upper = np.bincount(parts[top]).argmax()
    agree = (parts[top] == upper).mean()
    assert agree > 0.9
    assert (parts[mask & ~top] != upper).mean() > 0.9


def test_same_height_and_colour_stays_one_cluster():
    _, _, ab, _ = _two_ovals(30.0, 30.0)
    one = np.zeros((160, 300), bool)
    cv2.ellipse(one.view(np.uint8), (150, 80), (120, 60), 0, 0, 360, 1, -1)
    h = np.where(one, 30.0, np.nan).astype(np.float32)
    assert split_by_height(one, h, ab, DepthSplitConfig(), SEG).max() == 1


def test_two_stalk_feet_keep_pieces_apart_that_would_merge():
    mask, height, ab, _ = _two_ovals(20.0, 28.0)       # 8 mm step: below merge_height_mm, pieces would merge
    cfg = DepthSplitConfig(jump_mm_per_px=1.0)
    merged = split_by_height(mask, height, ab, cfg, SEG)
    kept = split_by_height(mask, height, ab, cfg, SEG, anchors=[np.array([30.0, 80.0]), np.array([260.0, 80.0])])
    assert kept.max() >= 2
    assert kept[80, 30] != kept[80, 260]
    assert merged.max() <= kept.max()


def test_height_map_of_a_flat_textured_belt_is_zero():
    rig = StereoCameraModel.from_intrinsics(320, 240, 300.0, 300.0, 159.5, 119.5, 0.09, height_m=0.8)
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (240, 400)).astype(np.float32), (0, 0), 1.2)
    d = round(float(rig.disparity_from_depth(0.8)))     # the belt's disparity (34 px)
    # a belt point seen at left column u is at u - d in the right image: right(u) = left(u + d)
    left = np.repeat(tex[:, :320, None], 3, axis=2).astype(np.uint8)
    right = np.repeat(tex[:, d:320 + d, None], 3, axis=2).astype(np.uint8)
    hm = height_map(left, right, rig, 300.0, DepthSplitConfig(scale=1.0))
    core = hm[60:180, 120:300]
    assert np.isfinite(core).mean() > 0.8
    assert abs(float(np.nanmedian(core))) < 8.0


def test_height_map_pads_sgbms_unmatched_band_off_a_pile_at_the_left_edge():
    """SGBM leaves its input's first minDisparity + numDisparities columns unmatched (63 px here). A box
    at the image's left edge has no columns to spare, so without padding its left columns get no height;
    with it they do wherever the match lies inside the right image (u >= the belt's disparity, 34 px)."""
    rig = StereoCameraModel.from_intrinsics(320, 240, 300.0, 300.0, 159.5, 119.5, 0.09, height_m=0.8)
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (240, 400)).astype(np.float32), (0, 0), 1.2)
    d = round(float(rig.disparity_from_depth(0.8)))
    left = np.repeat(tex[:, :320, None], 3, axis=2).astype(np.uint8)
    right = np.repeat(tex[:, d:320 + d, None], 3, axis=2).astype(np.uint8)
    roi = (0, 40, 160, 160)
    padded = height_map(left, right, rig, 300.0, DepthSplitConfig(scale=1.0), roi)
    bare = height_map(left, right, rig, 300.0, DepthSplitConfig(scale=1.0, pad_left_edge=False), roi)
    band = (slice(60, 180), slice(d + 6, 60))          # matchable, but inside SGBM's band without padding
    assert np.isfinite(padded[band]).mean() > 0.8
    assert abs(float(np.nanmedian(padded[band]))) < 8.0
    assert np.isfinite(bare[band]).mean() < 0.2
    # away from the band both agree
    far = (slice(60, 180), slice(80, 150))
    both = np.isfinite(padded[far]) & np.isfinite(bare[far])
    assert both.mean() > 0.8
    assert float(np.max(np.abs(padded[far][both] - bare[far][both]))) < 1.0


def _belt_with_plateau(rig: StereoCameraModel, plateau_mm: float) -> tuple[np.ndarray, np.ndarray, tuple]:
    """A textured belt 0.8 m below the camera with a textured box about `plateau_mm` high on it: left, right,
    the box, and its height (mm) at the whole-pixel disparity it is drawn with."""
    rng = np.random.default_rng(3)
    belt = cv2.GaussianBlur(rng.uniform(0, 255, (240, 420)).astype(np.float32), (0, 0), 1.2)
    top = cv2.GaussianBlur(rng.uniform(0, 255, (240, 420)).astype(np.float32), (0, 0), 1.2)
    d = round(float(rig.disparity_from_depth(0.8)))
    d2 = round(float(rig.disparity_from_depth(0.8 - plateau_mm / 1000.0)))
    x0, x1, y0, y1 = 150, 250, 70, 170
    left = belt[:, :320].copy()
    left[y0:y1, x0:x1] = top[y0:y1, x0:x1]
    right = belt[:, d:320 + d].copy()
    right[y0:y1, x0 - d2:x1 - d2] = top[y0:y1, x0:x1]       # the box hides the belt behind it
    rgb = [np.repeat(im[:, :, None], 3, axis=2).astype(np.uint8) for im in (left, right)]
    return rgb[0], rgb[1], (x0, x1, y0, y1), 800.0 - 1000.0 * float(rig.depth_from_disparity(float(d2)))


@pytest.mark.parametrize("plateau_mm", [60.0, 120.0, 200.0])
def test_the_adaptive_range_finds_the_piles_top_and_gives_the_full_ranges_heights(plateau_mm):
    """stereo.height_map_range adaptive: a half-resolution pass finds the top, SGBM then searches up to it
    + the margin only (fewer disparities than up to 450 mm); the heights are the full range's."""
    rig = StereoCameraModel.from_intrinsics(320, 240, 300.0, 300.0, 159.5, 119.5, 0.09, height_m=0.8)
    left, right, (x0, x1, y0, y1), plateau_mm = _belt_with_plateau(rig, plateau_mm)
    roi = (110, 40, 180, 160)
    adaptive = DepthSplitConfig(scale=1.0, range_mode="adaptive")
    full = DepthSplitConfig(scale=1.0)
    assert full.range_mode == "full"
    top = pile_top_mm(left, right, rig, 450.0, adaptive, roi)
    assert plateau_mm - 20.0 < top < plateau_mm + 15.0      # the margin (40 mm) covers what it misses
    a = height_map(left, right, rig, 450.0, adaptive, roi)
    f = height_map(left, right, rig, 450.0, full, roi)
    box = (slice(y0 + 10, y1 - 10), slice(x0 + 10, x1 - 10))
    assert np.isfinite(a[box]).mean() > 0.9
    assert abs(float(np.nanmedian(a[box])) - plateau_mm) < 8.0
    both = np.isfinite(a) & np.isfinite(f)
    assert both[40:200, 110:290].mean() > 0.7
    assert float(np.mean(np.abs(a[both] - f[both]) < 1.0)) > 0.97


def test_the_height_maps_range_settings_are_checked():
    for bad in ({"range_mode": "wide"}, {"range_margin_mm": 0.0}, {"top_percentile": 10.0}):
        with pytest.raises(ValueError, match="height map"):
            DepthSplitConfig(**bad).validate()


def test_rectify_pair_is_identity_without_distortion_and_remaps_with_it():
    rig = StereoCameraModel.from_intrinsics(160, 120, 150.0, 150.0, 79.5, 59.5, 0.09)
    img = np.random.default_rng(1).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    a, b = rectify_pair(img, img, rig)
    assert a is img and b is img
    K = rig.left.K
    distorted = PinholeCamera(160, 120, K, np.array([-0.2, 0.05, 0, 0, 0]), np.eye(3), rig.left.P)
    right = PinholeCamera(160, 120, K, np.array([-0.2, 0.05, 0, 0, 0]), np.eye(3), rig.right.P,
                          frame_id="stereo_right_optical")
    rig2 = StereoCameraModel(distorted, right, rig.world_from_left_optical)
    a, b = rectify_pair(img, img, rig2)
    assert a.shape == img.shape and not np.array_equal(a, img)
    # the principal point does not move under radial distortion
    assert np.abs(a[55:65, 75:85].astype(int) - img[55:65, 75:85].astype(int)).mean() < 30


def test_the_range_parameters_reach_the_height_map_and_a_bad_one_is_refused_with_its_name(tmp_path):
    from pathlib import Path

    from grasp_fce_perception.perception_params import load_param_file, perception_config

    root = Path(__file__).resolve().parents[3]
    values = load_param_file(root / "config" / "perception.yaml")
    assert values["stereo.height_map_range"] == "full"
    cfg = perception_config(values)
    assert (cfg.depth_split.range_mode, cfg.depth_split.range_margin_mm) == ("full", 40.0)
    cfg = perception_config({**values, "stereo.height_map_range": "adaptive", "stereo.height_map_margin_mm": 25.0})
    assert (cfg.depth_split.range_mode, cfg.depth_split.range_margin_mm) == ("adaptive", 25.0)
    bad = tmp_path / "p.yaml"
    bad.write_text("/perception_node:\n  ros__parameters:\n    stereo:\n      height_map_range: wide\n")
    with pytest.raises(ValueError, match="height_map_range"):
        load_param_file(bad)

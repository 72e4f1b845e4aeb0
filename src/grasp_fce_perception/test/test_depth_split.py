"""Height-jump split of stacked clusters and the rectification step, on synthetic data."""

from __future__ import annotations

import cv2
import numpy as np

from grasp_fce_perception.cluster_segmentation import SegmentationConfig
from grasp_fce_perception.depth_split import DepthSplitConfig, height_map, split_by_height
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

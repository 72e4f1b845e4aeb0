"""Disparity along the epipolar line and stalk end-point depth on synthetic rectified pairs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from grasp_fce_perception.stereo_depth import (
    StereoMatchConfig,
    fit_stalk_disparities,
    match_disparity,
    stalk_disparities,
    stalk_disparity_samples,
)


def _shifted_pair(d: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.uniform(0, 255, (120, 400)).astype(np.float32), (0, 0), 1.5)
    left = base
    M = np.float32([[1, 0, -d], [0, 1, 0]])       # right(u) = left(u + d)
    right = cv2.warpAffine(base, M, (400, 120), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    return left, right


@pytest.mark.parametrize("d", [30.0, 47.3, 61.75])
def test_match_disparity_sub_pixel(d):
    left, right = _shifted_pair(d)
    got, score = match_disparity(left, right, np.array([250.0, 60.0]), 20, 80, 7)
    assert got == pytest.approx(d, abs=0.15)
    assert score < 50.0


def test_match_disparity_out_of_image_is_nan():
    left, right = _shifted_pair(30.0)
    got, _ = match_disparity(left, right, np.array([3.0, 60.0]), 20, 80, 7)
    assert np.isnan(got)


def test_masked_match_follows_the_stalk_not_the_background():
    rng = np.random.default_rng(1)
    h, w = 120, 400
    bg = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 1.0)
    left = bg.copy()
    right = np.roll(bg, -20, axis=1)               # background at disparity 20
    stalk = np.zeros((h, w), bool)
    stalk[58:63, 100:350] = True                   # a 5 px bar with its own texture at disparity 35
    tex = rng.uniform(120, 255, (5, 250)).astype(np.float32)
    left[58:63, 100:350] = tex
    right[58:63, 65:315] = tex
    cfg = StereoMatchConfig(patch_radius_px=7)
    d_a, d_b, used = stalk_disparities(left, right, np.array([330.0, 60.0]), np.array([120.0, 60.0]), stalk,
                                       (10.0, 50.0), cfg)
    assert used >= 5
    assert d_a == pytest.approx(35.0, abs=0.3)
    assert d_b == pytest.approx(35.0, abs=0.3)


def test_stalk_disparity_linear_along_a_tilted_stalk():
    # disparity grows linearly from B (40 px) to A (50 px): a stalk rising from the cluster
    rng = np.random.default_rng(2)
    h, w = 100, 420
    left = np.zeros((h, w, 3), np.float32)
    right = np.zeros((h, w, 3), np.float32)
    stalk = np.zeros((h, w), bool)
    ub, ua = 150, 350
    for u in range(ub - 10, ua + 10):
        t = (u - ub) / (ua - ub)
        d = 40.0 + 10.0 * t
        col = rng.uniform(60, 250, 3)
        for v in range(47, 54):
            left[v, u] = col
            stalk[v, u] = True
            ur = u - d
            i0 = int(np.floor(ur))
            f = ur - i0
            right[v, i0] += (1 - f) * col
            right[v, i0 + 1] += f * col
    d_a, d_b, used = stalk_disparities(left, right, np.array([ua, 50.0]), np.array([ub, 50.0]), stalk,
                                       (30.0, 60.0), StereoMatchConfig(patch_radius_px=5, samples=11))
    assert used >= 6
    assert d_b == pytest.approx(40.0, abs=0.6)
    assert d_a == pytest.approx(50.0, abs=0.6)


def test_stereo_config_validation():
    with pytest.raises(ValueError, match="patch_radius_px"):
        StereoMatchConfig(patch_radius_px=1).validate()


def test_the_fit_keeps_the_samples_that_agree_when_those_near_b_match_a_higher_surface():
    # the stalk lies level at disparity 134 px; the four samples nearest B matched the body behind it
    # (the article's stalk enters its cluster there) near 245 px: a least-squares start is pulled up
    # by them and cannot drop them, the candidate-line search keeps the five that agree
    ts = np.linspace(0.1, 0.9, 9)
    disp = np.array([249.0, 246.5, 244.0, 214.8, 134.9, 134.4, 133.8, 134.2, 134.0])
    d_a, d_b, used = fit_stalk_disparities(ts, disp, StereoMatchConfig())
    assert used == 5
    assert d_a == pytest.approx(134.0, abs=1.0)
    assert d_b == pytest.approx(134.0, abs=2.0)             # extrapolated from t >= 0.5


def test_the_fit_takes_only_lines_the_caller_accepts():
    # two groups of samples, each on its own line; the larger is impossible (e.g. below the belt)
    ts = np.linspace(0.1, 0.9, 9)
    disp = np.array([90.0, 90.0, 90.0, 90.0, 90.0, 60.0, 60.0, 60.0, 60.0])
    d_a, _, used = fit_stalk_disparities(ts, disp, StereoMatchConfig())
    assert (used, d_a) == (5, pytest.approx(90.0))
    d_a, d_b, used = fit_stalk_disparities(ts, disp, StereoMatchConfig(), accept=lambda da, db: max(da, db) < 80.0)
    assert used == 4
    assert d_a == pytest.approx(60.0) and d_b == pytest.approx(60.0)
    d_a, _, used = fit_stalk_disparities(ts, disp, StereoMatchConfig(), accept=lambda da, db: False)
    assert np.isnan(d_a) and used == 0


def test_a_bent_stalk_is_sampled_on_itself_not_on_the_belt_inside_its_bend():
    # an arc-shaped stalk at disparity 35 over a belt at disparity 20: the chord B-A runs over the belt
    rng = np.random.default_rng(3)
    h, w = 200, 420
    bg = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 1.0)
    left = bg.copy()
    right = np.roll(bg, -20, axis=1)
    us = np.arange(120, 341)
    vs = np.round(60 + 0.0035 * (us - 230.0) ** 2).astype(int)      # the bend: 42 px deep at the middle
    stalk = np.zeros((h, w), bool)
    for u, v in zip(us, vs, strict=True):
        for dv in range(-2, 3):
            col = rng.uniform(120, 255)
            left[v + dv, u] = col
            right[v + dv, u - 35] = col
            stalk[v + dv, u] = True
    p_b, p_a = np.array([120.0, float(vs[0])]), np.array([340.0, float(vs[-1])])
    pixels = np.column_stack(np.nonzero(stalk)[::-1])
    cfg = StereoMatchConfig(patch_radius_px=7)
    d_a, d_b, _ = stalk_disparities(left, right, p_a, p_b, stalk, (10.0, 50.0), cfg, on_pixels=pixels)
    assert d_a == pytest.approx(35.0, abs=0.5) and d_b == pytest.approx(35.0, abs=0.5)
    chord = stalk_disparity_samples(left, right, p_a, p_b, stalk, (10.0, 50.0), cfg)[1]
    assert np.nanmedian(np.abs(chord - 35.0)) > 5.0            # on the chord the samples see the belt

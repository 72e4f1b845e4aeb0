"""The calibration-plate renderer: raw distorted images consistent with the camera model they claim."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from grasp_fce_perception.calibration_pattern import PatternSpec
from grasp_fce_robot_sim.world.calibration_plate import (
    PlateLighting,
    PlateLook,
    centred_plate_pose,
    disc_centroids_image,
    example_raw_rig,
    pixel_rays,
    plate_points_image,
    raw_camera_from_world,
    render_plate_image,
    render_plate_pair,
    sample_plate_poses,
)

SIZE = (640, 480)


@pytest.fixture(scope="module")
def rig():
    return example_raw_rig(np.random.default_rng(5), size=SIZE, tilt_deg=6.0)


def test_pixel_rays_invert_the_lens(rig):
    """Each pixel's ray projects back (cv2.projectPoints with K, D) onto that pixel centre."""
    cam = rig.left
    xy = pixel_rays(cam)
    sample = xy[::37, ::41].reshape(-1, 2)
    pts = np.column_stack([sample, np.ones(len(sample))])
    uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.D)
    v, u = np.mgrid[0:SIZE[1]:37, 0:SIZE[0]:41]
    assert np.max(np.abs(uv.reshape(-1, 2) - np.column_stack([u.ravel(), v.ravel()]))) < 1e-3


def test_raw_frames_agree_with_the_rectified_model(rig):
    """A world point seen raw (through R^T, K, D) and rectified back lands where the rig's P puts it."""
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.2, 0.2, 30), rng.uniform(-0.15, 0.15, 30), rng.uniform(0.0, 0.3, 30)])
    for side, cam in (("left", rig.left), ("right", rig.right)):
        C = raw_camera_from_world(rig, side)
        raw = cam.project_raw(pts @ C[:3, :3].T + C[:3, 3])
        rect = cam.rectify_pixels(raw)
        expected = rig.project_left(pts) if side == "left" else rig.project_right(pts)
        assert np.max(np.abs(rect - expected)) < 1e-3
    # the rectified pair shares rows
    assert np.max(np.abs(rig.project_left(pts)[:, 1] - rig.project_right(pts)[:, 1])) < 1e-9


def test_chessboard_corners_sit_where_the_model_projects_them(rig):
    spec = PatternSpec("chessboard", 7, 5, 0.04)
    T = centred_plate_pose(spec, (0.02, 0.01, 0.2), (math.pi + 0.3, 0.2, 0.4))
    left, _ = render_plate_pair(rig, T, spec)
    truth = plate_points_image(rig, T, spec, "left")
    grey = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
    refined = cv2.cornerSubPix(grey, truth.astype(np.float32).reshape(-1, 1, 2) + 0.7, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)).reshape(-1, 2)
    assert np.median(np.linalg.norm(refined - truth, axis=1)) < 0.1


def test_circles_are_dark_discs_of_the_chosen_size(rig):
    spec = PatternSpec("circles", 4, 3, 0.05)
    cam = rig.left
    T = np.eye(4)
    T[:3, 3] = [-0.075, -0.05, 0.5]                       # facing the camera, 0.5 m away
    look = PlateLook(circle_diameter=0.025)
    img = render_plate_image(cam, T, spec, look)[:, :, 0].astype(float)
    uv = cam.project_raw(spec.object_points() @ T[:3, :3].T + T[:3, 3])
    dark = img[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)]
    assert np.all(dark < look.ink * 255 + 10)
    # ink area of one disc: pi r^2 in pixels at 0.5 m (fx / Z pixels per metre)
    u0, v0 = np.round(uv[0]).astype(int)
    win = img[v0 - 15:v0 + 16, u0 - 15:u0 + 16]
    ink = np.clip((look.paper * 255 - win) / ((look.paper - look.ink) * 255), 0, 1).sum()
    expected = math.pi * (0.0125 * cam.K[0, 0] / 0.5) * (0.0125 * cam.K[1, 1] / 0.5)
    assert abs(ink - expected) / expected < 0.05


def test_lighting_gradient_noise_and_blur(rig):
    spec = PatternSpec("chessboard", 7, 5, 0.04)
    T = centred_plate_pose(spec, (0.0, 0.0, 0.2), (math.pi, 0.0, 0.0))
    cam = rig.left
    C = raw_camera_from_world(rig, "left") @ T
    flat = render_plate_image(cam, C, spec)
    lit = render_plate_image(cam, C, spec, lighting=PlateLighting(gradient=(0.4, 0.0)))
    ratio = lit[:, -40:].astype(float).mean() / lit[:, :40].astype(float).mean()
    assert ratio > 1.2                                   # brighter on the right
    noisy = render_plate_image(cam, C, spec, lighting=PlateLighting(noise_sigma=3.0), rng=np.random.default_rng(0))
    assert 2.0 < np.std(noisy[:30, :30].astype(float) - flat[:30, :30].astype(float)) < 4.0
    blurred = render_plate_image(cam, C, spec, lighting=PlateLighting(blur_sigma_px=2.0))
    grad = np.abs(np.diff(flat[:, :, 0].astype(float), axis=1)).max()
    assert np.abs(np.diff(blurred[:, :, 0].astype(float), axis=1)).max() < 0.5 * grad


def test_sampled_poses_keep_the_plate_inside_both_images(rig):
    spec = PatternSpec("acircles", 4, 11, 0.015)
    poses = sample_plate_poses(rig, spec, 5, np.random.default_rng(3), max_tilt_deg=35.0)
    for T in poses:
        for side in ("left", "right"):
            uv = plate_points_image(rig, T, spec, side)
            assert np.all(uv > 0) and np.all(uv[:, 0] < SIZE[0]) and np.all(uv[:, 1] < SIZE[1])
        tilt = math.degrees(math.acos(min(1.0, abs(T[2, 2]))))
        assert tilt <= 35.0 + 1e-6


def test_a_tilted_circle_images_off_its_centre_and_the_centroid_truth_says_where(rig):
    """The perspective bias of circle targets: the image's ink centroid is the disc centroid, not the
    projected centre."""
    spec = PatternSpec("circles", 2, 3, 0.08)
    look = PlateLook(circle_diameter=0.03, margin=1.5)
    T = centred_plate_pose(spec, (0.0, 0.0, 0.45), (math.pi + math.radians(45.0), 0.0, 0.0))
    left, _ = render_plate_pair(rig, T, spec, look)
    img = left[:, :, 0].astype(float)
    centres = plate_points_image(rig, T, spec, "left")
    discs = disc_centroids_image(rig, T, spec, "left", look)
    for c, d in zip(centres, discs, strict=True):
        u0, v0 = np.round(d).astype(int)
        win = img[v0 - 40:v0 + 41, u0 - 40:u0 + 41]
        border = np.concatenate([win[0], win[-1], win[:, 0], win[:, -1]])
        assert np.all(border > look.paper * 255 - 2)           # the window holds one disc on paper
        w = np.clip((look.paper * 255 - win) / ((look.paper - look.ink) * 255), 0, 1)
        w[w < 0.02] = 0
        yy, xx = np.mgrid[v0 - 40:v0 + 41, u0 - 40:u0 + 41]
        ink = np.array([(xx * w).sum() / w.sum(), (yy * w).sum() / w.sum()])
        assert np.linalg.norm(ink - d) < 0.05
        assert np.linalg.norm(d - c) > 0.1

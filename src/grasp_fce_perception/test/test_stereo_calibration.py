"""Stereo calibration against a rendered rig with known intrinsics, distortion, extrinsics and belt pose.

The rig (grasp_fce_robot_sim.world.calibration_plate.example_raw_rig) is the
project's 1280 x 960 pair with lens distortion, unequal intrinsics, a small
relative rotation and a tilt over the belt, every number drawn from the seed
(STEREO_CALIB_SEED, default below: other seeds must pass as well). Images
carry blur, sensor noise, a lighting gradient and vignetting.

Issue 14's tolerances: fx, fy, cx, cy within 0.5 %, baseline within 0.5 mm,
reprojection error under 0.3 px, belt height within 1 mm, tilt within 0.2 deg.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from grasp_fce_perception.belt_plane import belt_plane, plate_pose_stereo, world_from_left_optical
from grasp_fce_perception.calibration_pattern import PatternSpec, grid_is_regular, match_order
from grasp_fce_perception.stereo_calibration import (
    CalibrationError,
    CalibrationOptions,
    PairDetection,
    calibrate_stereo,
    detect_pairs,
    rectified_row_errors,
)

robot_sim_plate = pytest.importorskip("grasp_fce_robot_sim.world.calibration_plate")

SEED = int(os.environ.get("STEREO_CALIB_SEED", "7"))
LIGHT = robot_sim_plate.PlateLighting(noise_sigma=2.0, blur_sigma_px=0.8, gradient=(0.3, -0.2), vignetting=0.2)
PLATES = {
    "chessboard": PatternSpec("chessboard", 9, 6, 0.035),
    "circles": PatternSpec("circles", 7, 7, 0.04),
    "acircles": PatternSpec("acircles", 4, 11, 0.02),
}
N_CALIB, N_HOLDOUT, N_BELT = 14, 4, 2


def _truth_extrinsics(rig):
    """x_right = R x_left + T between the raw optical frames, and world -> raw left, from the renderer's frames."""
    R, T = robot_sim_plate.true_extrinsics(rig)
    return R, T, robot_sim_plate.raw_camera_from_world(rig, "left")


class Chain:
    """Rendered views, detections and the calibration of one plate kind (computed once per module)."""

    def __init__(self, kind: str, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self.rig = robot_sim_plate.example_raw_rig(rng, tilt_deg=rng.uniform(2.0, 8.0))
        self.spec = spec = PLATES[kind]
        session = robot_sim_plate.render_calibration_session(self.rig, spec, N_CALIB + N_HOLDOUT, N_BELT, rng,
                                                             LIGHT)
        self.poses = session.view_poses
        self.detections = detect_pairs(session.views, spec)
        self.calib = calibrate_stereo(self.detections[:N_CALIB], spec)
        self.holdout = self.detections[N_CALIB:]
        self.belt_detections = detect_pairs(session.belt_views, spec)


@pytest.fixture(scope="module", params=sorted(PLATES))
def chain(request) -> Chain:
    return Chain(request.param, SEED + sorted(PLATES).index(request.param))


def test_every_rendered_view_is_detected(chain):
    assert all(d.usable for d in chain.detections), [d.reason for d in chain.detections if not d.usable]
    assert all(d.usable for d in chain.belt_detections)


def test_detected_points_are_subpixel(chain):
    """Against the truth of the renderer's camera model: corner projections, or the area centroids of the
    circles' images (a projected circle's centroid is off its centre's projection: the perspective bias)."""
    errs, bias = [], []
    for d, T in zip(chain.detections, chain.poses, strict=True):
        for side, pts in (("left", d.left), ("right", d.right)):
            centres = robot_sim_plate.plate_points_image(chain.rig, T, chain.spec, side)
            truth = centres if chain.spec.kind == "chessboard" else \
                robot_sim_plate.disc_centroids_image(chain.rig, T, chain.spec, side)
            ordered, _ = match_order(truth, pts, chain.spec)
            errs.append(np.linalg.norm(ordered - truth, axis=1))
            bias.append(np.linalg.norm(truth - centres, axis=1))
    errs = np.concatenate(errs)
    assert np.median(errs) < 0.1 and np.percentile(errs, 99) < 0.3
    assert np.percentile(np.concatenate(bias), 99) < 0.5     # the uncorrected circle bias stays small


def test_intrinsics_within_half_a_percent(chain):
    cal, rig = chain.calib, chain.rig
    for est, true in ((cal.K1, rig.left.K), (cal.K2, rig.right.K)):
        for (i, j) in ((0, 0), (1, 1), (0, 2), (1, 2)):
            assert abs(est[i, j] - true[i, j]) / true[i, j] < 0.005, (i, j, est[i, j], true[i, j])
    # the distortion is recovered as well (what decides the image corners)
    assert np.allclose(cal.D1[:2], rig.left.D[:2], atol=0.01)
    assert np.allclose(cal.D2[:2], rig.right.D[:2], atol=0.01)


def test_baseline_within_half_a_millimetre_and_rms_below_0_3_px(chain):
    cal = chain.calib
    R_true, T_true, _ = _truth_extrinsics(chain.rig)
    assert abs(cal.baseline_m - np.linalg.norm(T_true)) < 0.0005
    assert np.linalg.norm(cal.T - T_true) < 0.001
    angle = math.degrees(math.acos(min(1.0, (np.trace(cal.R @ R_true.T) - 1) / 2)))
    assert angle < 0.05
    assert cal.rms_px < 0.3
    assert all(max(e) < 0.3 for e in cal.view_errors_px.values())


def test_rectification_puts_held_out_points_on_the_same_row(chain):
    rows = rectified_row_errors(chain.calib, chain.holdout)
    assert len(rows) == N_HOLDOUT * chain.spec.count
    assert np.median(rows) < 0.1


def test_belt_plane_height_within_1_mm_and_tilt_within_0_2_deg(chain):
    cal = chain.calib
    obj = chain.spec.object_points()
    poses = [plate_pose_stereo(obj, d.left, d.right, cal)[:2] for d in chain.belt_detections]
    plane = belt_plane(poses)
    _, _, Cl = _truth_extrinsics(chain.rig)
    n_true, h_true = robot_sim_plate.true_belt_in_left_raw(chain.rig)   # world up, height above z = 0
    assert abs(plane.height_m - h_true) < 0.001
    tilt_true = math.degrees(math.acos(-n_true[2]))
    assert abs(plane.tilt_raw_deg - tilt_true) < 0.2
    assert math.degrees(math.acos(min(1.0, plane.normal_raw @ n_true))) < 0.2
    # The whole chain: true belt points, seen in the estimated rectified frame, land on world z = 0.
    T = world_from_left_optical(plane, cal)
    rng = np.random.default_rng(SEED)
    belt_world = np.column_stack([rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.25, 0.25, 50), np.zeros(50)])
    raw = belt_world @ Cl[:3, :3].T + Cl[:3, 3]
    rect = raw @ cal.R1.T
    z = rect @ T[:3, :3].T[:, 2] + T[2, 3]
    assert np.max(np.abs(z)) < 0.002 and abs(np.mean(z)) < 0.001
    # A plate 5 mm thick: its top is 5 mm above the belt, so the belt is 5 mm further away.
    assert abs(belt_plane(poses, 0.005).height_m - plane.height_m - 0.005) < 1e-9


def test_plate_axes_put_the_world_origin_under_the_plate(chain):
    cal = chain.calib
    d = chain.belt_detections[0]
    Rm, t, _ = plate_pose_stereo(chain.spec.object_points(), d.left, d.right, cal)
    plane = belt_plane([(Rm, t)])
    T = world_from_left_optical(plane, cal, axes="plate")
    origin_w = T[:3, :3] @ (cal.R1 @ t) + T[:3, 3]
    assert np.linalg.norm(origin_w) < 1e-6              # the plate's first point is the world origin (z = 0: thin)
    x_w = T[:3, :3] @ (cal.R1 @ Rm[:, 0])
    assert x_w[0] > 0.999                                # the plate's rows run along world x
    with pytest.raises(ValueError, match="axes"):
        world_from_left_optical(plane, cal, axes="robot")


def test_a_reversed_right_grid_is_put_back_in_order(chain):
    """A detector may return the right grid turned by a symmetry of the plate: match_order undoes it, and
    without that the pair gives a nonsense baseline although each camera alone calibrates well."""
    spec = chain.spec
    symmetries = spec.symmetries()
    assert len(symmetries) >= 2
    turned = [PairDetection(d.name, d.left, d.right[symmetries[1]], d.size) for d in chain.detections[:N_CALIB]]
    fixed = [PairDetection(d.name, d.left, match_order(d.left, d.right, spec)[0], d.size) for d in turned]
    assert all(np.allclose(f.right, d.right) for f, d in zip(fixed, chain.detections, strict=False))
    good = calibrate_stereo(fixed, spec)
    assert abs(good.baseline_m - chain.calib.baseline_m) < 1e-6
    bad = calibrate_stereo(turned, spec, CalibrationOptions(max_view_error_px=1e9))
    assert max(bad.mono_rms_px) < 0.3                   # each camera alone sees nothing wrong ...
    assert bad.rms_px > 5.0 or abs(bad.baseline_m - good.baseline_m) > 0.01   # ... the pair is nonsense


@pytest.mark.parametrize("kind,cols,rows,expected", [("chessboard", 8, 5, 4), ("chessboard", 6, 6, 8),
                                                     ("circles", 7, 7, 8), ("circles", 4, 3, 4),
                                                     ("acircles", 4, 11, 2), ("acircles", 4, 10, 2)])
def test_symmetries_map_the_plate_onto_itself(kind, cols, rows, expected):
    spec = PatternSpec(kind, cols, rows, 0.01)
    pts = spec.object_points()
    dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    perms = spec.symmetries()
    assert len(perms) == expected
    assert np.array_equal(perms[0], np.arange(spec.count))
    for p in perms:
        assert np.allclose(np.linalg.norm(pts[p][:, None] - pts[p][None], axis=2), dist)   # congruent
        assert sorted(p.tolist()) == list(range(spec.count))


@pytest.mark.parametrize("kind,cols,rows", [("chessboard", 8, 5), ("circles", 6, 6), ("acircles", 4, 11)])
def test_match_order_undoes_every_symmetry(kind, cols, rows):
    spec = PatternSpec(kind, cols, rows, 0.02)
    rng = np.random.default_rng(SEED)
    H = np.array([[900.0, 40.0, 300.0], [-30.0, 880.0, 200.0], [0.05, 0.02, 1.0]])
    obj = np.column_stack([spec.object_points()[:, :2], np.ones(spec.count)])
    left = obj @ H.T
    left = left[:, :2] / left[:, 2:]
    right = left + np.array([-60.0, 1.0]) + rng.normal(0, 0.1, left.shape)
    for perm in spec.symmetries():
        fixed, changed = match_order(left, right[perm], spec)
        assert np.allclose(fixed, right)
        assert changed == (not np.array_equal(perm, np.arange(spec.count)))


def test_a_misordered_grid_is_not_regular():
    spec = PatternSpec("circles", 7, 7, 0.01)
    pts = spec.object_points()[:, :2] * 1000 + 100
    assert grid_is_regular(pts, spec)
    bad = pts.copy()
    bad[[42, 43]] = bad[[43, 42]]       # two points swapped, as OpenCV's ordering does on some turned grids
    assert not grid_is_regular(bad, spec)


def test_too_few_views_are_refused_naming_why():
    spec = PLATES["chessboard"]
    dets = [PairDetection(f"v{i}", None, None, (640, 480), reason="chessboard 9x6 not found in the left image")
            for i in range(4)]
    with pytest.raises(CalibrationError, match=r"0 usable view pair.*not found in the left image"):
        calibrate_stereo(dets, spec)


def test_views_of_different_sizes_are_refused():
    spec = PLATES["chessboard"]
    pts = np.zeros((spec.count, 2))
    dets = [PairDetection("a", pts, pts, (640, 480)), PairDetection("b", pts, pts, (1280, 960))]
    with pytest.raises(CalibrationError, match="different sizes"):
        calibrate_stereo(dets, spec)


def test_warnings_for_untilted_views_and_non_square_pixels():
    """Plates held square to the camera leave the focal length loose; fy 3 % above fx is reported."""
    rng = np.random.default_rng(SEED + 10)
    rig = robot_sim_plate.example_raw_rig(rng, size=(640, 480))
    left = rig.left
    K = left.K.copy()
    K[1, 1] *= 1.03
    R, T, Cl = _truth_extrinsics(rig)
    rig = robot_sim_plate.raw_rig((640, 480), K, left.D, rig.right.K, rig.right.D, R, T, np.linalg.inv(Cl))
    spec = PLATES["chessboard"]
    poses = robot_sim_plate.sample_plate_poses(rig, spec, 6, rng, max_tilt_deg=3.0)
    pairs = [(f"v{i}", *robot_sim_plate.render_plate_pair(rig, P, spec, rng=rng)) for i, P in enumerate(poses)]
    cal = calibrate_stereo(detect_pairs(pairs, spec), spec)
    text = " | ".join(cal.warnings)
    assert "never tilted" in text
    assert "not square" in text and "left camera" in text
    assert "only 6 views" in text


@pytest.mark.parametrize("kind", sorted(PLATES))
def test_a_plate_partly_out_of_view_is_rejected_not_misdetected(kind):
    """Found where fully visible; cut by the image border (or covered), the view is rejected with its reason."""
    spec = PLATES[kind]
    rig = robot_sim_plate.example_raw_rig(np.random.default_rng(SEED), size=(640, 480))
    inside = robot_sim_plate.centred_plate_pose(spec, (0.0, 0.0, 0.15), (math.pi, 0.0, 0.0))
    cut = robot_sim_plate.centred_plate_pose(spec, (0.33, 0.0, 0.15), (math.pi, 0.0, 0.0))
    pairs = [(name, *robot_sim_plate.render_plate_pair(rig, T, spec, lighting=LIGHT)) for name, T in
             (("inside", inside), ("cut", cut))]
    covered = pairs[0][2].copy()
    truth = robot_sim_plate.plate_points_image(rig, inside, spec, "right")
    u, v = np.round(truth[spec.count // 2]).astype(int)
    covered[v - 40:v + 40, u - 40:u + 40] = 60                 # a hand over the middle of the plate
    pairs.append(("covered", pairs[0][1], covered))
    found = {d.name: d for d in detect_pairs(pairs, spec)}
    assert found["inside"].usable
    assert not found["cut"].usable and "not found in the" in found["cut"].reason
    assert not found["covered"].usable and found["covered"].reason.endswith("not found in the right image")

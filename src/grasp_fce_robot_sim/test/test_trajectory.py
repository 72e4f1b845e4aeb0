"""Trajectories: the article's 3-4-5 timing (Eq 36), a_max respected, ruckig options, joint sampling."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from grasp_fce_robot_sim.robot.kinematics import ParallelRobotKinematics, ToolPose, UnreachableError
from grasp_fce_robot_sim.robot.robot_config import RobotConfig
from grasp_fce_robot_sim.robot.trajectory import (
    Phase,
    Poly345Segment,
    eq37_window,
    pick_path,
    pick_trajectory,
    poly345,
    poly345_duration,
    poly345_path_time,
    sample_joint_trajectory,
    segment_time_a_to_d,
)

CFG = RobotConfig()
HOME = ToolPose(*CFG.path.home, 0.0)
GRASP = np.array([0.12, -0.08, 0.06])


def motion(profile: str, jerk: float = 60.0):
    return replace(CFG.motion, profile=profile, jerk_max=jerk)


def test_article_segment_times():
    assert poly345_duration(0.4, 6.0) == pytest.approx(0.6204, abs=5e-5)
    assert poly345_duration(1.0, 6.0) == pytest.approx(0.9809, abs=5e-5)
    assert poly345_path_time([0.4, 1.0, 0.4], 6.0) == pytest.approx(2.2218, abs=5e-5)


def test_poly345_shape():
    s, ds, dds, ddds = poly345(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ds, [0.0, 1.875, 0.0])
    np.testing.assert_allclose(dds, [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ddds[[0, 2]], [60.0, 60.0])
    tau = 0.5 - math.sqrt(3) / 6              # 0.2113
    assert poly345(tau)[2] == pytest.approx(10 / math.sqrt(3))


def test_a_to_d_time_and_acceleration_bound():
    traj, pp = pick_trajectory(HOME, GRASP, 0.3, CFG.path, motion("poly345"))
    assert segment_time_a_to_d(traj) == pytest.approx(2.2218, abs=5e-5)
    assert pp.b.z - pp.a.z == pytest.approx(0.4)
    assert math.dist((pp.b.x, pp.b.y), (pp.c.x, pp.c.y)) == pytest.approx(1.0)
    peak = 0.0
    for t in np.arange(0.0, traj.duration, 1e-3):
        peak = max(peak, float(np.linalg.norm(traj.sample(float(t)).acceleration)))
    assert peak <= 6.0 + 1e-9
    assert peak == pytest.approx(6.0, rel=1e-3)     # the bound is reached, not just respected


def test_path_passes_the_corners():
    traj, pp = pick_trajectory(HOME, GRASP, 0.3, CFG.path, motion("poly345"))
    ends = {}
    for start, seg in zip(traj.starts, traj.segments, strict=True):
        ends.setdefault(seg.phase, []).append(traj.sample(start + seg.duration))
    np.testing.assert_allclose(ends[Phase.APPROACH][-1].position, GRASP, atol=1e-12)
    np.testing.assert_allclose(ends[Phase.GRASP][-1].position, GRASP, atol=1e-12)
    np.testing.assert_allclose(ends[Phase.LIFT][-1].position, pp.b.position(), atol=1e-12)
    np.testing.assert_allclose(ends[Phase.TRANSFER][-1].position, pp.c.position(), atol=1e-12)
    np.testing.assert_allclose(ends[Phase.LOWER][-1].position, pp.d.position(), atol=1e-12)
    np.testing.assert_allclose(ends[Phase.RETURN][-1].position, pp.c.position(), atol=1e-12)
    assert ends[Phase.GRASP][-1].yaw == pytest.approx(0.3)
    # Grasp and release are standing still.
    grasp_seg = next(i for i, s in enumerate(traj.segments) if s.phase == Phase.GRASP)
    mid = traj.starts[grasp_seg] + 0.5 * traj.segments[grasp_seg].duration
    assert np.linalg.norm(traj.sample(mid).velocity) == 0.0


def test_eq37_window_poly345():
    traj, _ = pick_trajectory(HOME, GRASP, 0.0, CFG.path, motion("poly345"))
    expected = poly345_duration(1.0, 6) + 2 * poly345_duration(0.4, 6) + CFG.motion.release_time
    assert eq37_window(traj, CFG.motion.release_time) == pytest.approx(expected)


@pytest.mark.parametrize(("jerk", "expected"), [(60.0, 2.175), (100.0, 2.038), (0.0, 1.849)])
def test_ruckig_a_to_d(jerk, expected):
    traj, _ = pick_trajectory(HOME, GRASP, 0.0, CFG.path, motion("ruckig", jerk))
    assert segment_time_a_to_d(traj) == pytest.approx(expected, abs=1e-3)
    assert traj.peak_acceleration(1e-3) <= 6.0 * (1 + 1e-6)


def test_blended_corners_faster_and_within_limits():
    plain, pp = pick_trajectory(HOME, GRASP, 0.0, CFG.path, motion("ruckig", 60.0))
    blended, _ = pick_trajectory(HOME, GRASP, 0.0, CFG.path, motion("ruckig_blended", 60.0))
    assert blended.duration < plain.duration - 0.1
    assert blended.peak_acceleration(5e-4) <= 6.0 * (1 + 1e-6)
    # The corner cut stays within the allowed deviation, and A and D are still reached exactly.
    ts = np.arange(0.0, blended.duration, 1e-3)
    pts = np.array([blended.sample(float(t)).position for t in ts])
    dist_b = np.min(np.linalg.norm(pts - pp.b.position(), axis=1))
    assert 0.0 < dist_b <= CFG.motion.blend_max_deviation + 1e-6
    assert np.min(np.linalg.norm(pts - GRASP, axis=1)) < 1e-9
    assert np.min(np.linalg.norm(pts - pp.d.position(), axis=1)) < 1e-9


def test_yaw_limits_stretch_the_segment():
    seg = Poly345Segment(ToolPose(0, 0, 0, 0.0), ToolPose(0.0, 0.0, 0.01, 1.5), Phase.APPROACH, CFG.motion)
    assert seg.duration == pytest.approx(poly345_duration(1.5, CFG.motion.yaw_acc_max))


def test_joint_sampling_round_trip():
    cfg = RobotConfig()
    kin = ParallelRobotKinematics(cfg.geometry, cfg.limits)
    traj, _ = pick_trajectory(HOME, GRASP, 0.4, cfg.path, motion("poly345"))
    jt = sample_joint_trajectory(traj, kin, 100.0)
    assert jt.times[0] == 0.0 and jt.times[-1] == pytest.approx(traj.duration)
    assert np.all(np.diff(jt.times) > 0.004)
    for k in range(0, len(jt.times), 37):
        back = kin.forward(jt.positions[k])
        np.testing.assert_allclose([back.x, back.y, back.z + cfg.geometry.base_height],
                                   jt.tool[k, :3], atol=1e-6)
    assert jt.phases[0] == Phase.APPROACH and jt.phases[-1] == Phase.RETURN


def test_unreachable_path_refused_with_phase():
    cfg = RobotConfig()
    kin = ParallelRobotKinematics(cfg.geometry, cfg.limits)
    # A grasp at the edge of the belt whose tray point falls outside the workspace.
    traj, _ = pick_trajectory(HOME, np.array([0.0, -0.45, 0.05]), 0.0, cfg.path, motion("poly345"))
    with pytest.raises(UnreachableError, match=r"TRANSFER|LOWER"):
        sample_joint_trajectory(traj, kin, 50.0)


def test_pick_path_fixed_place():
    path = replace(CFG.path, place_mode="fixed", place_xy=(0.2, -0.9))
    pp = pick_path(GRASP, 0.0, path)
    assert (pp.c.x, pp.c.y, pp.c.z) == pytest.approx((0.2, -0.9, GRASP[2] + 0.4))
    assert pp.d.z == pytest.approx(GRASP[2])


def test_samples_at_the_control_rate_stay_within_a_max():
    # The positions the robot is commanded with (100 Hz): their second differences never exceed a_max.
    traj, _ = pick_trajectory(HOME, GRASP, 0.3, CFG.path, motion("poly345"))
    dt = 1.0 / CFG.motion.control_rate
    ts = np.arange(0.0, traj.duration, dt)
    pts = np.array([traj.sample(float(t)).position for t in ts])
    acc = np.linalg.norm(np.diff(pts, 2, axis=0), axis=1) / dt**2
    assert acc.max() <= CFG.motion.a_max * (1 + 1e-9)
    assert acc.max() > 0.95 * CFG.motion.a_max

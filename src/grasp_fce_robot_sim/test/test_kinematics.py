"""Kinematics of the 4-R(2-SS) robot: IK (closed form) then FK (Newton) returns the pose; refusals name why."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from grasp_fce_common.parameter_file import find_config
from grasp_fce_robot_sim.robot.kinematics import ParallelRobotKinematics, ToolPose, UnreachableError, wrap_grasp_yaw
from grasp_fce_robot_sim.robot.robot_config import ConfigError, RobotConfig, config_from_flat, load_robot_config


@pytest.fixture(scope="module")
def kin() -> ParallelRobotKinematics:
    cfg = load_robot_config(find_config("robot.yaml", "grasp_fce_robot_sim"))
    return ParallelRobotKinematics(cfg.geometry, cfg.limits)


def test_ik_then_fk_returns_pose_over_workspace_grid(kin):
    poses = kin.workspace_grid(n_xy=9, n_z=5, yaws=(-1.5, 0.0, 0.8, 1.5))
    assert len(poses) > 500
    worst = 0.0
    for pose in poses:
        joints = kin.joint_angles(pose)
        back = kin.forward(joints)
        err = math.dist((pose.x, pose.y, pose.z), (back.x, back.y, back.z))
        worst = max(worst, err)
        assert err < 1e-6, (pose, back)
        assert abs(back.yaw - pose.yaw) < 1e-6
    assert worst < 1e-6


def test_ik_satisfies_rod_lengths(kin):
    pose = ToolPose(0.4, -0.7, -1.6, 0.5)
    sol = kin.inverse(pose)
    rods = np.linalg.norm(sol.elbows - sol.attachments, axis=1)
    np.testing.assert_allclose(rods, kin.geometry.forearm_length, atol=1e-12)
    arms = np.linalg.norm(sol.elbows - kin.actuators, axis=1)
    np.testing.assert_allclose(arms, kin.geometry.arm_length, atol=1e-12)


def test_symmetric_pose_gives_equal_angles(kin):
    joints = kin.joint_angles(ToolPose(0.0, 0.0, -1.7, 0.0))
    np.testing.assert_allclose(joints, joints[0], atol=1e-12)


def test_yaw_is_made_by_the_plate_mechanism(kin):
    # Yaw only shears the sub-platforms along y: each moves by s/2 = yaw / (2 ratio), in opposite senses.
    c0 = kin.attachment_points(ToolPose(0.1, 0.2, -1.6, 0.0))
    c1 = kin.attachment_points(ToolPose(0.1, 0.2, -1.6, 0.4))
    s = 0.4 / kin.geometry.rotation_ratio
    np.testing.assert_allclose(c1[:, 1] - c0[:, 1], kin.sx * s / 2, atol=1e-12)
    np.testing.assert_allclose(c1[:, [0, 2]], c0[:, [0, 2]], atol=1e-12)
    assert not np.allclose(kin.joint_angles(ToolPose(0.1, 0.2, -1.6, 0.0)),
                           kin.joint_angles(ToolPose(0.1, 0.2, -1.6, 0.4)))


def test_belt_area_and_tray_reachable(kin):
    cfg = RobotConfig()
    h = cfg.geometry.base_height
    for x in (-0.4, 0.0, 0.4):
        for y in (-0.26, 0.26):
            for z in (0.0, 0.2):
                for yaw in (-math.pi / 2, math.pi / 2 - 1e-9):
                    for dy, dz in ((0, 0), (0, 0.4), (-1.0, 0.4), (-1.0, 0.0)):     # A, B, C, D
                        assert kin.reachable(ToolPose(x, y + dy, z + dz - h, yaw)) is None


def test_outside_cylinder_refused(kin):
    with pytest.raises(UnreachableError, match="radius"):
        kin.inverse(ToolPose(1.4, 0.0, -1.6))
    with pytest.raises(UnreachableError, match="z"):
        kin.inverse(ToolPose(0.0, 0.0, -2.2))
    with pytest.raises(UnreachableError, match="yaw"):
        kin.inverse(ToolPose(0.0, 0.0, -1.6, 3.0))


def test_chain_conditions_name_the_chain():
    cfg = RobotConfig()
    wide = replace(cfg.limits, workspace_radius=10.0, workspace_z_min=-10.0, workspace_z_max=-0.01)
    kin = ParallelRobotKinematics(cfg.geometry, wide)
    # Far out along chain 1's direction (+x +y): the forearm cannot reach (K^2 > a^2 + b^2).
    with pytest.raises(UnreachableError, match=r"K\^2 > a\^2 \+ b\^2") as exc:
        kin.inverse(ToolPose(2.5, 2.5, -1.0))
    assert exc.value.chain in (1, 2, 4)
    # Low at the centre the arms point down more than a tightened limit allows.
    tight = replace(wide, actuator_max_deg=10.0)
    with pytest.raises(UnreachableError, match=r"chain \d: actuator angle .* outside the joint limits"):
        ParallelRobotKinematics(cfg.geometry, tight).inverse(ToolPose(0.0, 0.0, -2.0))


def test_forward_refuses_impossible_angles(kin):
    with pytest.raises(ValueError):
        kin.forward(np.radians([-90.0, 90.0, -90.0, 90.0]))


def test_wrap_grasp_yaw():
    assert wrap_grasp_yaw(math.pi) == pytest.approx(0.0, abs=1e-12)
    assert wrap_grasp_yaw(3 * math.pi / 4) == pytest.approx(-math.pi / 4)
    assert -math.pi / 2 <= wrap_grasp_yaw(-math.pi / 2) < math.pi / 2


def test_config_validation_names_the_parameter():
    with pytest.raises(ConfigError, match=r"geometry.forearm_length"):
        config_from_flat({"geometry.forearm_length": 0.5})
    with pytest.raises(ConfigError, match=r"motion.profile"):
        config_from_flat({"motion.profile": "trapezoid"})
    with pytest.raises(ConfigError, match="unknown"):
        config_from_flat({"motion.amax": 6.0})
    with pytest.raises(ConfigError, match=r"motion.a_max"):
        config_from_flat({"motion.a_max": -1.0})
    assert config_from_flat({"motion.a_max": 3}).motion.a_max == 3.0


def test_config_file_bad_value(tmp_path):
    bad = tmp_path / "robot.yaml"
    bad.write_text("/robot_sim_node:\n  ros__parameters:\n    path:\n      s_bc: -1.0\n")
    with pytest.raises(ConfigError, match=r"robot.yaml: path.s_bc"):
        load_robot_config(bad)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_KIN = ParallelRobotKinematics(RobotConfig().geometry, RobotConfig().limits)


@settings(max_examples=150, deadline=None)
@given(r=st.floats(0.0, 1.35), phi=st.floats(-math.pi, math.pi), z=st.floats(-2.0, -1.3),
       yaw=st.floats(-math.pi / 2, math.pi / 2))
def test_ik_fk_round_trip_anywhere_in_the_cylinder(r, phi, z, yaw):
    pose = ToolPose(r * math.cos(phi), r * math.sin(phi), z, yaw)
    back = _KIN.forward(_KIN.joint_angles(pose))
    assert math.dist((pose.x, pose.y, pose.z), (back.x, back.y, back.z)) < 1e-6
    assert abs(back.yaw - yaw) < 1e-6

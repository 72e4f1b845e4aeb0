"""Retry poses through the topic chain: perception_node -> evaluator_node -> robot_sim_node's conversion.

A stereo pair rendered by the simulated world goes to perception_node (the shipped parameter files);
its ClusterFactorArray carries, per cluster, the grasp planner's score and its alternative grasp
poses; evaluator_node forwards them into every GraspTarget; the robot's conversion turns them into
world-frame retry poses (docs/robot.md, "Retries"; docs/interfaces.md).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from topic_chain import perception_evaluator_chain  # noqa: E402

from grasp_fce_common.pose import jaw_yaw_gap  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"


def _yaw_gap_deg(a: float, b: float) -> float:
    return math.degrees(jaw_yaw_gap(a, b))


def _xyz(p) -> np.ndarray:
    return np.array([p.x, p.y, p.z], dtype=float)


def test_alternative_grasp_poses_survive_perception_evaluator_and_robot(ros_context, spin):
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel
    from grasp_fce_robot_sim.node.ros_messages import targets_from_msg
    from grasp_fce_robot_sim.robot.robot_config import load_robot_config
    from grasp_fce_robot_sim.world.renderer import StereoRenderer
    from grasp_fce_robot_sim.world.scene_generator import generate_batch

    cam = StereoCameraModel.load(CONFIG / "camera.yaml")
    world = generate_batch("mixed", 1, 1)
    frame = StereoRenderer(cam).render(world)
    robot = load_robot_config(CONFIG / "gripper.yaml", CONFIG / "robot.yaml")
    got, ranked = perception_evaluator_chain(ros_context, spin, frame.left, frame.right, cam, 40, "alternatives_probe")
    assert ranked.header.stamp.sec == got.header.stamp.sec == 40
    shift_mm = robot.cycle.retry_min_shift * 1000.0
    turn_deg = robot.cycle.retry_min_yaw_deg
    with_alternatives = 0
    for c in got.clusters:
        n = len(c.alternative_grasp_points)
        assert len(c.alternative_grasp_yaws) == len(c.alternative_grasp_scores) == n
        with_alternatives += n > 0
        poses = [(_xyz(c.grasp_point), c.grasp_yaw)] + [
            (_xyz(p), y) for p, y in zip(c.alternative_grasp_points, c.alternative_grasp_yaws, strict=True)]
        for i in range(1, len(poses)):          # each one a retry the robot would not call a repeat
            for j in range(i):
                gap = float(np.linalg.norm(poses[i][0] - poses[j][0])) * 1000.0
                assert gap > shift_mm or _yaw_gap_deg(poses[i][1], poses[j][1]) > turn_deg, (c.id, i, j)
        assert list(c.alternative_grasp_scores) == sorted(c.alternative_grasp_scores, reverse=True)
        assert math.isfinite(c.grasp_score)
    assert with_alternatives >= 1, "no cluster got an alternative grasp pose"
    by_id = {c.id: c for c in got.clusters}
    assert {t.cluster_id for t in ranked.targets} == set(by_id)
    for t in ranked.targets:                    # forwarded unchanged by the evaluator
        c = by_id[t.cluster_id]
        assert t.grasp_score == c.grasp_score
        assert [_xyz(p).tolist() for p in t.alternative_grasp_points] == \
            [_xyz(p).tolist() for p in c.alternative_grasp_points]
        assert list(t.alternative_grasp_yaws) == list(c.alternative_grasp_yaws)
        assert list(t.alternative_grasp_scores) == list(c.alternative_grasp_scores)
    converted, refused = targets_from_msg(ranked, robot.geometry.base_height)
    assert not refused and len(converted) == len(ranked.targets)
    for t, msg in zip(converted, ranked.targets, strict=True):
        assert len(t.alternatives) == len(msg.alternative_grasp_points)
        assert t.plan_score == msg.grasp_score
        for (point, yaw, score), p, y, s in zip(t.alternatives, msg.alternative_grasp_points,
                                                msg.alternative_grasp_yaws, msg.alternative_grasp_scores,
                                                strict=True):
            assert np.allclose(point, _xyz(p)) and yaw == y and score == s     # grasp frame "world"

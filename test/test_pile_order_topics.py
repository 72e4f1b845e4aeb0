"""The pile order through the topic chain: perception_node -> evaluator_node -> robot_sim_node's conversion.

A stereo pair of a pile where one cluster rests on another (mixed, seed 1, batch 3: world cluster 4
lies on cluster 3) goes to perception_node with the shipped parameter files; its ClusterFactorArray
names, for the lower cluster, the cluster seen lying on it (`lying_on_it`, docs/perception.md,
"Pile order"); evaluator_node forwards it into the GraspTarget; the robot's conversion keeps it, and
its queue with cycle.pile_order takes the upper cluster first (docs/robot.md, "Pile order").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from topic_chain import perception_evaluator_chain  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CONFIG = Path(__file__).resolve().parents[1] / "config"


def test_a_cluster_lying_on_another_is_named_forwarded_and_taken_first(ros_context, spin):
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel
    from grasp_fce_robot_sim.node.ros_messages import targets_from_msg
    from grasp_fce_robot_sim.robot.grasp_outcome import match_cluster
    from grasp_fce_robot_sim.robot.robot_config import load_robot_config
    from grasp_fce_robot_sim.robot.target_queue import TargetBatch, TargetQueue
    from grasp_fce_robot_sim.world.renderer import StereoRenderer
    from grasp_fce_robot_sim.world.scene_generator import generate_batch

    cam = StereoCameraModel.load(CONFIG / "camera.yaml")
    world = generate_batch("mixed", 1, 3)
    assert 4 in world.supported_by_me(3)
    frame = StereoRenderer(cam).render(world)
    robot = load_robot_config(CONFIG / "gripper.yaml", CONFIG / "robot.yaml")
    assert robot.cycle.pile_order
    got, ranked = perception_evaluator_chain(ros_context, spin, frame.left, frame.right, cam, 41, "pile_order_probe")

    tol, mode = robot.cycle.grasp_match_tolerance, robot.cycle.match_mode
    where = {c.id: np.array([c.grasp_point.x, c.grasp_point.y, c.grasp_point.z]) for c in got.clusters}
    world_id = {cid: match_cluster(world, 0, p, tol, mode)[0] for cid, p in where.items()}
    pairs = {(world_id[u], world_id[c.id]) for c in got.clusters for u in c.lying_on_it}
    assert (4, 3) in pairs, f"published 'lies on' pairs (upper, lower) in world ids: {pairs}"
    by_id = {c.id: c for c in got.clusters}
    for t in ranked.targets:                    # forwarded unchanged by the evaluator
        assert list(t.lying_on_it) == list(by_id[t.cluster_id].lying_on_it)
        assert t.visible_area_px == by_id[t.cluster_id].visible_area_px
    for cid in (3, 4):                          # the region's area against the renderer's visible area
        (c,) = [c for c in got.clusters if world_id[c.id] == cid]
        assert 0.5 < c.visible_area_px / frame.visible_area_px[cid] < 1.5, (cid, c.visible_area_px)
    converted, refused = targets_from_msg(ranked, robot.geometry.base_height)
    assert not refused
    assert [tg.lying_on for tg in converted] == [tuple(t.lying_on_it) for t in ranked.targets]
    assert [tg.visible_area_px for tg in converted] == [t.visible_area_px for t in ranked.targets]
    queue = TargetQueue(lambda tg: None, robot.cycle.max_attempts, pile_order=True)
    queue.new_batch(0)
    accepted = queue.submit(TargetBatch(0, tuple(converted)), robot_moving=False).accepted
    order = [world_id[tg.cluster_id] for tg in accepted]
    assert order.index(4) < order.index(3), f"accepted order in world ids: {order}"


def test_an_unpublished_cluster_lying_on_a_target_is_counted_forwarded_and_taken_last(ros_context, spin):
    """mixed, seed 1, batch 1: regions seen without a visible stalk lie on two of the published clusters.
    perception_node counts them (`unpublished_lying_on_it`), evaluator_node forwards the count, the robot's
    conversion keeps it, and its queue with cycle.pile_order_unpublished takes the clear targets first."""
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel
    from grasp_fce_robot_sim.node.ros_messages import targets_from_msg
    from grasp_fce_robot_sim.robot.robot_config import load_robot_config
    from grasp_fce_robot_sim.robot.target_queue import TargetBatch, TargetQueue
    from grasp_fce_robot_sim.world.renderer import StereoRenderer
    from grasp_fce_robot_sim.world.scene_generator import generate_batch

    cam = StereoCameraModel.load(CONFIG / "camera.yaml")
    frame = StereoRenderer(cam).render(generate_batch("mixed", 1, 1))
    robot = load_robot_config(CONFIG / "gripper.yaml", CONFIG / "robot.yaml")
    assert robot.cycle.pile_order and robot.cycle.pile_order_unpublished
    got, ranked = perception_evaluator_chain(ros_context, spin, frame.left, frame.right, cam, 43, "unpublished_probe")
    counts = {c.id: int(c.unpublished_lying_on_it) for c in got.clusters}
    assert any(counts.values()) and not all(counts.values()), f"unpublished regions on each cluster: {counts}"
    for t in ranked.targets:                    # forwarded unchanged by the evaluator
        assert int(t.unpublished_lying_on_it) == counts[t.cluster_id]
    converted, refused = targets_from_msg(ranked, robot.geometry.base_height)
    assert not refused
    assert [tg.unpublished_on for tg in converted] == [counts[tg.cluster_id] for tg in converted]
    queue = TargetQueue(lambda tg: None, robot.cycle.max_attempts, pile_order=True, pile_order_unpublished=True)
    queue.new_batch(0)
    accepted = queue.submit(TargetBatch(0, tuple(converted)), robot_moving=False).accepted
    carrying = [tg.unpublished_on > 0 for tg in accepted]
    assert not carrying[0] and carrying == sorted(carrying), f"accepted (carrying an unpublished region): {carrying}"

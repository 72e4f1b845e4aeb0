"""Grasp outcome rules against true geometry: collision, too low, too short, pinned, damage, not found."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fake_world import FakeWorld, blob

from grasp_fce_common.gripper import GripperGeometry
from grasp_fce_robot_sim.robot.grasp_outcome import (
    PickResult,
    distance_to_polyline,
    evaluate_grasp,
    execute_grasp,
    match_cluster,
)
from grasp_fce_robot_sim.robot.robot_config import OutcomeConfig

G = GripperGeometry()          # g 8, l 40, w 24, h 30 mm (config/gripper.yaml)
OC = OutcomeConfig()


def grasp_mid(cluster):
    a, b = cluster.stalk_a, cluster.stalk_b
    d = a - b
    return 0.5 * (a + b), math.atan2(d[1], d[0])


def test_free_cluster_succeeds_and_is_removed():
    target = blob(1, (0.10, 0.0, 0.012))
    world = FakeWorld([target])
    p, yaw = grasp_mid(target)
    out = execute_grasp(world, 1, p, yaw, G, OC)
    assert out.result == PickResult.SUCCESS and out.success
    assert 1 not in world.clusters and out.damaged == []


def test_finger_collision_with_a_neighbour():
    target = blob(1, (0.10, 0.0, 0.012))
    p, yaw = grasp_mid(target)
    # One berry of cluster 2 beside the stalk, where a finger (12..20 mm across it) comes down.
    beside = blob(2, (p[0], p[1] + 0.020, p[2]), n=1)
    world = FakeWorld([target, beside])
    out = execute_grasp(world, 1, p, yaw, G, OC)
    assert out.result == PickResult.FAILED_FINGER_COLLISION
    assert out.obstacle_ids == [2]
    assert 1 in world.clusters                    # a failed grasp leaves the world unchanged
    # Moved 15 mm further out the berry (radius 10 mm) clears the finger (outer face at 20 mm).
    world2 = FakeWorld([target, blob(2, (p[0], p[1] + 0.0305, p[2]), n=1)])
    assert evaluate_grasp(world2, 1, p, yaw, G, OC).result == PickResult.SUCCESS


def test_berry_lying_on_the_stalk_blocks_the_jaw():
    target = blob(1, (0.10, 0.0, 0.012))
    p, yaw = grasp_mid(target)
    on_top = blob(2, (p[0], p[1], p[2] + 0.013), n=1)
    world = FakeWorld([target, on_top], rests_on={2: {1}})
    assert evaluate_grasp(world, 1, p, yaw, G, OC).result == PickResult.FAILED_FINGER_COLLISION


def test_stalk_too_low():
    low = blob(1, (0.10, 0.0, 0.012), stalk=((0.00, 0.0, 0.004), (0.085, 0.0, 0.004)))
    world = FakeWorld([low])
    p = np.array([0.030, 0.0, 0.004])          # underside 2 mm above the belt < 3 mm
    out = evaluate_grasp(world, 1, p, 0.0, G, OC)
    assert out.result == PickResult.FAILED_STALK_TOO_LOW
    assert "2.0 mm" in out.detail


def test_stalk_too_short_for_the_fingers():
    # 8 mm of stalk, far from the berries: less than 10 mm between the fingers.
    short = blob(1, (0.20, 0.0, 0.012), stalk=((0.100, 0.0, 0.03), (0.108, 0.0, 0.03)))
    out = evaluate_grasp(FakeWorld([short]), 1, np.array([0.104, 0.0, 0.03]), 0.0, G, OC)
    assert out.result == PickResult.FAILED_STALK_TOO_SHORT
    assert "between the fingers" in out.detail


def test_short_free_stalk_makes_the_fingers_touch_own_berries():
    # 20 mm stalk ending at the first berry: the 40 mm jaw reaches over the cluster's own berries.
    c = blob(1, (0.10, 0.0, 0.02), stalk=((0.070, 0.0, 0.03), (0.090, 0.0, 0.03)))
    out = evaluate_grasp(FakeWorld([c]), 1, np.array([0.080, 0.0, 0.03]), 0.0, G, OC)
    assert out.result == PickResult.FAILED_STALK_TOO_SHORT
    assert "own berries" in out.detail
    relaxed = OutcomeConfig(check_own_berries=False)
    assert evaluate_grasp(FakeWorld([c]), 1, np.array([0.080, 0.0, 0.03]), 0.0, G, relaxed).success


def test_pinned_by_a_cluster_on_its_shoulder():
    target = blob(1, (0.10, 0.0, 0.012))
    p, yaw = grasp_mid(target)
    b = target.stalk_b
    upper = blob(2, (b[0] + 0.008, 0.0, b[2] + 0.015), n=3, mass_g=100.0)
    world = FakeWorld([target, upper], rests_on={2: {1}})
    out = execute_grasp(world, 1, p, yaw, G, OC)
    assert out.result == PickResult.FAILED_PINNED and out.obstacle_ids == [2]
    assert set(world.clusters) == {1, 2}


def test_pinned_by_weight():
    target = blob(1, (0.10, 0.0, 0.012), mass_g=250.0)
    p, yaw = grasp_mid(target)
    heavy = blob(2, (0.155, 0.0, 0.032), n=4, mass_g=400.0)     # on its tip, far from B
    out = evaluate_grasp(FakeWorld([target, heavy], rests_on={2: {1}}), 1, p, yaw, G, OC)
    assert out.result == PickResult.FAILED_PINNED and "400 g" in out.detail


def test_picking_the_lower_cluster_damages_the_upper_one():
    target = blob(1, (0.10, 0.0, 0.012), mass_g=300.0)
    p, yaw = grasp_mid(target)
    light = blob(2, (0.155, 0.0, 0.032), n=4, mass_g=150.0)
    world = FakeWorld([target, light], rests_on={2: {1}})
    z_before = world.clusters[2].berry_centres[:, 2].copy()
    out = execute_grasp(world, 1, p, yaw, G, OC)
    assert out.success and out.damaged == [2] and out.moved == [2]
    assert "damaged" in out.detail
    assert set(world.clusters) == {2}
    assert np.all(world.clusters[2].berry_centres[:, 2] < z_before)   # it fell
    # Picking the upper one first damages nothing.
    target = blob(1, (0.10, 0.0, 0.012))
    light = blob(2, (0.155, 0.0, 0.032), n=4, mass_g=150.0,
                 stalk=((0.230, 0.0, 0.05), (0.290, 0.0, 0.05)))
    world = FakeWorld([target, light], rests_on={2: {1}})
    out = execute_grasp(world, 2, np.array([0.26, 0.0, 0.05]), 0.0, G, OC)
    assert out.success and out.damaged == []


def test_not_found():
    target = blob(1, (0.10, 0.0, 0.012))
    world = FakeWorld([target])
    p, yaw = grasp_mid(target)
    assert evaluate_grasp(world, 7, p, yaw, G, OC).result == PickResult.FAILED_NOT_FOUND
    far = p + np.array([0.0, 0.05, 0.0])
    out = evaluate_grasp(world, 1, far, yaw, G, OC)
    assert out.result == PickResult.FAILED_NOT_FOUND and "50 mm" in out.detail
    assert match_cluster(world, 7, p, 0.03, mode="nearest_stalk") == (1, "")


def test_distance_to_polyline():
    line = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    assert distance_to_polyline(np.array([0.5, 0.2, 0.0]), line) == pytest.approx(0.2)
    assert distance_to_polyline(np.array([1.3, 0.5, 0.0]), line) == pytest.approx(0.3)
    assert distance_to_polyline(np.array([-1.0, 0.0, 0.0]), line) == pytest.approx(1.0)


# --- against the real simulated world ------------------------------------------------------------
scene_generator = pytest.importorskip("grasp_fce_robot_sim.world.scene_generator")


def _stalk_grasp(cl):
    a, b = cl.stalk_a, cl.stalk_b
    d = a - b
    return 0.5 * (a + b), math.atan2(d[1], d[0])


def test_real_world_lower_pick_damages_upper_and_updates_world():
    found = None
    for seed in range(40):
        world = scene_generator.generate_batch("position_constraints", seed, 1)
        for cid, cl in world.clusters.items():
            if not world.supported_by_me(cid):
                continue
            p, yaw = _stalk_grasp(cl)
            if evaluate_grasp(world, cid, p, yaw, G, OC).success:
                found = (world, cid, p, yaw)
                break
        if found:
            break
    assert found, "no seed gives a graspable cluster with another on it"
    world, cid, p, yaw = found
    upper = world.supported_by_me(cid)
    z_before = {u: world.clusters[u].berry_centres[:, 2].mean() for u in upper}
    out = execute_grasp(world, cid, p, yaw, G, OC)
    assert out.success
    assert upper <= set(out.damaged)
    assert cid not in world.clusters and cid in world.removed
    for u in upper:
        assert world.clusters[u].berry_centres[:, 2].mean() < z_before[u]    # fell lower


def test_real_world_outcomes_are_all_judged():
    counts = dict.fromkeys(PickResult, 0)
    for seed in range(3):
        world = scene_generator.generate_batch("mixed", seed, 1)
        for cid in sorted(world.clusters):
            cl = world.clusters[cid]
            p, yaw = _stalk_grasp(cl)
            counts[evaluate_grasp(world, cid, p, yaw, G, OC).result] += 1
    assert counts[PickResult.SUCCESS] > 0
    assert counts[PickResult.FAILED_NOT_FOUND] == 0      # the true stalk midpoint is always found


def test_match_modes():
    a, b = blob(1, (0.10, 0.0, 0.012)), blob(2, (-0.20, 0.15, 0.012))
    world = FakeWorld([a, b])
    p_b, _ = grasp_mid(b)
    assert match_cluster(world, 1, p_b, 0.03, mode="id")[0] == 0               # id 1, but at cluster 2's stalk
    assert match_cluster(world, 1, p_b, 0.03, mode="id_then_nearest") == (2, "")
    assert match_cluster(world, 2, p_b, 0.03, mode="id_then_nearest") == (2, "")
    cid, why = match_cluster(world, 1, p_b + np.array([0.0, 0.2, 0.0]), 0.03, mode="id_then_nearest")
    assert cid == 0 and "no stalk within 30 mm" in why

"""The reference grasp order on hand-built worlds whose correct order is known (priority_oracle)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from fake_world import FakeWorld, blob

from grasp_fce_common.gripper import GripperGeometry
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult
from grasp_fce_robot_sim.robot.priority_oracle import (
    GraspPose,
    OracleConfig,
    oracle_order,
    simulate_order,
)
from grasp_fce_robot_sim.robot.robot_config import OutcomeConfig

G = GripperGeometry()
OC = OutcomeConfig()


def grasp_mid(cluster) -> GraspPose:
    a, b = cluster.stalk_a, cluster.stalk_b
    d = a - b
    return GraspPose(0.5 * (a + b), math.atan2(d[1], d[0]))


def grasps_of(world) -> dict[int, GraspPose]:
    return {cid: grasp_mid(c) for cid, c in world.clusters.items()}


def pinned_pair() -> FakeWorld:
    """Cluster 2 lies on cluster 1's shoulder at its stalk: 1 is pinned until 2 is gone."""
    lower = blob(1, (0.10, 0.0, 0.012))
    b = lower.stalk_b
    upper = blob(2, (b[0] + 0.008, 0.0, b[2] + 0.015), n=3, mass_g=100.0)
    return FakeWorld([lower, upper], rests_on={2: {1}})


def test_top_of_a_stack_before_the_cluster_it_pins():
    world = pinned_pair()
    g = grasps_of(world)
    res = oracle_order(world, G, OC, g)
    assert res.order == [2, 1]
    assert res.successes == 2 and res.damaged == [] and res.ordering_faults() == []
    assert res.method == "exhaustive"
    # The other order: the lower pick fails (pinned) because it came too early.
    wrong = simulate_order(world, [1, 2], g, G, OC)
    assert wrong.steps[0].result == PickResult.FAILED_PINNED
    assert wrong.successes == 1 and wrong.ordering_faults() == [1]
    assert set(world.clusters) == {1, 2}            # the oracle and the simulation work on copies


def test_a_light_cluster_on_the_tip_is_taken_first_to_avoid_damage():
    lower = blob(1, (0.10, 0.0, 0.012), mass_g=300.0)
    light = blob(2, (0.155, 0.0, 0.032), n=4, mass_g=150.0, stalk=((0.230, 0.0, 0.05), (0.290, 0.0, 0.05)))
    world = FakeWorld([lower, light], rests_on={2: {1}})
    g = {1: grasp_mid(lower), 2: GraspPose(np.array([0.26, 0.0, 0.05]), 0.0)}
    res = oracle_order(world, G, OC, g)
    assert res.order == [2, 1] and res.damaged == [] and res.successes == 2
    worse = simulate_order(world, [1, 2], g, G, OC)
    assert worse.steps[0].success and worse.damaged == [2]


def test_the_obstacle_beside_a_stalk_goes_first():
    target = blob(1, (0.10, 0.0, 0.012))
    p = grasp_mid(target).point
    # A cluster whose berry stands where a finger of cluster 1's gripper comes down; its own stalk is free.
    beside = blob(2, (p[0], p[1] + 0.020, p[2]), n=1,
                  stalk=((p[0] + 0.05, 0.15, 0.03), (p[0] + 0.05, 0.09, 0.03)))
    world = FakeWorld([target, beside])
    g = grasps_of(world)
    assert simulate_order(world, [1, 2], g, G, OC).steps[0].result == PickResult.FAILED_FINGER_COLLISION
    res = oracle_order(world, G, OC, g)
    assert res.order == [2, 1] and res.successes == 2


def test_a_failing_cluster_is_attempted_last_and_a_tight_one_after_the_free_ones():
    free_far = blob(1, (0.30, 0.20, 0.012))
    short = blob(2, (0.30, -0.20, 0.012), stalk=((0.200, -0.2, 0.03), (0.208, -0.2, 0.03)))   # 8 mm stalk
    tight = blob(3, (0.10, 0.0, 0.012))
    p = grasp_mid(tight).point
    # A berry 1.5 mm outside the finger's reach (outer face 20 mm, radius 10 mm): the nominal grasp
    # succeeds, about half of the noisy ones (3 mm) do not.
    neighbour = blob(4, (p[0], p[1] + 0.0315, p[2]), n=1,
                     stalk=((p[0] + 0.05, 0.15, 0.03), (p[0] + 0.05, 0.09, 0.03)))
    world = FakeWorld([free_far, short, tight, neighbour])
    g = grasps_of(world)
    g[2] = GraspPose(np.array([0.204, -0.2, 0.03]), 0.0)
    res = oracle_order(world, G, OC, g, OracleConfig(noise_samples=32, seed=3))
    assert res.order[-1] == 2 and res.steps[-1].result == PickResult.FAILED_STALK_TOO_SHORT
    assert res.tiers[2] == 2 and res.tiers[3] == 0
    # Cluster 3 is grasped after its neighbour 4 is gone (then nothing is near its stalk any more),
    # never while the neighbour still makes the pick risky.
    assert res.order.index(4) < res.order.index(3)
    assert res.success_probability[3] == 1.0
    assert res.successes == 3
    # The success probability outranks travel: from a start right above cluster 3 the oracle still
    # takes the neighbour first.
    pair = FakeWorld([blob(3, (0.10, 0.0, 0.012)), blob(4, (p[0], p[1] + 0.0315, p[2]), n=1,
                                                        stalk=((p[0] + 0.05, 0.15, 0.03), (p[0] + 0.05, 0.09, 0.03)))])
    start = tuple(float(v) for v in grasp_mid(pair.clusters[3]).point + np.array([0.0, 0.0, 0.4]))
    res = oracle_order(pair, G, OC, grasps_of(pair), OracleConfig(noise_samples=32, seed=3, start=start))
    assert res.order == [4, 3]
    res = oracle_order(pair, G, OC, grasps_of(pair), OracleConfig(noise_samples=0, start=start))
    assert res.order == [3, 4]          # without the noise model both are sure picks: the nearer first


def test_travel_breaks_ties_between_equally_safe_picks():
    near = blob(1, (0.05, 0.0, 0.012))
    far = blob(2, (0.35, 0.0, 0.012))
    world = FakeWorld([far, near])
    res = oracle_order(world, G, OC, grasps_of(world), OracleConfig(start=(0.0, 0.0, 0.45)))
    assert res.order == [1, 2]
    res = oracle_order(world, G, OC, grasps_of(world), OracleConfig(start=(0.40, 0.0, 0.45)))
    assert res.order == [2, 1]
    assert res.steps[0].travel == pytest.approx(float(np.linalg.norm(grasp_mid(far).point - [0.40, 0.0, 0.45])))


def _chain_world() -> FakeWorld:
    """Three clusters: 3 pins 2 (shoulder), a light 4 lies on 1's tip, 5 stands beside 1's stalk."""
    c1 = blob(1, (0.10, 0.0, 0.012), mass_g=300.0)
    c4 = blob(4, (0.155, 0.0, 0.032), n=4, mass_g=150.0, stalk=((0.230, 0.0, 0.05), (0.290, 0.0, 0.05)))
    c2 = blob(2, (0.10, -0.20, 0.012))
    b = c2.stalk_b
    c3 = blob(3, (b[0] + 0.008, -0.20, b[2] + 0.015), n=3, mass_g=100.0)
    return FakeWorld([c1, c2, c3, c4], rests_on={4: {1}, 3: {2}})


def test_exhaustive_search_reaches_the_best_of_every_order():
    world = _chain_world()
    g = grasps_of(world)
    g[4] = GraspPose(np.array([0.26, 0.0, 0.05]), 0.0)
    best = max(
        (o.successes, -sum(len(s.damaged) for s in o.steps))
        for o in (simulate_order(world, list(p), g, G, OC) for p in itertools.permutations(sorted(world.clusters)))
    )
    ex = oracle_order(world, G, OC, g, OracleConfig(exhaustive_max=7, noise_samples=0))
    gr = oracle_order(world, G, OC, g, OracleConfig(exhaustive_max=0, noise_samples=0))
    assert ex.method == "exhaustive" and gr.method == "greedy"
    for res in (ex, gr):
        assert (res.successes, -sum(len(s.damaged) for s in res.steps)) == best == (4, 0)
        assert res.order.index(3) < res.order.index(2) and res.order.index(4) < res.order.index(1)
    # The order reported is the one that, executed, gives the same picks.
    again = simulate_order(world, ex.order, g, G, OC)
    assert [s.result for s in again.steps] == [s.result for s in ex.steps]


def test_errors_name_what_is_wrong():
    world = pinned_pair()
    with pytest.raises(ValueError, match=r"no grasp pose for cluster\(s\) \[2\]"):
        oracle_order(world, G, OC, {1: grasp_mid(world.clusters[1])})
    with pytest.raises(ValueError, match="not a permutation"):
        simulate_order(world, [1, 1], grasps_of(world), G, OC)
    with pytest.raises(ValueError, match="repeats an id"):
        simulate_order(world, [2, 2], grasps_of(world), G, OC, partial=True)
    with pytest.raises(ValueError, match="travel_reference"):
        OracleConfig(travel_reference="tray")
    with pytest.raises(ValueError, match="noise_xy_mm"):
        OracleConfig(noise_xy_mm=-1.0)


def test_a_partial_order_attempts_only_the_targeted_clusters():
    world = pinned_pair()
    out = simulate_order(world, [1], grasps_of(world), G, OC, partial=True)
    assert [s.cluster_id for s in out.steps] == [1] and out.steps[0].result == PickResult.FAILED_PINNED
    assert out.ordering_faults() == []          # nothing was removed after it


scene_generator = pytest.importorskip("grasp_fce_robot_sim.world.scene_generator")


def test_on_a_generated_batch_the_oracle_is_a_valid_and_reproducible_order():
    world = scene_generator.generate_batch("robot_pose", 1, 0)
    a = oracle_order(world, G, OC)
    b = oracle_order(world, G, OC)
    assert a.order == b.order and sorted(a.order) == sorted(world.clusters)
    assert a.ordering_faults() == []
    # The greedy search reaches the exhaustive optimum of successes and damage here.
    gr = oracle_order(world, G, OC, config=OracleConfig(exhaustive_max=0))
    assert (gr.successes, len(gr.damaged)) == (a.successes, len(a.damaged))

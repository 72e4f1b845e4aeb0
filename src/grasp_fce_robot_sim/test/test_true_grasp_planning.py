"""The grasp planner on the world's true geometry, judged by the outcome model (evaluate_grasp)."""

from __future__ import annotations

from collections import Counter
from functools import cache

import numpy as np
import pytest

from grasp_fce_common.gripper import GripperGeometry
from grasp_fce_perception.grasp_planner import GraspPlannerConfig
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult, evaluate_grasp
from grasp_fce_robot_sim.robot.priority_oracle import OracleConfig, oracle_order, true_grasp_poses
from grasp_fce_robot_sim.robot.robot_config import OutcomeConfig
from grasp_fce_robot_sim.robot.true_grasp_planning import planned_grasps, planner_config_for
from grasp_fce_robot_sim.world.scene_generator import generate_batch

G = GripperGeometry()
OC = OutcomeConfig()
GEOMETRIC = (PickResult.FAILED_STALK_TOO_SHORT, PickResult.FAILED_FINGER_COLLISION)
# seeds other than the ones the planner's defaults were looked at with (1, 2); stalk_features batches
# that generate fast (some take 5-9 s on a loaded machine)
WORLDS = ([("mixed", seed, b) for seed in (5, 11) for b in range(3)]
          + [("position_constraints", seed, b) for seed in (5, 11) for b in range(3)]
          + [("stalk_features", 5, 2), ("stalk_features", 11, 1), ("stalk_features", 11, 2)])


@cache
def _world(fam: str, seed: int, batch: int):
    """Generated once for the module's tests (they only read it; the oracle works on copies)."""
    return generate_batch(fam, seed, batch)


def _judged(world, poses) -> Counter:
    return Counter(evaluate_grasp(world, cid, g.point, g.yaw, G, OC).result for cid, g in poses.items())


def test_planner_on_true_geometry_has_fewer_too_short_and_collision_failures_than_the_midpoint():
    mid, plan = Counter(), Counter()
    for fam, seed, b in WORLDS:
        world = _world(fam, seed, b)
        mid += _judged(world, true_grasp_poses(world, G, "midpoint"))
        plan += _judged(world, true_grasp_poses(world, G, "planner", OC))
    mid_bad = sum(mid[r] for r in GEOMETRIC)
    plan_bad = sum(plan[r] for r in GEOMETRIC)
    assert mid_bad > 0
    assert plan_bad < mid_bad, (dict(mid), dict(plan))
    assert plan[PickResult.SUCCESS] > mid[PickResult.SUCCESS]


def test_an_acceptable_planned_pose_is_never_a_geometric_failure_for_the_judge():
    """What the planner predicts from geometry alone is what evaluate_grasp then says."""
    checked = 0
    for fam, seed, b in WORLDS:
        world = _world(fam, seed, b)
        for cid, plan in planned_grasps(world, G, OC).items():
            res = evaluate_grasp(world, cid, plan.point, plan.yaw, G, OC).result
            if plan.acceptable:
                checked += 1
                assert res not in (*GEOMETRIC, PickResult.FAILED_STALK_TOO_LOW, PickResult.FAILED_NOT_FOUND), (
                    fam, seed, b, cid, plan.margins, res)
            elif plan.predicted_failure:
                # margins below the judge's thresholds (not only below the safety allowances): it agrees
                name = {"finger_collision": PickResult.FAILED_FINGER_COLLISION,
                        "stalk_too_short": PickResult.FAILED_STALK_TOO_SHORT,
                        "stalk_too_low": PickResult.FAILED_STALK_TOO_LOW}[plan.predicted_failure]
                assert res == name, (fam, seed, b, cid, plan.margins, res)
    assert checked >= 20


def test_planner_uses_the_outcome_models_thresholds():
    strict = OutcomeConfig(min_held_stalk_mm=25.0, min_stalk_clearance_mm=5.0, finger_tip_margin_mm=2.0,
                           collision_radius_scale=1.2, check_own_berries=False)
    cfg = planner_config_for(strict, GraspPlannerConfig(held_safety_mm=0.5))
    assert (cfg.min_held_stalk_mm, cfg.min_stalk_clearance_mm, cfg.finger_tip_margin_mm,
            cfg.collision_radius_scale, cfg.check_own_berries) == (25.0, 5.0, 2.0, 1.2, False)
    assert cfg.held_safety_mm == 0.5


def test_reference_order_defaults_to_planned_poses_and_midpoint_stays_an_option():
    world = _world("stalk_features", 11, 1)
    planned = true_grasp_poses(world, G, "planner", OC)
    mids = true_grasp_poses(world, G, "midpoint")
    assert sorted(planned) == sorted(mids) == sorted(world.clusters)
    assert any(np.linalg.norm(planned[c].point - mids[c].point) > 1e-4 for c in planned)
    by_default = oracle_order(world, G, OC, config=OracleConfig(noise_samples=0))
    with_planned = oracle_order(world, G, OC, planned, OracleConfig(noise_samples=0))
    with_mid = oracle_order(world, G, OC, config=OracleConfig(noise_samples=0, grasp_method="midpoint"))
    assert by_default.order == with_planned.order
    assert [s.result for s in by_default.steps] == [s.result for s in with_planned.steps]
    assert by_default.successes >= with_mid.successes
    with pytest.raises(ValueError, match="grasp_method"):
        OracleConfig(grasp_method="search")

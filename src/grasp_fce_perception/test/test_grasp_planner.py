"""The grasp-pose planner on hand-made geometry: where it grasps, when it refuses, how it turns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasp_fce_perception.factors import GripperGeometry
from grasp_fce_perception.grasp_planner import GraspPlannerConfig, plan_grasp

G = GripperGeometry()            # l = 40 mm, w = 24 mm, g = 8 mm: footprint 40 x 40 mm
Z = 0.015                        # stalk centre height (m)
R_S = 0.002                      # stalk radius (m)


def _jaw_clearance(point: np.ndarray, yaw: float, centre: np.ndarray, radius: float) -> float:
    """Distance (m) from one berry sphere to the swept jaw prism, computed independently of the planner."""
    d = centre - point
    u = d[0] * math.cos(yaw) + d[1] * math.sin(yaw)
    v = -d[0] * math.sin(yaw) + d[1] * math.cos(yaw)
    du = max(abs(u) - G.finger_length_mm / 2000.0, 0.0)
    dv = max(abs(v) - (G.opening_width_mm / 2000.0 + G.finger_width_mm / 1000.0), 0.0)
    tip = point[2] - R_S - GraspPlannerConfig().finger_tip_margin_mm / 1000.0
    dz = max(tip - centre[2], 0.0)
    return math.sqrt(du * du + dv * dv + dz * dz) - radius


def test_straight_stalk_between_two_berry_groups_is_grasped_in_its_free_part():
    # stalk A (x=0) .. B (x=40 mm); own berry surface 2 mm before B, a neighbour's berry surface 20 mm behind A.
    stalk = np.array([[0.0, 0.0, Z], [0.040, 0.0, Z]])
    own = np.array([[0.048, 0.0, 0.012], [0.048, 0.018, 0.012], [0.048, -0.018, 0.012]])
    nb = np.array([[-0.030, 0.0, 0.012]])
    plan = plan_grasp(stalk, G, own_centres=own, own_radii=np.full(3, 0.010), neighbour_centres=nb,
                      neighbour_radii=[0.010], stalk_radius=R_S)
    assert plan.acceptable, plan.reason
    x = float(plan.point[0])
    # the free part: the 40 mm jaw clears own (surface 38 mm) and neighbour (surface -20 mm) by >= 2 mm
    assert 0.002 - 1e-9 <= x <= 0.016 + 1e-9
    assert plan.predicted_failure == ""
    # predicted margins are the geometry's, recomputed here independently
    own_c = min(_jaw_clearance(plan.point, plan.yaw, c, 0.010) for c in own)
    assert plan.margins.own_clearance_mm == pytest.approx(own_c * 1000.0, abs=1e-6)
    assert plan.margins.neighbour_clearance_mm == pytest.approx(_jaw_clearance(plan.point, plan.yaw, nb[0], 0.010)
                                                                * 1000.0, abs=1e-6)
    assert plan.margins.underside_mm == pytest.approx((Z - R_S) * 1000.0)
    # the article's midpoint (x = 20 mm) would put the fingers on the cluster's own berries
    assert _jaw_clearance(np.array([0.020, 0.0, Z]), 0.0, own[0], 0.010) < 0.0
    # the widest tightest margin: both berry clearances near equal (their excesses are balanced)
    assert abs(plan.margins.own_clearance_mm - plan.margins.neighbour_clearance_mm) < 3.0


def test_a_stalk_too_short_for_the_fingers_gets_no_pose_and_the_reason():
    stalk = np.array([[0.0, 0.0, Z], [0.008, 0.0, Z]])          # 8 mm of stalk, 10 mm must be held
    own = np.array([[0.018, 0.0, 0.012]])                          # the cluster starts at B
    plan = plan_grasp(stalk, G, own_centres=own, own_radii=[0.010], stalk_radius=R_S)
    assert not plan.acceptable
    assert "too short" in plan.reason and "8.0 mm" in plan.reason
    assert plan.predicted_failure == "stalk_too_short"
    assert plan.margins.held_mm == pytest.approx(8.0, abs=0.05)


def test_zero_length_stalk_is_no_pose():
    plan = plan_grasp(np.array([[0.01, 0.0, Z], [0.01, 0.0, Z]]), G)
    assert not plan.acceptable and "no length" in plan.reason


@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize(("nx", "expected_sign"), [(0.0, 1.0), (0.020, -1.0)])
def test_yaw_turns_the_jaw_corner_away_from_a_neighbour(side, nx, expected_sign):
    # A 45 mm stalk whose cluster starts at B: the jaw centre must stay within ~23 mm of A. A neighbour's
    # berry beside the stalk blocks every straight (yaw-offset 0) pose; the jaw turns its corner away.
    stalk = np.array([[0.0, 0.0, Z], [0.045, 0.0, Z]])
    own = np.array([[0.055, 0.0, 0.012]])
    nb = np.array([[nx, side * 0.026, 0.012]])
    cfg = GraspPlannerConfig()
    plan = plan_grasp(stalk, G, own_centres=own, own_radii=[0.010], neighbour_centres=nb, neighbour_radii=[0.008],
                      stalk_radius=R_S, config=cfg)
    margins = plan.all_margins.reshape(cfg.candidates_along_stalk, len(cfg.yaw_offsets_deg), 4)
    straight = margins[:, cfg.yaw_offsets_deg.index(0.0)]
    straight_ok = ((straight[:, 0] >= cfg.min_held_stalk_mm + cfg.held_safety_mm)
                   & (straight[:, 1] >= cfg.berry_safety_mm) & (straight[:, 2] >= cfg.berry_safety_mm))
    assert not straight_ok.any()
    assert plan.acceptable, plan.reason
    # mirrored neighbour -> mirrored turn; the corner nearest the berry rotates away from it
    assert math.copysign(1.0, plan.yaw_offset_deg) == expected_sign * side
    assert plan.margins.neighbour_clearance_mm >= cfg.berry_safety_mm
    assert _jaw_clearance(plan.point, plan.yaw, nb[0], 0.008) * 1000.0 == pytest.approx(
        plan.margins.neighbour_clearance_mm, abs=1e-6)


def test_neighbour_that_blocks_every_pose_is_the_reason():
    stalk = np.array([[0.0, 0.0, Z], [0.060, 0.0, Z]])
    nb = np.array([[x, 0.0, 0.02] for x in np.linspace(-0.03, 0.09, 13)])    # a cluster lying over the stalk
    plan = plan_grasp(stalk, G, neighbour_centres=nb, neighbour_radii=np.full(len(nb), 0.010), stalk_radius=R_S)
    assert not plan.acceptable and "neighbour" in plan.reason
    assert plan.predicted_failure == "finger_collision"


def test_low_stalk_is_predicted_too_low():
    stalk = np.array([[0.0, 0.0, 0.003], [0.060, 0.0, 0.003]])             # underside 1 mm above the belt
    plan = plan_grasp(stalk, G, stalk_radius=R_S)
    assert not plan.acceptable and "too low" in plan.reason
    assert plan.predicted_failure == "stalk_too_low"
    assert plan.margins.underside_mm == pytest.approx(1.0)
    # the belt height is honoured: the same stalk on a belt 5 mm lower is high enough
    assert plan_grasp(stalk, G, stalk_radius=R_S, belt_z=-0.005).acceptable


def test_bad_inputs_name_what_is_wrong():
    with pytest.raises(ValueError, match="stalk"):
        plan_grasp(np.array([[0.0, 0.0, 0.01]]), G)
    with pytest.raises(ValueError, match="own_radii"):
        plan_grasp(np.array([[0.0, 0.0, 0.01], [0.05, 0.0, 0.01]]), G, own_centres=np.zeros((2, 3)),
                   own_radii=[0.01])
    with pytest.raises(ValueError, match="non-finite"):
        plan_grasp(np.array([[0.0, 0.0, np.nan], [0.05, 0.0, 0.01]]), G)
    with pytest.raises(ValueError, match="yaw_offsets_deg"):
        GraspPlannerConfig(yaw_offsets_deg=(0.0, 120.0))
    with pytest.raises(ValueError, match="candidates_along_stalk"):
        GraspPlannerConfig(candidates_along_stalk=1)


def test_config_from_flat_parameter_values():
    cfg = GraspPlannerConfig.from_values({"grasp_planner.candidates_along_stalk": 9,
                                          "grasp_planner.yaw_offsets_deg": [-20.0, 0.0, 20.0], "other.x": 1})
    assert cfg.candidates_along_stalk == 9 and cfg.yaw_offsets_deg == (-20.0, 0.0, 20.0)
    plan = plan_grasp(np.array([[0.0, 0.0, Z], [0.060, 0.0, Z]]), G, config=cfg)
    assert plan.candidates == 27


def test_planner_parameters_reach_the_pipeline_config_and_bad_values_are_refused():
    from pathlib import Path

    from grasp_fce_perception.grasp_planner import PLANNER_PARAMETERS
    from grasp_fce_perception.perception_params import SPECS, check_params, load_param_file, perception_config

    assert all(f"grasp_planner.{p.name}" in SPECS and SPECS[f"grasp_planner.{p.name}"].description
               for p in PLANNER_PARAMETERS)
    root = Path(__file__).resolve().parents[3]
    values = load_param_file(root / "config" / "perception.yaml")
    assert perception_config(values).grasp_planner == GraspPlannerConfig()      # the file states the defaults
    cfg = perception_config(values | {"grasp_planner.method": "midpoint", "grasp_planner.yaw_offsets_deg": [0.0]})
    assert cfg.grasp_planner.method == "midpoint" and cfg.grasp_planner.yaw_offsets_deg == (0.0,)
    assert check_params({"grasp_planner.yaw_offsets_deg": [0.0, 100.0]})
    assert check_params({"grasp_planner.method": "nearest"})
    assert check_params({"grasp_planner.candidates_along_stalk": 1})
    with pytest.raises(ValueError, match="yaw_offsets_deg"):
        perception_config({"grasp_planner.yaw_offsets_deg": []})


def test_berries_out_of_reach_change_nothing():
    stalk = np.array([[0.0, 0.0, Z], [0.045, 0.0, Z]])
    own = np.array([[0.055, 0.0, 0.012]])
    near = np.array([[0.0, 0.026, 0.012]])
    far = np.array([[0.3, 0.2, 0.012], [-0.2, -0.3, 0.05]])
    a = plan_grasp(stalk, G, own_centres=own, own_radii=[0.01], neighbour_centres=near, neighbour_radii=[0.008],
                   stalk_radius=R_S)
    b = plan_grasp(stalk, G, own_centres=own, own_radii=[0.01], neighbour_centres=np.vstack([near, far]),
                   neighbour_radii=[0.008, 0.01, 0.01], stalk_radius=R_S)
    assert np.array_equal(a.point, b.point) and a.yaw == b.yaw and a.margins == b.margins
    alone = plan_grasp(stalk, G, own_centres=own, own_radii=[0.01], neighbour_centres=far,
                       neighbour_radii=[0.01, 0.01], stalk_radius=R_S)
    assert alone.margins.neighbour_clearance_mm == np.inf


def _pose_gap(a: np.ndarray, ya: float, b: np.ndarray, yb: float) -> tuple[float, float]:
    d = (ya - yb) % math.pi
    return float(np.linalg.norm(a - b)) * 1000.0, math.degrees(min(d, math.pi - d))


def test_alternatives_are_distinct_ranked_retry_poses():
    """The planner publishes its best few other poses, best first, each differing from the chosen pose and
    from every earlier alternative by more than alternative_min_shift_mm or alternative_min_yaw_deg."""
    stalk = np.array([[0.0, 0.0, Z], [0.060, 0.0, Z]])
    own = np.array([[0.068, 0.0, 0.012]])
    for shift, turn in ((6.0, 11.0), (12.0, 90.0)):
        cfg = GraspPlannerConfig(alternatives=4, alternative_min_shift_mm=shift, alternative_min_yaw_deg=turn)
        plan = plan_grasp(stalk, G, own_centres=own, own_radii=[0.010], stalk_radius=R_S, config=cfg)
        assert len(plan.alternatives) == 4 if shift < 10 else len(plan.alternatives) >= 3   # 60 mm of stalk
        poses = [(plan.point, plan.yaw)] + [(a.point, a.yaw) for a in plan.alternatives]
        for i in range(len(poses)):
            for j in range(i):
                gap_mm, gap_deg = _pose_gap(*poses[i], *poses[j])
                assert gap_mm > shift or gap_deg > turn, (i, j, gap_mm, gap_deg)
        scores = [plan.score] + [a.score for a in plan.alternatives]
        assert scores == sorted(scores, reverse=True)           # the planner's order
        assert all(abs(a.point[1]) < 1e-9 for a in plan.alternatives)   # on the stalk
    assert plan_grasp(stalk, G, config=GraspPlannerConfig(alternatives=0)).alternatives == ()
    with pytest.raises(ValueError, match="alternatives"):
        GraspPlannerConfig(alternatives=2.5)
    with pytest.raises(ValueError, match="alternative_scope"):
        GraspPlannerConfig(alternative_scope="some")


def test_alternative_scope_acceptable_keeps_only_poses_that_keep_every_margin():
    # a 22 mm stalk: only a few poses hold 13 mm of it with the fingers clear of the own berries
    stalk = np.array([[0.0, 0.0, Z], [0.022, 0.0, Z]])
    own = np.array([[0.032, 0.0, 0.012]])
    anyone = plan_grasp(stalk, G, own_centres=own, own_radii=[0.010], stalk_radius=R_S,
                        config=GraspPlannerConfig(alternatives=6))
    picky = plan_grasp(stalk, G, own_centres=own, own_radii=[0.010], stalk_radius=R_S,
                       config=GraspPlannerConfig(alternatives=6, alternative_scope="acceptable"))
    assert all(a.acceptable for a in picky.alternatives)
    assert len(picky.alternatives) < len(anyone.alternatives) == 6
    assert any(not a.acceptable for a in anyone.alternatives)

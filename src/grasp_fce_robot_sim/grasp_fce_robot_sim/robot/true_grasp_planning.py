"""Grasp poses planned on the world's TRUE geometry: the reference order's and the closed-loop ceiling's.

Why: perception plans its grasp with grasp_fce_perception.grasp_planner on what
stereo sees; the reference (perfect-information) side must use the same planner
on the exact stalk and berries, so that both sides improve together and the
ceiling is not held down by the article's midpoint grasp (issue 10, item 2).

Inputs per cluster: the stalk's centre line A .. B (then E), its true radius, the
berries' bounding spheres (the same ones the outcome model tests) of the cluster
and of every other cluster, the belt at z = 0 (world.py). The planner's
thresholds are those of the outcome model (OutcomeConfig): it predicts what that
judge will say, without calling it. Safety allowances and weights come from the
planner's own config (the perception defaults unless given).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from grasp_fce_perception.grasp_planner import METHODS, GraspPlan, GraspPlannerConfig, plan_grasp
from grasp_fce_robot_sim.robot.robot_config import OutcomeConfig

__all__ = ["GRASP_METHODS", "planned_grasps", "planned_poses", "planner_config_for"]

#: How the reference side picks grasp poses: the planner (default) or the article's segment midpoint.
GRASP_METHODS = METHODS

BELT_Z = 0.0   # world.py: the belt plane is z = 0


def planner_config_for(outcome: OutcomeConfig | None = None,
                       base: GraspPlannerConfig | None = None) -> GraspPlannerConfig:
    """The planner's config with the outcome model's thresholds (so its margins mean the judge's)."""
    outcome = outcome or OutcomeConfig()
    base = base or GraspPlannerConfig()
    return replace(base, min_held_stalk_mm=float(outcome.min_held_stalk_mm),
                   min_stalk_clearance_mm=float(outcome.min_stalk_clearance_mm),
                   finger_tip_margin_mm=float(outcome.finger_tip_margin_mm),
                   collision_radius_scale=float(outcome.collision_radius_scale),
                   check_own_berries=bool(outcome.check_own_berries))


def _true_stalk_line(cluster: Any) -> np.ndarray:
    """A .. B (the world's polyline), then B -> E for a stalk with a node: the stalk the judge holds."""
    pts = getattr(getattr(cluster, "stalk", None), "points", None)
    line = np.asarray(pts, dtype=float) if pts is not None and len(pts) >= 2 else np.stack(
        [np.asarray(cluster.stalk_a, dtype=float), np.asarray(cluster.stalk_b, dtype=float)])
    if cluster.stalk_e is not None:
        line = np.vstack([line, np.asarray(cluster.stalk_e, dtype=float)[None, :]])
    return line


def planned_grasps(world: Any, gripper: Any, outcome: OutcomeConfig | None = None,
                   config: GraspPlannerConfig | None = None) -> dict[int, GraspPlan]:
    """The planner's pose for every present cluster of `world`, from its true geometry."""
    cfg = planner_config_for(outcome, config)
    clusters = world.clusters
    centres = {cid: np.asarray(cl.berry_centres, dtype=float) for cid, cl in clusters.items()}
    radii = {cid: np.asarray(cl.berry_radii, dtype=float) for cid, cl in clusters.items()}
    out: dict[int, GraspPlan] = {}
    for cid, cl in clusters.items():
        others = [o for o in clusters if o != cid]
        nb_c = np.vstack([centres[o] for o in others]) if others else np.zeros((0, 3))
        nb_r = np.concatenate([radii[o] for o in others]) if others else np.zeros(0)
        out[int(cid)] = plan_grasp(_true_stalk_line(cl), gripper, own_centres=centres[cid], own_radii=radii[cid],
                                   neighbour_centres=nb_c, neighbour_radii=nb_r, belt_z=BELT_Z,
                                   stalk_radius=float(cl.stalk_radius), config=cfg)
    return out


def planned_poses(world: Any, gripper: Any, outcome: OutcomeConfig | None = None,
                  config: GraspPlannerConfig | None = None) -> dict[int, tuple[np.ndarray, float]]:
    """(point, yaw) per cluster: the planned pose, or where none is acceptable the config's fallback
    (best: the planner's least bad pose; midpoint: the article's, true_factors.stalk_truth)."""
    from grasp_fce_robot_sim.world.true_factors import stalk_truth

    cfg = config or GraspPlannerConfig()
    out = {}
    for cid, plan in planned_grasps(world, gripper, outcome, cfg).items():
        if plan.acceptable or cfg.fallback == "best":
            out[cid] = (np.asarray(plan.point, dtype=float), float(plan.yaw))
        else:
            st = stalk_truth(world.clusters[cid], gripper)
            out[cid] = (np.asarray(st.grasp_point, dtype=float), float(st.grasp_yaw))
    return out

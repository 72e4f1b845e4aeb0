"""The closed-loop ceiling: the same sorting line driven by perfect information (issue 9, item 5).

Why: "the line sorted 40 %" says nothing until it is set against what the same cycle
could sort on the same worlds. The ceiling runs SortingLine itself (same cycle, robot,
outcome model, retries, budget and counts) but answers each frame from the world's true
geometry instead of perception + FCE:

- grasp poses: ceiling_grasp_poses, re-derived from the settled world at every frame: the
  grasp planner on the true geometry (default) or the article's midpoint (grasp_method);
- judge: the outcome model (evaluate_grasp) on the world as it is now; only picks it
  judges successful are offered (a perfect-information robot does not try a grasp it
  knows fails, and a failed grasp changes nothing);
- order: the safest pick first, priority_oracle's key 3 (success without damage before
  success with damage, then the success probability under grasp-pose noise, then the
  travel from where the next pick starts, then the id);
- evaluation instant (Eq 37 trivially holds; timing figures are the robot's alone).

A cluster the ceiling leaves is one for which no pose of the planner succeeds in any
state the line reached: it is counted as "never_seen" (no target ever named it).

Pure module (no rclpy).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from grasp_fce_robot_sim.robot.batch_report import BatchReport
from grasp_fce_robot_sim.robot.priority_oracle import GraspPose, OracleConfig, _Search, true_grasp_poses
from grasp_fce_robot_sim.robot.robot_config import RobotConfig
from grasp_fce_robot_sim.robot.sorting_line import EvaluationRequest, SortingLine
from grasp_fce_robot_sim.robot.target_queue import Target, TargetBatch

__all__ = ["ceiling_grasp_poses", "oracle_targets", "run_ceiling", "run_line"]

#: Answers one frame: (request, line) -> the targets (None: no answer, the line times out).
Answer = Callable[[EvaluationRequest, SortingLine], "TargetBatch | None"]


def _geometry_gripper(config: RobotConfig) -> Any:
    return config.gripper    # the one GripperGeometry (grasp_fce_common.gripper) serves planner and judge


#: Grasp poses of the ceiling: the grasp planner on the true geometry (true_grasp_planning) or "midpoint".
CEILING_GRASP_METHOD = "planner"


def ceiling_grasp_poses(world: Any, config: RobotConfig, method: str = CEILING_GRASP_METHOD) -> dict[int, GraspPose]:
    """The grasp pose per present cluster from the true geometry (priority_oracle.true_grasp_poses: the
    grasp planner on the true stalk and berries with the outcome model's thresholds, or the article's
    A-B / E-B midpoint)."""
    return true_grasp_poses(world, _geometry_gripper(config), method, config.outcome)


def oracle_config_for(config: RobotConfig, seed: int = 0) -> OracleConfig:
    """Key 3 with the line's own match rule, so the judge matches targets as the line does."""
    c = config.cycle
    return OracleConfig(match_tolerance=c.grasp_match_tolerance, match_mode=c.match_mode, seed=seed)


def oracle_targets(world: Any, config: RobotConfig, position: np.ndarray, oracle: OracleConfig | None = None,
                   batch_id: int = 0, grasp_method: str = CEILING_GRASP_METHOD,
                   offer: Callable[[Any], set[int]] | None = None) -> TargetBatch:
    """The picks the judge calls successful on `world` now, safest first (key 3 from `position`);
    `offer(world)`: the only clusters that may be offered (e.g. those whose stalk the camera sees)."""
    oracle = oracle or oracle_config_for(config)
    grasps = ceiling_grasp_poses(world, config, grasp_method)
    if offer is not None:
        allowed = offer(world)
        grasps = {cid: g for cid, g in grasps.items() if cid in allowed}
    if not grasps:
        return TargetBatch(batch_id, ())
    search = _Search(world, grasps, config.gripper, config.outcome, oracle)
    none: frozenset[int] = frozenset()
    keys = {cid: search.choice_key(none, cid, np.asarray(position, dtype=float)) for cid in grasps}
    ok = [cid for cid in sorted(keys, key=keys.__getitem__) if search.step(none, cid).success]
    return TargetBatch(batch_id, tuple(Target(cid, k + 1, np.asarray(grasps[cid].point, dtype=float),
                                              float(grasps[cid].yaw)) for k, cid in enumerate(ok)))


def run_line(config: RobotConfig, world_factory: Callable[[int], Any], answer: Answer,
             latency: float = 0.0, max_steps: int = 5_000_000) -> SortingLine:
    """Drive SortingLine in simulated time (wall = simulated, one control step per tick) until its
    batches are done; each frame is answered by `answer` after `latency` seconds."""
    line = SortingLine(config, world_factory)
    dt = 1.0 / config.motion.control_rate
    wall = 0.0
    due: list[tuple[float, TargetBatch]] = []         # answers in flight: (arrival wall time, targets)
    for _ in range(max_steps):
        if line.finished:
            break
        line.tick(dt, wall)
        wall += dt
        events, line.events = line.events, []
        for ev in events:
            if isinstance(ev, EvaluationRequest):
                line.evaluation_published(wall)
                batch = answer(ev, line)
                if batch is not None:
                    due.append((wall + latency, batch))
        while due and due[0][0] <= wall + 1e-12:
            line.submit_targets(due.pop(0)[1], wall)
    else:
        raise RuntimeError(f"run_line: the line did not finish within {max_steps} steps")
    return line


def run_ceiling(config: RobotConfig, world_factory: Callable[[int], Any], seed: int = 0,
                grasp_method: str = CEILING_GRASP_METHOD,
                offer: Callable[[Any], set[int]] | None = None) -> list[BatchReport]:
    """The ceiling's batch reports on the worlds world_factory(1..config.cycle.batches).

    `offer(world)`: the clusters the ceiling may offer in a frame of `world` (None: every one). With
    the clusters whose stalk a camera shows, it is the ceiling of a line whose perception finds
    every visible stalk (benchmarks/bench_line.py, method ceiling_seen)."""
    if not config.cycle.batches:
        raise ValueError("run_ceiling: cycle.batches must be > 0 (the ceiling runs a finite line)")
    oracle = oracle_config_for(config, seed)

    def answer(req: EvaluationRequest, line: SortingLine) -> TargetBatch:
        return oracle_targets(req.world, config, line.next_start, oracle, req.batch_id, grasp_method, offer)

    return list(run_line(config, world_factory, answer).reports)

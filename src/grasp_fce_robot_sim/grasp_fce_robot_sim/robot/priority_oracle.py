"""The ground-truth grasp order of a conveyor batch, from the world and the outcome model (not the FCE).

Why: the article scores its FCE against priorities judged by people (Table 6,
AP = CO / (ER + CO), Eq 34-35). We have no people but we have the world's true
geometry and the robot's grasp outcome model (grasp_outcome.py), so the
reference order is the one a perfect planner would choose: the order whose
picks, executed one after the other (each pick changes the world), give

1. the most successful picks, then
2. the fewest damaged clusters (a cluster that falls because the one under it
   was taken), and, among the picks that keep 1 and 2 optimal, step by step,
3. the safest pick first: tier (success without damage < success with damage
   < failure), then the highest success probability under grasp-pose noise
   (the analogue of a person's "easy pick": tight free space, a short or low
   stalk lower it), then the shortest robot travel from where the robot is,
   then the cluster id.

Objectives 1-2 are found by exhaustive search over every order (a memoised
search over the states (removed set, attempted set), outcomes memoised per
removed set) for batches of up to `exhaustive_max` clusters; beyond, greedily
by key 3. Why the greedy is (nearly) optimal: a pick of tier 0 supports
nothing, so removing it moves no other cluster and only takes away obstacles;
it never worsens another pick, so doing every tier-0 pick first loses nothing.
A tier-1 pick is taken only when no tier-0 pick is left, a failure only when
nothing can succeed (then the world no longer changes and the rest fail too).

Each cluster is attempted once (cycle.max_attempts 1, one evaluation per batch
as in the article): a failed cluster stays where it is, an obstacle to the
others. Grasp poses are fixed for the batch (those of the evaluation frame);
a cluster that fell after the evaluation is grasped where it was seen. The true grasp
poses come from the grasp planner on the true geometry (true_grasp_planning; config
grasp_method, `midpoint` for the article's A-B / E-B midpoint).

Pure module (numpy); acts on anything with the World API (clusters,
supported_by_me, remove), e.g. world.World or the tests' fake world.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grasp_fce_common.gripper import GripperGeometry
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult, evaluate_grasp, execute_grasp
from grasp_fce_robot_sim.robot.robot_config import MATCH_TOLERANCE, OutcomeConfig, PathConfig

__all__ = [
    "GraspPose",
    "OracleConfig",
    "OracleResult",
    "OrderOutcome",
    "PickStep",
    "oracle_order",
    "simulate_order",
    "true_grasp_poses",
]

#: Tier of a pick: what happens if it is taken now.
TIER_CLEAN, TIER_DAMAGING, TIER_FAILING = 0, 1, 2
TRAVEL_REFERENCES = ("robot", "start")


@dataclass(frozen=True)
class GraspPose:
    """Where the fingers close on a cluster's stalk (world, m) and the gripper yaw (rad)."""

    point: np.ndarray
    yaw: float


@dataclass(frozen=True)
class OracleConfig:
    """How the reference order is searched and how ties are broken (docs/accuracy.md)."""

    exhaustive_max: int = 7          # clusters up to which objectives 1-2 are searched over every order
    noise_samples: int = 16          # grasp poses drawn per cluster for the success probability (0 = off)
    noise_xy_mm: float = 3.0         # standard deviation of the grasp point in x and y
    noise_z_mm: float = 2.0          # ... in z
    noise_yaw_deg: float = 5.0       # ... of the gripper yaw
    seed: int = 0                    # noise draws: seeded by (seed, cluster id), the same in every state
    start: tuple[float, float, float] = (0.0, 0.0, 0.45)   # tool position before the first pick (home)
    match_tolerance: float = MATCH_TOLERANCE    # m
    match_mode: str = "id"
    travel_reference: str = "robot"  # robot: from the tool after the previous pick; start: from `start`
    grasp_method: str = "planner"    # default true grasp poses: planner (true_grasp_planning) | midpoint

    def __post_init__(self) -> None:
        from grasp_fce_robot_sim.robot.true_grasp_planning import GRASP_METHODS

        if self.grasp_method not in GRASP_METHODS:
            raise ValueError(f"OracleConfig.grasp_method = {self.grasp_method!r} is not one of {list(GRASP_METHODS)}")
        if self.travel_reference not in TRAVEL_REFERENCES:
            raise ValueError(f"OracleConfig.travel_reference = {self.travel_reference!r} is not one of "
                             f"{list(TRAVEL_REFERENCES)}")
        if self.exhaustive_max < 0 or self.noise_samples < 0:
            raise ValueError("OracleConfig: exhaustive_max and noise_samples must be >= 0")
        for name in ("noise_xy_mm", "noise_z_mm", "noise_yaw_deg"):
            if not math.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise ValueError(f"OracleConfig.{name} must be a finite number >= 0, got {getattr(self, name)!r}")


@dataclass
class PickStep:
    """One attempted pick of an order, as the outcome model judged it."""

    cluster_id: int
    result: PickResult
    detail: str
    damaged: list[int] = field(default_factory=list)
    obstacle_ids: list[int] = field(default_factory=list)
    travel: float = 0.0               # m, tool path from where the robot was to the grasp point

    @property
    def success(self) -> bool:
        return self.result == PickResult.SUCCESS


@dataclass
class OrderOutcome:
    """What an order achieves: the picks, and the counts the benchmark reports."""

    order: list[int]
    steps: list[PickStep]

    @property
    def successes(self) -> int:
        return sum(s.success for s in self.steps)

    @property
    def damaged(self) -> list[int]:
        """Distinct clusters damaged (fell) during the batch."""
        return sorted({d for s in self.steps for d in s.damaged})

    @property
    def travel(self) -> float:
        return float(sum(s.travel for s in self.steps))

    def ordering_faults(self) -> list[int]:
        """Failed picks whose cause was later removed by a successful pick: the cluster failed only
        because it came too early (a pinning or colliding cluster was still there)."""
        removed_later: set[int] = set()
        faults = []
        for step in reversed(self.steps):
            if not step.success and set(step.obstacle_ids) & removed_later:
                faults.append(step.cluster_id)
            if step.success:
                removed_later.add(step.cluster_id)
        return sorted(faults)


@dataclass
class OracleResult(OrderOutcome):
    """The reference order, its outcome, how it was found and each pick's success probability."""

    method: str = "greedy"            # "exhaustive" or "greedy"
    success_probability: dict[int, float] = field(default_factory=dict)   # at the time of the pick
    tiers: dict[int, int] = field(default_factory=dict)

    @property
    def priorities(self) -> dict[int, int]:
        """Cluster id -> priority (1 = first grasp)."""
        return {cid: k + 1 for k, cid in enumerate(self.order)}


def true_grasp_poses(world: Any, gripper: Any, method: str = "planner", outcome: OutcomeConfig | None = None,
                     planner: Any = None) -> dict[int, GraspPose]:
    """The true grasp pose of every present cluster.

    method planner (default): grasp_fce_perception's grasp planner on the world's true stalk and berries
    with the outcome model's thresholds (true_grasp_planning; a cluster with no acceptable pose gets the
    planner's fallback: by default its least bad pose). midpoint: the article's, the midpoint of A-B or
    E-B (true_factors.stalk_truth).
    planner: a GraspPlannerConfig for the safety allowances and weights (default: perception's)."""
    from grasp_fce_robot_sim.robot.true_grasp_planning import GRASP_METHODS, planned_poses
    from grasp_fce_robot_sim.world.true_factors import stalk_truth

    if method not in GRASP_METHODS:
        raise ValueError(f"true_grasp_poses: method {method!r} is not one of {list(GRASP_METHODS)}")
    if method == "planner":
        return {cid: GraspPose(p, yaw) for cid, (p, yaw) in planned_poses(world, gripper, outcome, planner).items()}
    out = {}
    for cid, cl in world.clusters.items():
        st = stalk_truth(cl, gripper)
        out[cid] = GraspPose(np.asarray(st.grasp_point, dtype=float), float(st.grasp_yaw))
    return out


def _after_pick(point: np.ndarray, success: bool, path: PathConfig) -> np.ndarray:
    """Tool position after a pick: at C (above the tray) after a success, back at B after a failure."""
    b = np.asarray(point, dtype=float) + np.array([0.0, 0.0, path.s_ab])
    if not success:
        return b
    if path.place_mode == "fixed":
        return np.array([path.place_xy[0], path.place_xy[1], b[2]])
    d = np.asarray(path.place_direction, dtype=float)
    d = d / max(float(np.linalg.norm(d)), 1e-12)
    return b + path.s_bc * np.array([d[0], d[1], 0.0])


class _Search:
    """Memoised worlds, outcomes and success probabilities per removed set."""

    def __init__(self, world: Any, grasps: Mapping[int, GraspPose], gripper: GripperGeometry,
                 outcome: OutcomeConfig, config: OracleConfig) -> None:
        self.grasps = grasps
        self.gripper = gripper
        self.outcome = outcome
        self.config = config
        self.worlds: dict[frozenset[int], Any] = {frozenset(): copy.deepcopy(world)}
        self.outcomes: dict[tuple[frozenset[int], int], PickStep] = {}
        self.probabilities: dict[tuple[frozenset[int], int], float] = {}
        self.values: dict[tuple[frozenset[int], frozenset[int]], tuple[int, int]] = {}

    def step(self, removed: frozenset[int], cid: int) -> PickStep:
        key = (removed, cid)
        if key not in self.outcomes:
            world = copy.deepcopy(self.worlds[removed])
            g = self.grasps[cid]
            out = execute_grasp(world, cid, g.point, g.yaw, self.gripper, self.outcome,
                                match_tolerance=self.config.match_tolerance, match_mode=self.config.match_mode)
            if out.success:
                self.worlds.setdefault(removed | {cid}, world)
            self.outcomes[key] = PickStep(cid, out.result, out.detail, list(out.damaged), list(out.obstacle_ids))
        return self.outcomes[key]

    def tier(self, removed: frozenset[int], cid: int) -> int:
        s = self.step(removed, cid)
        if not s.success:
            return TIER_FAILING
        return TIER_DAMAGING if s.damaged else TIER_CLEAN

    def probability(self, removed: frozenset[int], cid: int) -> float:
        """Fraction of noisy grasp poses (same draws in every state) that succeed in this world."""
        cfg = self.config
        key = (removed, cid)
        if key not in self.probabilities:
            if cfg.noise_samples == 0:
                self.probabilities[key] = float(self.step(removed, cid).success)
            else:
                rng = np.random.default_rng([cfg.seed & 0xFFFFFFFF, int(cid)])
                sd = np.array([cfg.noise_xy_mm, cfg.noise_xy_mm, cfg.noise_z_mm]) / 1000.0
                dp = rng.normal(size=(cfg.noise_samples, 3)) * sd
                dyaw = rng.normal(size=cfg.noise_samples) * math.radians(cfg.noise_yaw_deg)
                world = self.worlds[removed]
                g = self.grasps[cid]
                ok = 0
                for k in range(cfg.noise_samples):
                    res = evaluate_grasp(world, cid, g.point + dp[k], g.yaw + float(dyaw[k]), self.gripper,
                                         self.outcome, match_tolerance=cfg.match_tolerance,
                                         match_mode=cfg.match_mode)
                    ok += res.success
                self.probabilities[key] = ok / cfg.noise_samples
        return self.probabilities[key]

    def choice_key(self, removed: frozenset[int], cid: int, position: np.ndarray) -> tuple:
        """Key 3 (smaller = earlier): tier, damaged count, -success probability, travel, id."""
        s = self.step(removed, cid)
        travel = float(np.linalg.norm(self.grasps[cid].point - position))
        return (self.tier(removed, cid), len(s.damaged), -self.probability(removed, cid), round(travel, 9), cid)

    def value(self, removed: frozenset[int], attempted: frozenset[int], ids: frozenset[int]) -> tuple[int, int]:
        """Best (successes, -damage events) reachable from this state over every order of the rest."""
        key = (removed, attempted)
        if key in self.values:
            return self.values[key]
        best = (0, 0)
        rest = ids - attempted
        if rest:
            best = (-1, -(10**9))
            for cid in sorted(rest):
                v = self.move_value(removed, attempted, ids, cid)
                best = max(best, v)
        self.values[key] = best
        return best

    def move_value(self, removed: frozenset[int], attempted: frozenset[int], ids: frozenset[int],
                   cid: int) -> tuple[int, int]:
        s = self.step(removed, cid)
        nxt = removed | {cid} if s.success else removed
        tail = self.value(nxt, attempted | {cid}, ids)
        return (tail[0] + int(s.success), tail[1] - len(s.damaged))


def oracle_order(world: Any, gripper: GripperGeometry | None = None, outcome: OutcomeConfig | None = None,
                 grasps: Mapping[int, GraspPose] | None = None, config: OracleConfig | None = None,
                 path: PathConfig | None = None, geometry_gripper: Any = None) -> OracleResult:
    """The reference grasp order of `world` (the world itself is not changed).

    grasps: grasp pose per cluster id (default: the true ones, true_grasp_poses with
    `geometry_gripper`, default `gripper`: one GripperGeometry type serves both, by
    config.grasp_method: the planner, or the article's midpoint).
    """
    gripper = gripper or GripperGeometry()
    outcome = outcome or OutcomeConfig()
    config = config or OracleConfig()
    path = path or PathConfig()
    if grasps is None:
        grasps = true_grasp_poses(world, geometry_gripper or gripper, config.grasp_method, outcome)
    ids = frozenset(int(c) for c in world.clusters)
    missing = sorted(ids - set(grasps))
    if missing:
        raise ValueError(f"oracle_order: no grasp pose for cluster(s) {missing} of batch {world.batch_id}")
    search = _Search(world, grasps, gripper, outcome, config)
    exhaustive = len(ids) <= config.exhaustive_max
    removed: frozenset[int] = frozenset()
    attempted: frozenset[int] = frozenset()
    start = np.asarray(config.start, dtype=float)
    position = start.copy()          # where the robot is
    result = OracleResult(order=[], steps=[], method="exhaustive" if exhaustive else "greedy")
    while attempted != ids:
        candidates = sorted(ids - attempted)
        if exhaustive:
            values = {cid: search.move_value(removed, attempted, ids, cid) for cid in candidates}
            top = max(values.values())
            candidates = [cid for cid in candidates if values[cid] == top]
        else:
            best_tier = min(search.tier(removed, cid) for cid in candidates)
            candidates = [cid for cid in candidates if search.tier(removed, cid) == best_tier]
        reference = position if config.travel_reference == "robot" else start
        chosen = min(candidates, key=lambda cid: search.choice_key(removed, cid, reference))
        s = search.step(removed, chosen)
        result.success_probability[chosen] = search.probability(removed, chosen)
        result.tiers[chosen] = search.tier(removed, chosen)
        step = copy.copy(s)
        step.travel = float(np.linalg.norm(grasps[chosen].point - position))
        result.order.append(chosen)
        result.steps.append(step)
        position = _after_pick(grasps[chosen].point, s.success, path)
        attempted = attempted | {chosen}
        if s.success:
            removed = removed | {chosen}
    return result


def simulate_order(world: Any, order: Sequence[int], grasps: Mapping[int, GraspPose],
                   gripper: GripperGeometry | None = None, outcome: OutcomeConfig | None = None,
                   config: OracleConfig | None = None, path: PathConfig | None = None,
                   partial: bool = False) -> OrderOutcome:
    """Execute the picks of `order` on a copy of `world` (each pick changes it) with the outcome model.

    `order` must be a permutation of the world's ids, or with `partial` a subset of them without
    repeats (clusters never targeted, e.g. not seen by perception, are simply not attempted)."""
    gripper = gripper or GripperGeometry()
    outcome = outcome or OutcomeConfig()
    config = config or OracleConfig()
    path = path or PathConfig()
    ids = sorted(int(c) for c in world.clusters)
    given = sorted(int(c) for c in order)
    if partial:
        if len(set(given)) != len(given) or not set(given) <= set(ids):
            raise ValueError(f"simulate_order: order {list(order)} repeats an id or names one that is not in the "
                             f"batch {ids}")
    elif given != ids:
        raise ValueError(f"simulate_order: order {list(order)} is not a permutation of the batch's ids {ids}")
    sim = copy.deepcopy(world)
    position = np.asarray(config.start, dtype=float)
    steps = []
    for cid in order:
        g = grasps[int(cid)]
        out = execute_grasp(sim, int(cid), g.point, g.yaw, gripper, outcome,
                            match_tolerance=config.match_tolerance, match_mode=config.match_mode)
        steps.append(PickStep(int(cid), out.result, out.detail, list(out.damaged), list(out.obstacle_ids),
                              travel=float(np.linalg.norm(g.point - position))))
        position = _after_pick(g.point, out.success, path)
    return OrderOutcome(order=[int(c) for c in order], steps=steps)

"""Acceptance of ranked grasp targets: what the robot takes, refuses or keeps for later.

Why: targets come over the network from another node, late, twice, or wrong; the
robot must neither pick from a batch that has left nor act twice on one cluster.
The rules (docs/robot.md, "Target queueing"), applied to each GraspTargetArray:

1. stale: batch_id older than the batch at the evaluation position -> every target
   REFUSED_STALE; batch_id newer than it (not yet arrived) -> refused the same way;
   batch_id 0 (unknown) counts as the current batch.
2. while the robot moves: the array is not applied mid-pick but kept as the pending
   plan (a newer array for the same batch replaces an older pending one) and taken
   when the current pick ends.
3. duplicate: a target whose cluster id came earlier in the same array, or whose
   cluster has already had its attempts in this batch -> REFUSED_DUPLICATE.
4. unreachable: a grasp point that is not finite, in an unknown frame, or whose
   path A-B-C-D leaves the workspace or the joint limits -> REFUSED_UNREACHABLE
   with the kinematic reason.
Accepted targets are executed in priority order (1 first; ties keep array order).
A new array for the current batch replaces the remaining plan (re-evaluation).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from grasp_fce_robot_sim.robot.grasp_outcome import PickResult


@dataclass(frozen=True)
class Target:
    """One grasp target in the world frame."""

    cluster_id: int
    priority: int
    grasp_point: np.ndarray       # world, m
    grasp_yaw: float
    score: float = 0.0


@dataclass(frozen=True)
class TargetBatch:
    batch_id: int
    targets: tuple[Target, ...]
    evaluation_time: float = 0.0
    received_at: float = 0.0


@dataclass(frozen=True)
class Refusal:
    target: Target
    result: PickResult
    detail: str


@dataclass
class Decision:
    """What became of one array: accepted in order, refused with reasons, or deferred (queued)."""

    accepted: list[Target] = field(default_factory=list)
    refused: list[Refusal] = field(default_factory=list)
    queued: bool = False
    message: str = ""


class TargetQueue:
    """The current batch's plan and the bookkeeping the rules need."""

    def __init__(self, reachability: Callable[[Target], str | None], max_attempts: int = 1) -> None:
        self._reachability = reachability
        self.max_attempts = max_attempts
        self.batch_id = 0
        self.plan: list[Target] = []
        self.pending: TargetBatch | None = None
        self.attempts: dict[int, int] = {}

    def new_batch(self, batch_id: int) -> None:
        """The batch at the evaluation position changed: forget the old plan and attempts."""
        self.batch_id = batch_id
        self.plan = []
        self.pending = None
        self.attempts = {}

    def submit(self, batch: TargetBatch, robot_moving: bool) -> Decision:
        """Apply rules 1-2 now; rules 3-4 when the array is applied (now, or when the pick ends)."""
        effective = batch.batch_id or self.batch_id
        if effective != self.batch_id:
            when = "older" if effective < self.batch_id else "newer"
            why = (f"targets of batch {batch.batch_id} are {when} than batch {self.batch_id} at the "
                   "evaluation position")
            return Decision(refused=[Refusal(t, PickResult.REFUSED_STALE, why) for t in batch.targets],
                            message=f"refused {len(batch.targets)} stale target(s): {why}")
        if robot_moving:
            replaced = self.pending is not None
            self.pending = batch
            return Decision(queued=True, message=(
                f"robot moving: {len(batch.targets)} target(s) of batch {self.batch_id} queued until the "
                "current pick ends" + (" (replacing an older pending array)" if replaced else "")))
        return self._apply(batch)

    def take_pending(self) -> Decision | None:
        """After a pick: apply the array that arrived while the robot moved, if any."""
        if self.pending is None:
            return None
        batch, self.pending = self.pending, None
        return self._apply(batch)

    def _apply(self, batch: TargetBatch) -> Decision:
        decision = Decision()
        seen: set[int] = set()
        order = sorted(range(len(batch.targets)), key=lambda i: (batch.targets[i].priority, i))
        for i in order:
            t = batch.targets[i]
            if t.cluster_id in seen:
                decision.refused.append(Refusal(t, PickResult.REFUSED_DUPLICATE,
                                                f"cluster {t.cluster_id} appears twice in the array; "
                                                "the higher-priority entry is kept"))
                continue
            seen.add(t.cluster_id)
            if self.attempts.get(t.cluster_id, 0) >= self.max_attempts:
                decision.refused.append(Refusal(t, PickResult.REFUSED_DUPLICATE,
                                                f"cluster {t.cluster_id} already had {self.max_attempts} "
                                                f"attempt(s) in batch {self.batch_id}"))
                continue
            if not all(math.isfinite(float(v)) for v in (*t.grasp_point, t.grasp_yaw)):
                decision.refused.append(Refusal(t, PickResult.REFUSED_UNREACHABLE,
                                                "grasp point or yaw is not finite"))
                continue
            reason = self._reachability(t)
            if reason:
                decision.refused.append(Refusal(t, PickResult.REFUSED_UNREACHABLE, reason))
                continue
            decision.accepted.append(t)
        self.plan = list(decision.accepted)
        decision.message = (f"batch {self.batch_id}: accepted {len(decision.accepted)}, "
                            f"refused {len(decision.refused)}")
        return decision

    def next_target(self) -> Target | None:
        """Pop the highest-priority remaining target and count the attempt."""
        while self.plan:
            t = self.plan.pop(0)
            if self.attempts.get(t.cluster_id, 0) >= self.max_attempts:
                continue
            self.attempts[t.cluster_id] = self.attempts.get(t.cluster_id, 0) + 1
            return t
        return None

    def remaining(self) -> Sequence[Target]:
        return tuple(self.plan)

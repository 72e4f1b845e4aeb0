"""Acceptance of ranked grasp targets: what the robot takes, refuses or keeps for later.

Why: targets come over the network from another node, late, twice, or wrong; the
robot must neither pick from a batch that has left nor grasp one cluster more often
than allowed, nor repeat a grasp that has just failed on an unchanged pile. The rules
(docs/robot.md, "Target acceptance"), applied to each GraspTargetArray:

1. stale: batch_id older than the batch at the evaluation position -> every target
   REFUSED_STALE; batch_id newer than it (not yet arrived) -> refused the same way;
   batch_id 0 (unknown) counts as the current batch.
2. while the robot moves: the array is not applied mid-pick but kept as the pending
   plan (a newer array for the same batch replaces an older pending one) and taken
   when the current pick ends.
3. duplicate (REFUSED_DUPLICATE): a target whose cluster id, or whose cluster (as `identify`
   names it), or whose grasp point within `match_tolerance` came earlier in the same array
   (the distance rule is waived when `identify` names two different clusters: stalks of a
   pile can pass within 30 mm of each other); a target whose cluster has had its `max_attempts` grasps in this batch; a
   retry whose grasp pose repeats a failed one (point within `retry_min_shift` and yaw
   within `retry_min_yaw`; after a finger collision, a point within `collision_retry_min_shift` at any
   yaw) while the pile has not changed since that failure; a target that names no
   present cluster and whose grasp point lies within `match_tolerance` of a grasp that sorted a
   cluster in this batch (a late answer to an older frame: the cluster it means is gone); a
   target within `empty_grasp_radius` of a grasp that closed on no stalk, while the pile has not
   changed since; a pose whose planner score is below -`predicted_failure_below` mm once its
   cluster has had `predicted_failure_attempts` grasps at such poses in this batch (the robot's
   default 0: such poses are never grasped).
4. unreachable: a grasp point that is not finite, or whose path A-B-C-D leaves the
   workspace or the joint limits -> REFUSED_UNREACHABLE with the kinematic reason.
Accepted targets are executed in priority order (1 first; ties keep array order); with `pile_order`
an accepted target goes after every accepted target of the frame that perception sees lying on it
(`Target.lying_on`, stable otherwise: docs/robot.md, "Pile order"); with `pile_order_unpublished`, of
those, the targets that no unpublished region lies on (`Target.unpublished_on`) go first.
A new array for the current batch replaces the remaining plan (the newest frame wins).

A refusal is reported once per batch: the same cluster refused for the same rule in a
later frame is counted in `Decision.repeats`, not reported again (issue: the log repeated
every refusal after every pick).

Cluster identity across frames: perception numbers its clusters per frame, so an id says
nothing about the previous frame. `identify(target)` names the cluster a target's grasp
point lies on (the simulator uses the outcome model's match against the world; a real
line would track clusters between frames); None when it names none, then the target's own
id is the key.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from grasp_fce_common.pose import jaw_yaw_gap
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult
from grasp_fce_robot_sim.robot.robot_config import MATCH_TOLERANCE, RETRY_ORDERS


@dataclass(frozen=True)
class Target:
    """One grasp target in the world frame."""

    cluster_id: int
    priority: int
    grasp_point: np.ndarray       # world, m
    grasp_yaw: float
    score: float = 0.0
    alternatives: tuple[tuple[np.ndarray, float, float], ...] = ()   # retry poses (world point, yaw, planner
    #                                                                  score mm or nan), best first
    origin_point: np.ndarray | None = None   # a retry at an alternative: the offered point (identifies the cluster)
    plan_score: float = math.nan  # the grasp planner's score of the pose, mm (< 0: a margin missed; nan: unknown)
    lying_on: tuple[int, ...] = ()   # cluster_id of the targets of the same frame seen lying on this one
    unpublished_on: int = 0          # regions seen lying on this one that are no target (stalk hidden, ...)
    visible_area_px: int = 0         # pixels of its region in the frame (0: unknown)


@dataclass(frozen=True)
class TargetBatch:
    batch_id: int
    targets: tuple[Target, ...]
    evaluation_time: float = 0.0
    received_at: float = 0.0
    stamp_ns: int = 0              # the stamp of the frame it answers (0: unknown)


@dataclass(frozen=True)
class Refusal:
    target: Target
    result: PickResult
    detail: str
    world_id: int = 0             # the cluster `identify` named, 0 if none


@dataclass
class Decision:
    """What became of one array: accepted in order, refused with reasons, or deferred (queued)."""

    accepted: list[Target] = field(default_factory=list)
    refused: list[Refusal] = field(default_factory=list)     # first-time refusals (reported)
    repeats: int = 0                                         # refusals already reported in this batch
    queued: bool = False
    message: str = ""


@dataclass(frozen=True)
class _Failure:
    point: np.ndarray
    yaw: float
    pile_version: int
    any_pose: bool = False        # the failure does not depend on the pose (pinned): no pose helps on this pile
    own_geometry: bool = False    # the failure depends on the cluster alone (stalk too short or too low): a
    #                               change of the pile does not mend this pose
    collision: bool = False       # the fingers hit a berry on the way down: on the same pile, any yaw at a point
    #                               within collision_retry_min_shift sweeps the same berries
    area_px: int = 0              # the target's visible area (px) in the frame it was taken from (0: unknown)



class TargetQueue:
    """The current batch's plan and the bookkeeping the rules need.

    Retries (docs/robot.md, "Retries"): with `use_alternatives`, a target whose pose repeats a failed one
    of its cluster is taken at its first published alternative that differs from every failed pose of that
    cluster (`retry_min_shift`, `retry_min_yaw_deg`), and right after a failure the cluster's next such
    alternative is put at the end of the current plan (tried when the frame's other targets are used up).
    `same_pose_after_change`: once a pick has changed the pile, a failed pose may be offered again as it
    is (else an alternative is preferred then too). `order`: priority (the evaluator's order) or
    fresh_first (clusters that never failed in this batch first, each group in the evaluator's order)."""

    def __init__(self, reachability: Callable[[Target], str | None], max_attempts: int = 1,
                 identify: Callable[[Target], int | None] | None = None, **settings: Any) -> None:
        """`settings`: the thresholds of `configure` (keywords)."""
        self._reachability = reachability
        self._identify = identify or (lambda t: None)
        self.configure(max_attempts, **settings)
        self.batch_id = 0
        self.plan: list[Target] = []
        self.pending: TargetBatch | None = None
        self.attempts: dict[Hashable, int] = {}
        self.predicted_attempts: dict[Hashable, int] = {}
        self._failures: dict[Hashable, list[_Failure]] = {}
        self._reported: set[tuple[Hashable, str]] = set()
        self.pile_version = 0
        self._sorted_points: list[np.ndarray] = []
        self._empty_spots: list[np.ndarray] = []   # grasps that closed on no stalk, on the pile as it is now

    def configure(self, max_attempts: int = 1, match_tolerance: float = MATCH_TOLERANCE,
                  retry_min_shift: float = 0.005, retry_min_yaw_deg: float = 10.0, use_alternatives: bool = True,
                  same_pose_after_change: bool = True, order: str = "priority",
                  defer_below_score: float | None = None, predicted_failure_attempts: int | None = None,
                  predicted_failure_below: float = 0.0, empty_grasp_radius: float = 0.0,
                  collision_retry_min_shift: float = 0.0, pile_order: bool = False,
                  pile_order_unpublished: bool = False, pinned_retry_area_change: float = 0.0) -> None:
        """Set the rules' thresholds (the constructor's, and a running node's parameter change: they apply
        from the next array on; the batch's attempts and failures are kept)."""
        if order not in RETRY_ORDERS:
            raise ValueError(f"order must be one of {RETRY_ORDERS}, got {order!r}")
        self.use_alternatives = use_alternatives
        self.same_pose_after_change = same_pose_after_change
        self.order = order
        self.defer_below_score = defer_below_score
        self.predicted_failure_attempts = predicted_failure_attempts
        self.predicted_failure_below = predicted_failure_below
        self.max_attempts = max_attempts
        self.empty_grasp_radius = empty_grasp_radius
        self.match_tolerance = match_tolerance
        self.retry_min_shift = retry_min_shift
        self.collision_retry_min_shift = collision_retry_min_shift
        self.retry_min_yaw = math.radians(retry_min_yaw_deg)
        self.pile_order = pile_order
        self.pile_order_unpublished = pile_order_unpublished
        self.pinned_retry_area_change = pinned_retry_area_change

    def new_batch(self, batch_id: int) -> None:
        """The batch at the evaluation position changed: forget the old plan, attempts and refusals."""
        self.batch_id = batch_id
        self.plan = []
        self.pending = None
        self.attempts = {}
        self.predicted_attempts = {}
        self._failures = {}
        self._reported = set()
        self.pile_version = 0
        self._sorted_points = []
        self._empty_spots = []

    def succeeded(self, target: Target) -> None:
        """`target`'s grasp sorted its cluster: a later target that names no present cluster at this
        point means the cluster that is gone (refused, rule 3)."""
        self._sorted_points.append(np.asarray(target.grasp_point, dtype=float).copy())

    def _sorted_here(self, key: Hashable, target: Target) -> bool:
        if key[0] == "world":
            return False
        p = np.asarray(target.grasp_point if target.origin_point is None else target.origin_point, dtype=float)
        return any(float(np.linalg.norm(p - q)) <= self.match_tolerance for q in self._sorted_points)

    def pile_changed(self, drop_plan: bool) -> None:
        """A pick removed a cluster: a grasp that failed before may succeed now (rule 3). With
        drop_plan (closed loop) the rest of the plan, made on the pile before the pick, is dropped."""
        self.pile_version += 1
        self._empty_spots = []          # a cluster may have settled there
        if drop_plan:
            self.plan = []

    def key(self, target: Target) -> Hashable:
        named = target if target.origin_point is None else replace(target, grasp_point=target.origin_point,
                                                                   origin_point=None)
        wid = self._identify(named)
        return ("world", int(wid)) if wid else ("target", int(target.cluster_id))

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

    def take_pending(self, stale: Callable[[TargetBatch], str | None] | None = None) -> Decision | None:
        """After a pick: apply the array that arrived while the robot moved, if any.

        `stale(batch)`: why the array no longer answers the pile as it is, or None. An array queued
        during a pick may answer a frame from before that pick's change; it is checked again now,
        by the same rule as on arrival, and refused as REFUSED_STALE if so."""
        if self.pending is None:
            return None
        batch, self.pending = self.pending, None
        why = stale(batch) if stale is not None else None
        if why:
            return Decision(refused=[Refusal(t, PickResult.REFUSED_STALE, why) for t in batch.targets],
                            message=f"refused {len(batch.targets)} stale target(s): {why}")
        return self._apply(batch)

    def _refusal(self, decision: Decision, key: Hashable, rule: str, target: Target, result: PickResult,
                 detail: str) -> None:
        if (key, rule) in self._reported:
            decision.repeats += 1
            return
        self._reported.add((key, rule))
        wid = key[1] if isinstance(key, tuple) and key[0] == "world" else 0
        decision.refused.append(Refusal(target, result, detail, wid))

    def _same_pose(self, point: np.ndarray, yaw: float, f: _Failure) -> bool:
        """`point`, `yaw` repeat failure `f`: within retry_min_shift and retry_min_yaw; after a finger
        collision on the pile as it still is, any yaw within collision_retry_min_shift (turning the jaw
        about the same point sweeps the berry it hit again: docs/robot.md, "Retries after a finger collision")."""
        shift = float(np.linalg.norm(np.asarray(point, dtype=float) - f.point))
        if f.collision and f.pile_version == self.pile_version and shift <= self.collision_retry_min_shift:
            return True
        return shift <= self.retry_min_shift and jaw_yaw_gap(yaw, f.yaw) <= self.retry_min_yaw

    def _repeated_failure(self, key: Hashable, target: Target, any_pile: bool = False) -> _Failure | None:
        """A failure of this cluster at the target's pose on the pile as it is now (any_pile: on any pile)."""
        for f in self._failures.get(key, ()):
            if self._same_pose(target.grasp_point, target.grasp_yaw, f) and (
                    any_pile or f.own_geometry or f.pile_version == self.pile_version):
                return f
        return None

    def _alternative(self, key: Hashable, target: Target) -> Target | None:
        """The target at its first alternative that differs from every failed pose of its cluster, or None."""
        if not self.use_alternatives:
            return None
        failures = self._failures.get(key, ())
        for k, alt in enumerate(target.alternatives):
            point, yaw = np.asarray(alt[0], dtype=float), float(alt[1])
            score = float(alt[2]) if len(alt) > 2 else math.nan
            if not all(math.isfinite(float(v)) for v in (*point, yaw)):
                continue
            if not any(self._same_pose(point, yaw, f) for f in failures):
                origin = target.origin_point if target.origin_point is not None else target.grasp_point
                return replace(target, grasp_point=point, grasp_yaw=yaw, plan_score=score,
                               alternatives=target.alternatives[k + 1:], origin_point=np.asarray(origin, dtype=float))
        return None

    def _area_unchanged(self, f: _Failure, target: Target) -> bool:
        """`target`'s visible area is within pinned_retry_area_change (relative) of that at failure `f`
        (both known): most likely what lay on the cluster is still there, since a cluster freed from what
        pinned it is usually seen larger (docs/robot.md, "Pinned clusters whose area has not changed")."""
        limit = self.pinned_retry_area_change
        return (limit > 0.0 and f.area_px > 0 and target.visible_area_px > 0
                and abs(target.visible_area_px / f.area_px - 1.0) <= limit)

    def _pinned_here(self, key: Hashable, target: Target, by_area: bool = True) -> _Failure | None:
        """The pinned failure of this cluster that still holds for `target`: one on the pile as it is now,
        else (by_area) one on an earlier pile with the cluster's visible area unchanged since
        (pinned_retry_area_change)."""
        pinned = [f for f in self._failures.get(key, ()) if f.any_pose]
        here = next((f for f in pinned if f.pile_version == self.pile_version), None)
        if here is not None or not by_area:
            return here
        return next((f for f in pinned if self._area_unchanged(f, target)), None)

    def _retry_pose(self, key: Hashable, target: Target, by_area: bool = True) -> Target | None:
        """The pose to try `target` at: itself, an alternative, or None (a repeat of a failed pose)."""
        if self._pinned_here(key, target, by_area) is not None:
            return None
        if self._repeated_failure(key, target, any_pile=True) is None:
            return target
        alternative = self._alternative(key, target)
        unchanged = self._repeated_failure(key, target) is not None
        if unchanged:
            return alternative
        if self.same_pose_after_change or alternative is None:
            return target
        return alternative

    def _apply(self, batch: TargetBatch) -> Decision:
        decision = Decision()
        seen_ids: set[int] = set()
        seen_keys: set[Hashable] = set()
        taken: list[tuple[Target, Hashable]] = []
        held: list[tuple[Target, Hashable, _Failure]] = []   # pinned, area unchanged: only if nothing else goes
        order = sorted(range(len(batch.targets)), key=lambda i: (batch.targets[i].priority, i))
        for i in order:
            t = batch.targets[i]
            finite = all(math.isfinite(float(v)) for v in (*t.grasp_point, t.grasp_yaw))
            key = self.key(t) if finite else ("target", int(t.cluster_id))
            if t.cluster_id in seen_ids:
                self._refusal(decision, key, "twice", t, PickResult.REFUSED_DUPLICATE,
                              f"cluster {t.cluster_id} appears twice in the array; the higher-priority entry "
                              "is kept")
                continue
            seen_ids.add(t.cluster_id)
            near = next((o for o, ok in taken if float(np.linalg.norm(np.asarray(o.grasp_point) - t.grasp_point))
                         <= self.match_tolerance and not (ok[0] == key[0] == "world" and ok != key)),
                        None) if finite else None
            if near is not None or (key[0] == "world" and key in seen_keys):
                other = f"target {near.cluster_id}" if near is not None else "another target"
                why = (f"(grasp points within {self.match_tolerance * 1000:.0f} mm)" if near is not None
                       else "(both name the same world cluster)")
                self._refusal(decision, key, "same point", t,
                              PickResult.REFUSED_DUPLICATE,
                              f"target {t.cluster_id} grasps the same cluster as {other} of higher priority {why}")
                continue
            seen_keys.add(key)
            if finite and self._sorted_here(key, t):
                self._refusal(decision, key, "sorted", t, PickResult.REFUSED_DUPLICATE,
                              f"target {t.cluster_id}: the cluster at its grasp point was sorted in batch "
                              f"{self.batch_id} already (an answer to an older frame)")
                continue
            if self.attempts.get(key, 0) >= self.max_attempts:
                self._refusal(decision, key, "attempts", t, PickResult.REFUSED_DUPLICATE,
                              f"cluster {t.cluster_id}: its {self.max_attempts} attempt(s) of batch "
                              f"{self.batch_id} are used up")
                continue
            if not finite:
                self._refusal(decision, key, "finite", t, PickResult.REFUSED_UNREACHABLE,
                              "grasp point or yaw is not finite")
                continue
            retry = self._retry_pose(key, t)
            pinned = self._pinned_here(key, t) if retry is None else None
            if pinned is not None and pinned.pile_version != self.pile_version:
                held.append((t, key, pinned))
                continue
            if pinned is not None:
                self._refusal(decision, key, "pinned", t, PickResult.REFUSED_DUPLICATE,
                              f"cluster {t.cluster_id} was held but could not be lifted (pinned) and the pile has "
                              "not changed since: no grasp pose can help")
                continue
            self._admit(decision, key, t, retry, taken)
        if held and not decision.accepted:
            # nothing else in this frame can go: a cluster whose area has not changed is tried after all
            for t, key, _ in held:
                self._admit(decision, key, t, self._retry_pose(key, t, by_area=False), taken)
        else:
            for t, key, pinned in held:
                self._refusal(decision, key, "pinned", t, PickResult.REFUSED_DUPLICATE,
                              f"cluster {t.cluster_id} was held but could not be lifted (pinned) and its visible "
                              f"area ({t.visible_area_px} px) is within {self.pinned_retry_area_change:.0%} of that "
                              f"at the failure ({pinned.area_px} px), so what lies on it is still there: it is "
                              "tried only when no other target of the frame can go")
        decision.accepted.sort(key=self._group)     # stable: each group keeps the evaluator's order
        if self.pile_order:
            decision.accepted = pile_precedence(decision.accepted, self.pile_order_unpublished)
        self.plan = list(decision.accepted)
        decision.message = (f"batch {self.batch_id}: accepted {len(decision.accepted)}, "
                            f"refused {len(decision.refused)}"
                            + (f" (+{decision.repeats} refused again, not repeated)" if decision.repeats else ""))
        return decision

    def _admit(self, decision: Decision, key: Hashable, t: Target, retry: Target | None,
               taken: list[tuple[Target, Hashable]]) -> None:
        """The checks after the pinned rule (a repeated pose, an empty spot, a predicted failure, reach):
        `t` at `retry`, its pose for this pile, is accepted or refused."""
        if retry is None:
            same = self._repeated_failure(key, t)
            near = (f"within {self.collision_retry_min_shift * 1000:.0f} mm of one whose fingers hit a "
                    "neighbour's berry, at any yaw" if same is not None and same.collision else
                    f"within {self.retry_min_shift * 1000:.0f} mm and {math.degrees(self.retry_min_yaw):.0f} deg")
            self._refusal(decision, key, "repeat", t, PickResult.REFUSED_DUPLICATE,
                          f"cluster {t.cluster_id}: the grasp pose repeats a failed one ({near}), "
                          + ("which failed for the cluster's own stalk (a pile change cannot mend it)"
                             if same is not None and same.own_geometry else "the pile has not changed since")
                          + (" and no published alternative differs from every failed pose"
                             if self.use_alternatives else ""))
            return
        t = retry
        if self._empty_here(t):
            self._refusal(decision, key, "empty", t, PickResult.REFUSED_DUPLICATE,
                          f"target {t.cluster_id}: a grasp within {self.empty_grasp_radius * 1000:.0f} mm of its "
                          "grasp point closed on no stalk, and the pile has not changed since")
            return
        if self._predicted_used(key, t):
            limit = ("poses predicted to fail are not grasped (predicted_failure_attempts 0)"
                     if self.predicted_failure_attempts == 0 else
                     f"its {self.predicted_failure_attempts} grasp(s) at predicted failures are used")
            self._refusal(decision, key, "predicted", t, PickResult.REFUSED_DUPLICATE,
                          f"cluster {t.cluster_id}: the planner predicts the pose to fail (score "
                          f"{t.plan_score:.1f} mm, below -{self.predicted_failure_below:.1f} mm) and {limit}")
            return
        reason = self._reachability(t)
        if reason:
            self._refusal(decision, key, "unreachable", t, PickResult.REFUSED_UNREACHABLE, reason)
            return
        decision.accepted.append(t)
        taken.append((t, key))

    @staticmethod
    def _scored_below(target: Target, limit: float) -> bool:
        """The planner's score of the pose is known and below `limit` (mm)."""
        return math.isfinite(target.plan_score) and target.plan_score < limit

    def predicted_to_fail(self, target: Target) -> bool:
        """The planner's score of this pose is below -predicted_failure_below (mm): it misses a margin."""
        return self._scored_below(target, -self.predicted_failure_below)

    def _predicted_used(self, key: Hashable, target: Target) -> bool:
        """`target` is a predicted failure and its cluster has had its grasps at predicted failures."""
        return (self.predicted_failure_attempts is not None and self.predicted_to_fail(target)
                and self.predicted_attempts.get(key, 0) >= self.predicted_failure_attempts)

    def deferred(self, target: Target) -> bool:
        """The planner predicts this pose misses a margin by more than the allowance: tried after the others."""
        return self.defer_below_score is not None and self._scored_below(target, self.defer_below_score)

    def _group(self, target: Target) -> tuple[bool, bool]:
        """Order of the groups of a frame's accepted targets (False first): predicted to fail, failed before."""
        return self.deferred(target), self.order == "fresh_first" and self.key(target) in self._failures

    def next_target(self) -> Target | None:
        """Pop the highest-priority remaining target and count the attempt."""
        while self.plan:
            t = self.plan.pop(0)
            key = self.key(t)
            if (self.attempts.get(key, 0) >= self.max_attempts or self._repeated_failure(key, t) is not None
                    or self._predicted_used(key, t) or self._lands_on_used_up(key, t) or self._empty_here(t)):
                continue
            self.attempts[key] = self.attempts.get(key, 0) + 1
            if self.predicted_to_fail(t):
                self.predicted_attempts[key] = self.predicted_attempts.get(key, 0) + 1
            return t
        return None

    def _empty_here(self, target: Target) -> bool:
        """A grasp within empty_grasp_radius of `target`'s grasp point closed on no stalk on this pile."""
        if self.empty_grasp_radius <= 0.0:
            return False
        p = np.asarray(target.grasp_point, dtype=float)
        return any(float(np.linalg.norm(p - q)) <= self.empty_grasp_radius for q in self._empty_spots)

    def _lands_on_used_up(self, key: Hashable, target: Target) -> bool:
        """`target`'s own grasp point names another cluster than its key, one whose attempts are used up
        (an alternative pose that drifted onto a neighbour's stalk)."""
        if target.origin_point is None:
            return False
        here = self._identify(target)
        return bool(here) and ("world", int(here)) != key and \
            self.attempts.get(("world", int(here)), 0) >= self.max_attempts

    def judged(self, target: Target, world_id: int) -> None:
        """The grasp of `target` closed on world cluster `world_id` (the outcome model's match of the grasp
        point used; 0: none). An alternative pose can land on another cluster than the one its target
        names: the attempt then counts for the cluster grasped, as the batch ledger counts it, so that no
        cluster gets more than max_attempts grasps."""
        key = self.key(target)
        grasped = ("world", int(world_id))
        if not world_id or key == grasped:
            return
        if self.attempts.get(key, 0) > 0:
            self.attempts[key] -= 1
        self.attempts[grasped] = self.attempts.get(grasped, 0) + 1

    def failed(self, target: Target, any_pose: bool = False, own_geometry: bool = False,
               empty: bool = False, collision: bool = False) -> Target | None:
        """The grasp of `target` failed: the same pose is not retried until the pile changes. With
        alternatives, the cluster's next distinct alternative joins the end of the plan (returned), if its
        attempts allow and the robot can reach it; with pile_order it still goes before the plan's targets
        it was seen lying on. any_pose: the failure does not depend on the pose
        (FAILED_PINNED: the cluster was held but could not be lifted), so no pose is tried again until a
        pick has changed the pile. own_geometry: the failure depends on the cluster alone (its stalk too
        short or too low for the jaw at that pose), so that pose is not tried again even after a pick has
        changed the pile (a cluster that re-settles is seen at another pose). collision: the fingers hit a
        neighbour's berry, so until the pile changes no pose within collision_retry_min_shift is tried."""
        key = self.key(target)
        self._failures.setdefault(key, []).append(
            _Failure(np.asarray(target.grasp_point, dtype=float).copy(), float(target.grasp_yaw), self.pile_version,
                     any_pose, own_geometry, collision, int(target.visible_area_px)))
        if empty and self.empty_grasp_radius > 0.0:
            self._empty_spots.append(np.asarray(target.grasp_point, dtype=float).copy())
        if any_pose or self.attempts.get(key, 0) >= self.max_attempts:
            return None
        retry = self._alternative(key, target)
        while retry is not None and (self._reachability(retry) or self._predicted_used(key, retry)
                                     or self._lands_on_used_up(key, retry)):
            retry = self._alternative(key, retry)          # the next one after an unreachable alternative
        if retry is not None:
            self.plan.append(retry)
            if self.pile_order:
                # the retry still goes before the targets it was seen lying on: taking one of them
                # first would drop it (damaged) before its alternative pose is tried
                self.plan = pile_precedence(self.plan, self.pile_order_unpublished)
        return retry

    def remaining(self) -> Sequence[Target]:
        return tuple(self.plan)


def pile_precedence(plan: Sequence[Target], unpublished_last: bool = False) -> list[Target]:
    """`plan` reordered so that a target goes after every target of the plan lying on it (`lying_on`),
    the plan's order kept otherwise: each step takes the first remaining target that no remaining one
    lies on (the first remaining when the relation loops).

    `unpublished_last`: of those, a target that nothing unpublished lies on either (`unpublished_on`
    0: no cluster seen without a visible stalk rests on it) comes first; taking the others drops
    that cluster (damaged), while the closed-loop ceiling takes the picks that move nothing first."""
    rest = list(plan)
    out: list[Target] = []
    while rest:
        ids = {t.cluster_id for t in rest}
        free = [i for i, t in enumerate(rest) if not (set(t.lying_on) - {t.cluster_id}) & ids]
        clear = [i for i in free if not rest[i].unpublished_on] if unpublished_last else []
        k = clear[0] if clear else (free[0] if free else 0)
        out.append(rest.pop(k))
    return out

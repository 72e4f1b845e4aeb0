"""The simulated sorting line without ROS: batches, conveyor cycle, target queue, picks in simulated time.

Why pure: the node only moves messages and time; everything that decides (when the belt
stops, which target is taken, what a grasp does to the world, how long a pick takes)
lives here and is driven by `tick(dt)`. The node drains `events` after each call and
publishes them. Sequence per batch (article section 3):

  MOVING (transport_time) -> batch arrives: world generated, STOPPED_AT_EVALUATION,
  EvaluationRequest -> targets arrive -> SORTING: picks in priority order (approach,
  grasp, lift, transfer, lower, release, return), each judged by the outcome model at
  the end of GRASP -> no target left -> RESUMING (resume_time) -> MOVING -> next batch.

Closed loop (cycle.reevaluate_after_each_pick, the default; article text around Eq 37):
when a successful pick has lifted its cluster to B the pile is rendered as it now is
(picked cluster gone, clusters that lay on it settled) and evaluated while the robot
transfers, places and returns (the window T_total + T_d of Eq 37); the next pick is the
best accepted target of that newest frame; the robot waits at C if it is late. A failed
grasp leaves the pile unchanged: the fingers open, the robot lifts back to B (RETURN)
empty and takes the next accepted target of the same frame. The belt resumes when the
newest frame yields no target the robot accepts (closed loop: after up to cycle.second_looks
fresh frames of the unchanged pile, a new image giving perception another chance at what
it missed), or the per-batch budget (picks, seconds) is spent. Open loop (False): one
evaluation per batch, its targets in order.

Time: while the robot stands idle waiting for targets, simulated time holds; when they
arrive it advances by the part of the measured wall latency that the robot's own motion
since the frame did not cover. So the line time is the same at time_scale 0 as at 1
(up to the latency measured), and an evaluator outage costs its real duration.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from grasp_fce_robot_sim.robot.batch_report import BatchLedger, BatchReport
from grasp_fce_robot_sim.robot.conveyor_cycle import BatchTiming, BeltState, ConveyorCycle, Eq37Check, Transition
from grasp_fce_robot_sim.robot.grasp_outcome import GraspOutcome, PickResult, execute_grasp, match_cluster
from grasp_fce_robot_sim.robot.kinematics import ParallelRobotKinematics, ToolPose, UnreachableError, wrap_grasp_yaw
from grasp_fce_robot_sim.robot.robot_config import CycleConfig, RobotConfig
from grasp_fce_robot_sim.robot.target_queue import Decision, Refusal, Target, TargetBatch, TargetQueue
from grasp_fce_robot_sim.robot.trajectory import (
    JointTrajectory,
    Phase,
    PickPath,
    Trajectory,
    build_trajectory,
    pick_path,
    pick_trajectory,
    sample_joint_trajectory,
)


# --- events for the node -----------------------------------------------------------------------------
@dataclass(frozen=True)
class ConveyorEvent:
    transition: Transition
    clusters_remaining: int


@dataclass(frozen=True)
class EvaluationRequest:
    """Render the world now and publish images + ground truth (one stamp)."""

    batch_id: int
    world: Any
    frame_index: int
    reason: str


@dataclass(frozen=True)
class PickReport:
    batch_id: int
    cluster_id: int                 # the target's cluster id
    priority: int
    result: PickResult
    detail: str
    damaged: tuple[int, ...] = ()
    cycle_time: float = 0.0


@dataclass(frozen=True)
class LogEvent:
    level: str                      # "info" | "warn" | "error"
    text: str


@dataclass(frozen=True)
class BatchDone:
    timing: BatchTiming
    picked: int
    failed: int
    refused: int
    left_on_belt: int
    report: BatchReport | None = None


@dataclass(frozen=True)
class RobotSample:
    t: float
    position: np.ndarray            # world, m
    yaw: float
    joints: np.ndarray
    joint_velocities: np.ndarray
    phase: Phase
    batch_id: int
    cluster_id: int


@dataclass
class _ActivePick:
    target: Target
    traj: Trajectory
    joints: JointTrajectory
    path: PickPath
    grasp_end: float
    lift_end: float
    t: float = 0.0
    judged: bool = False
    outcome: GraspOutcome | None = None
    retreat_offset: float = 0.0     # time already spent before a retreat replaced the trajectory
    reevaluated: bool = False


@dataclass
class _BatchStats:
    picked: int = 0
    failed: int = 0
    refused: int = 0


def queue_settings(c: CycleConfig) -> dict[str, Any]:
    """TargetQueue's thresholds from the cycle parameters (TargetQueue.configure's keywords): the one place
    that maps them, for the line's constructor and for a running node's parameter change."""
    return dict(max_attempts=c.max_attempts, match_tolerance=c.grasp_match_tolerance,
                retry_min_shift=c.retry_min_shift, retry_min_yaw_deg=c.retry_min_yaw_deg,
                use_alternatives=c.retry_alternatives, same_pose_after_change=c.retry_same_pose_after_change,
                order=c.retry_order,
                defer_below_score=-c.defer_margin_miss_mm if c.defer_predicted_failures else None,
                predicted_failure_attempts=c.predicted_failure_attempts,
                predicted_failure_below=c.predicted_failure_margin_mm, empty_grasp_radius=c.empty_grasp_radius,
                collision_retry_min_shift=c.collision_retry_min_shift, pile_order=c.pile_order,
                pile_order_unpublished=c.pile_order_unpublished, pinned_retry_area_change=c.pinned_retry_area_change)


class SortingLine:
    """The whole line in simulated time; call `tick(dt, wall_now)` and drain `events`."""

    def __init__(self, config: RobotConfig, world_factory: Callable[[int], Any],
                 kinematics: ParallelRobotKinematics | None = None) -> None:
        self.config = config
        self.world_factory = world_factory
        self.kin = kinematics or ParallelRobotKinematics(config.geometry, config.limits)
        self.conveyor = ConveyorCycle()
        c = config.cycle
        self.queue = TargetQueue(self._reachability, identify=self._identify, **queue_settings(c))
        self.ledger: BatchLedger | None = None
        self.reports: list[BatchReport] = []
        self._line_mark = 0.0             # simulated time the belt started bringing the current batch
        self._wait_ref: tuple[float, float] | None = None   # (wall, sim) of the outstanding frame
        self._budget_note = ""
        self.events: list[Any] = []
        self.world: Any = None
        self.sim_time = 0.0
        self.mode = "transport"
        self._mode_until = config.cycle.conveyor_transport_time
        home = np.asarray(config.path.home, dtype=float)
        self.pose = ToolPose(float(home[0]), float(home[1]), float(home[2]), 0.0)
        self._joints = self.kin.joint_angles(self.kin.pose_from_world(home, 0.0))
        self._joint_vel = np.zeros(4)
        self._phase = Phase.IDLE
        self._active: _ActivePick | None = None
        self._frame_index = 0
        self._eval_requested_wall: float | None = None
        self._eval_published_wall: float | None = None
        self._awaiting_eval = False
        self._retries_left = config.cycle.evaluation_retries
        self._looks_left = config.cycle.second_looks
        self._second_look = False           # the outstanding frame is a second look (no pick window: no Eq 37)
        self._last_window: float | None = None
        self.timing: BatchTiming | None = None
        self._stats = _BatchStats()
        self.completed: list[BatchTiming] = []
        self.last_eq37: Eq37Check | None = None
        self.finished = False
        # why an array (queued during a pick) no longer answers the pile as it is, or None; set by the
        # node, which knows the frames' stamps (node/frame_stamps.py)
        self.stale_reason: Callable[[TargetBatch], str | None] | None = None
        first = Transition(0.0, BeltState.MOVING, 0, "belt moving, first batch on its way")
        self.events.append(ConveyorEvent(first, 0))

    # --- helpers ------------------------------------------------------------------------------------
    def _log(self, level: str, text: str) -> None:
        self.events.append(LogEvent(level, text))

    def _remaining(self) -> int:
        return 0 if self.world is None else len(self.world.clusters)

    def _conveyor(self, transition: Transition) -> None:
        self.events.append(ConveyorEvent(transition, self._remaining()))

    def _identify(self, target: Target) -> int | None:
        """The world cluster a target's grasp point names (the outcome model's match), None if none."""
        if self.world is None:
            return None
        c = self.config.cycle
        cid, _ = match_cluster(self.world, target.cluster_id, np.asarray(target.grasp_point, dtype=float),
                               c.grasp_match_tolerance, c.match_mode)
        return int(cid) or None

    def _reachability(self, target: Target) -> str | None:
        pp = pick_path(target.grasp_point, wrap_grasp_yaw(target.grasp_yaw), self.config.path)
        for name, pose in (("A", pp.a), ("B", pp.b), ("C", pp.c), ("D", pp.d)):
            reason = self.kin.reachable(self.kin.pose_from_world(pose.position(), pose.yaw))
            if reason:
                return f"point {name} ({pose.x:.3f}, {pose.y:.3f}, {pose.z:.3f}) m: {reason}"
        return None

    def nominal_window(self) -> float:
        """T_BC + T_CD + T_d + T_DC of a pick at the belt centre (Eq 37), before any pick ran."""
        traj, _ = pick_trajectory(self.pose, np.array([0.0, 0.0, 0.05]), 0.0, self.config.path, self.config.motion)
        return _window(traj)

    def sample(self) -> RobotSample:
        return RobotSample(self.sim_time, self.pose.position(), self.pose.yaw, self._joints.copy(),
                           self._joint_vel.copy(), self._phase, self.conveyor.batch_id,
                           self._active.target.cluster_id if self._active else 0)

    @property
    def robot_moving(self) -> bool:
        return self._active is not None

    @property
    def next_start(self) -> np.ndarray:
        """Where the next pick starts: C of the pick under way, else where the tool is."""
        if self._active is not None:
            return self._active.path.c.position()
        return self.pose.position()

    @property
    def waiting_since(self) -> float | None:
        """Wall time the idle robot has been waiting for targets since (first publication), else None."""
        if self.mode != "await_targets" or not self._awaiting_eval or self._wait_ref is None:
            return None
        return self._wait_ref[0]

    # --- inputs -------------------------------------------------------------------------------------
    def evaluation_published(self, wall_now: float) -> None:
        """The node has published the images of the last EvaluationRequest (evaluation starts now)."""
        self._eval_published_wall = wall_now
        if self._wait_ref is not None and self._wait_ref[0] is None:
            self._wait_ref = (wall_now, self._wait_ref[1])

    def submit_targets(self, batch: TargetBatch, wall_now: float) -> Decision:
        """A GraspTargetArray arrived (already converted to the world frame)."""
        if self.mode in ("transport", "resuming") or self.finished:
            why = f"no batch at the evaluation position (belt {self.conveyor.state.name})"
            decision = Decision(refused=[Refusal(t, PickResult.REFUSED_STALE, why) for t in batch.targets],
                                message=f"refused {len(batch.targets)} target(s): {why}")
            self._report_refusals(decision, batch.batch_id or self.conveyor.batch_id)
            return decision
        fresh = (batch.batch_id or self.conveyor.batch_id) == self.conveyor.batch_id
        if fresh and self._awaiting_eval:
            if self.mode == "await_targets":
                self._charge_wait(wall_now)
            else:                                    # came during the pick: the robot did not wait
                self._wait_ref = None
        if fresh and self._awaiting_eval and self._eval_published_wall is not None:
            t_eval = max(0.0, wall_now - self._eval_published_wall)
            if self.timing is not None:
                self.timing.evaluations.append(t_eval)
            if self._second_look:                    # the robot stood idle: no carry window to check
                self._log("info", f"batch {self.conveyor.batch_id}: second look evaluated in {t_eval:.3f} s "
                          "(the robot waited; not a pick window, no Eq 37 check)")
                self._second_look = False
            else:
                window = self._last_window if self._last_window is not None else self.nominal_window()
                check = Eq37Check(t_eval=t_eval, window=window)
                self.last_eq37 = check
                if self.timing is not None:
                    self.timing.eq37.append(check)
                self._log("info" if check.ok else "warn",
                          f"batch {self.conveyor.batch_id}: {check.message()} "
                          f"(evaluator reported {batch.evaluation_time:.3f} s)")
            self._awaiting_eval = False
        if fresh and not batch.targets:
            self._log("warn", f"batch {self.conveyor.batch_id}: the evaluation gave no targets while "
                      f"{self._remaining()} cluster(s) lie on the belt (no stalk found?)")
        decision = self.queue.submit(batch, robot_moving=self.robot_moving)
        if not decision.queued:
            self._note_decision(decision)
        self._report_refusals(decision, batch.batch_id or self.conveyor.batch_id)
        self._log("info", decision.message)
        if not decision.queued and self.mode == "await_targets" and fresh:
            self._after_plan_change(wall_now)
        return decision

    def _charge_wait(self, wall_now: float) -> None:
        """The idle robot waited for targets: advance simulated time by what its motion did not cover."""
        if self._wait_ref is None or self._wait_ref[0] is None:
            return
        wall0, sim0 = self._wait_ref
        wait = max(0.0, (wall_now - wall0) - (self.sim_time - sim0))
        self.sim_time += wait
        if self.timing is not None:
            self.timing.robot_wait += wait
        self._wait_ref = None

    def _note_decision(self, decision: Decision) -> None:
        """Ledger: which world clusters the array named, and which were refused as unreachable."""
        if self.ledger is None:
            return
        for t in decision.accepted:
            self.ledger.seen(self._identify(t) or 0)
        for r in decision.refused:
            if r.result == PickResult.REFUSED_UNREACHABLE:
                self.ledger.unreachable(r.world_id, r.detail)
            else:
                self.ledger.refusal(r.world_id, r.detail)

    def _report_refusals(self, decision: Decision, batch_id: int) -> None:
        for r in decision.refused:
            if batch_id == self.conveyor.batch_id:
                self._stats.refused += 1
                if self.ledger is not None:
                    self.ledger.refused += 1
            self.events.append(PickReport(batch_id, r.target.cluster_id, r.target.priority, r.result, r.detail))
            self._log("warn", f"target cluster {r.target.cluster_id} (priority {r.target.priority}) "
                      f"{r.result.name}: {r.detail}")

    # --- time -----------------------------------------------------------------------------------------
    def tick(self, dt: float, wall_now: float) -> None:
        """Advance simulated time by dt (s)."""
        if self.finished:
            return
        if self.mode != "await_targets":     # an idle wait is charged when the targets come (_charge_wait)
            self.sim_time += dt
        if self.mode == "transport" and self.sim_time >= self._mode_until:
            self._arrive(wall_now)
        elif self.mode == "await_targets":
            self._phase = Phase.IDLE
            self._joint_vel = np.zeros(4)
            ref = self._eval_published_wall
            if ref is not None and wall_now - ref > self.config.cycle.target_timeout:
                if self._retries_left > 0 and self._awaiting_eval:
                    self._retries_left -= 1
                    self._log("warn", f"batch {self.conveyor.batch_id}: no targets within "
                              f"{self.config.cycle.target_timeout:.1f} s of the images; publishing them again")
                    self._request_evaluation("no targets: evaluation repeated", wall_now)
                    return
                if self._awaiting_eval:
                    self._charge_wait(wall_now)
                self._log("warn", f"batch {self.conveyor.batch_id}: no usable targets within "
                          f"{self.config.cycle.target_timeout:.1f} s of the last frame "
                          f"({self.config.cycle.evaluation_retries} frame(s) published again); giving up the batch")
                self._awaiting_eval = False
                self._resume("no targets within the timeout (evaluator outage limit)")
        elif self.mode == "picking":
            self._advance_pick(dt, wall_now)
        elif self.mode == "resuming" and self.sim_time >= self._mode_until:
            self._conveyor(self.conveyor.moving(self.sim_time))
            self.world = None
            batches = self.config.cycle.batches
            if batches and self.conveyor.batch_id >= batches:
                self.finished = True
                self._log("info", f"all {batches} batch(es) done")
            else:
                self.mode = "transport"
                self._mode_until = self.sim_time + self.config.cycle.conveyor_transport_time

    def _arrive(self, wall_now: float) -> None:
        batch_id = self.conveyor.batch_id + 1
        try:
            self.world = self.world_factory(batch_id)
        except Exception as exc:  # the world generator failed for this seed: skip the batch, keep running
            self._log("error", f"batch {batch_id}: could not generate the world: {exc}")
            self.world = None
        self.queue.new_batch(batch_id)
        self._stats = _BatchStats()
        self.ledger = BatchLedger(batch_id, self._remaining())
        self._budget_note = ""
        self.timing = BatchTiming(batch_id, stopped_at=self.sim_time)
        self._conveyor(self.conveyor.arrive(batch_id, self.sim_time))
        if self.world is None or not self.world.clusters:
            self._resume("empty batch")
            return
        self.mode = "await_targets"
        self._retries_left = self.config.cycle.evaluation_retries
        self._looks_left = self.config.cycle.second_looks
        self._second_look = False
        self._request_evaluation("batch arrived", wall_now)

    def _request_evaluation(self, reason: str, wall_now: float) -> None:
        self._frame_index += 1
        self._awaiting_eval = True
        self._eval_requested_wall = wall_now
        self._eval_published_wall = wall_now          # until the node says when it really published
        if self._wait_ref is None:                   # a repeated frame keeps the first one's reference
            self._wait_ref = (None, self.sim_time)
        self.events.append(EvaluationRequest(self.conveyor.batch_id, self.world, self._frame_index, reason))

    def _after_plan_change(self, wall_now: float) -> None:
        """Robot idle at the evaluation position: start the next pick, wait, or resume."""
        if self._awaiting_eval and self.config.cycle.reevaluate_after_each_pick and self._remaining():
            self.mode = "await_targets"              # wait for the re-evaluation (the robot waits, Eq 37)
            return
        budget = self._budget_spent()
        if budget:
            if self.ledger is not None:
                self.ledger.budget_spent = True
            self._resume(budget)
            return
        while True:
            target = self.queue.next_target()
            if target is None:
                break
            if self._start_pick(target):
                if self.conveyor.state == BeltState.STOPPED_AT_EVALUATION:
                    self._conveyor(self.conveyor.start_sorting(self.sim_time))
                return
        if (self._remaining() and self._looks_left > 0 and self.world is not None
                and self.config.cycle.reevaluate_after_each_pick):
            self._looks_left -= 1
            self._second_look = True
            self.mode = "await_targets"
            self._retries_left = self.config.cycle.evaluation_retries
            self._log("info", f"batch {self.conveyor.batch_id}: no acceptable target left with {self._remaining()} "
                      f"cluster(s) on the belt: a second look at the unchanged pile ({self._looks_left} more "
                      "before the belt resumes)")
            self._request_evaluation("second look: no acceptable target left", wall_now)
            return
        self._resume("batch sorted" if not self._remaining() else "no acceptable target left")

    def _budget_spent(self) -> str:
        """Why the per-batch budget (cycle.max_picks_per_batch, cycle.max_batch_time) ends the batch, or ''."""
        c = self.config.cycle
        attempts = self.ledger.attempts if self.ledger is not None else 0
        if c.max_picks_per_batch and attempts >= c.max_picks_per_batch:
            return f"budget spent: {attempts} grasp(s), cycle.max_picks_per_batch {c.max_picks_per_batch}"
        if c.max_batch_time and self.timing is not None and self.sim_time - self.timing.stopped_at >= c.max_batch_time:
            return (f"budget spent: stopped {self.sim_time - self.timing.stopped_at:.1f} s, cycle.max_batch_time "
                    f"{c.max_batch_time:.1f} s")
        return ""

    def _start_pick(self, target: Target) -> bool:
        yaw = wrap_grasp_yaw(target.grasp_yaw)
        try:
            traj, pp = pick_trajectory(self.pose, target.grasp_point, yaw, self.config.path, self.config.motion)
            joints = sample_joint_trajectory(traj, self.kin, self.config.motion.control_rate)
        except (UnreachableError, ValueError) as exc:
            reason = exc.reason if isinstance(exc, UnreachableError) else str(exc)
            self._stats.refused += 1
            if self.ledger is not None:
                self.ledger.refused += 1
                self.ledger.unreachable(self._identify(target) or 0, f"path not feasible: {reason}")
            self.events.append(PickReport(self.conveyor.batch_id, target.cluster_id, target.priority,
                                          PickResult.REFUSED_UNREACHABLE, f"path not feasible: {reason}"))
            self._log("warn", f"cluster {target.cluster_id}: path not feasible: {reason}")
            return False
        grasp_idx = next(i for i, s in enumerate(traj.segments) if s.phase == Phase.GRASP)
        lift_idx = next(i for i, s in enumerate(traj.segments) if s.phase == Phase.LIFT)
        self._active = _ActivePick(target, traj, joints, pp,
                                   grasp_end=traj.starts[grasp_idx] + traj.segments[grasp_idx].duration,
                                   lift_end=traj.starts[lift_idx] + traj.segments[lift_idx].duration)
        self.mode = "picking"
        self._log("info", f"batch {self.conveyor.batch_id}: picking cluster {target.cluster_id} "
                  f"(priority {target.priority}), planned cycle {traj.duration:.3f} s")
        return True

    def _advance_pick(self, dt: float, wall_now: float) -> None:
        act = self._active
        act.t += dt
        if not act.judged and act.t >= act.grasp_end:
            act.t = max(act.t, act.grasp_end)
            self._judge(act)
        if (act.judged and act.outcome is not None and act.outcome.success and not act.reevaluated
                and self.config.cycle.reevaluate_after_each_pick and act.t >= act.lift_end + act.retreat_offset):
            act.reevaluated = True
            self._last_window = _window(act.traj)
            if self._remaining():
                self._retries_left = self.config.cycle.evaluation_retries
                self._conveyor(self.conveyor.reevaluate(self.sim_time))
                self._request_evaluation("re-evaluation after a pick", wall_now)
        self._set_state_from(act, min(act.t - act.retreat_offset, act.traj.duration))
        if act.t - act.retreat_offset >= act.traj.duration:
            self._finish_pick(act, wall_now)

    def _judge(self, act: _ActivePick) -> None:
        t = act.target
        oc = execute_grasp(self.world, t.cluster_id, t.grasp_point, wrap_grasp_yaw(t.grasp_yaw),
                           self.config.gripper, self.config.outcome,
                           match_tolerance=self.config.cycle.grasp_match_tolerance,
                           match_mode=self.config.cycle.match_mode)
        act.judged = True
        act.outcome = oc
        self.queue.judged(t, oc.cluster_id)
        if self.ledger is not None:
            self.ledger.attempted(oc.cluster_id, oc.success, f"{oc.result.name}: {oc.detail}", oc.damaged,
                                  result=oc.result.name, score=t.plan_score)
        if oc.success:
            self.queue.succeeded(t)
            self.queue.pile_changed(drop_plan=self.config.cycle.reevaluate_after_each_pick)
            return
        retry = self.queue.failed(t, any_pose=oc.result == PickResult.FAILED_PINNED,
                                  own_geometry=oc.result in (PickResult.FAILED_STALK_TOO_SHORT,
                                                             PickResult.FAILED_STALK_TOO_LOW),
                                  empty=oc.result == PickResult.FAILED_NOT_FOUND,
                                  collision=oc.result == PickResult.FAILED_FINGER_COLLISION)
        if retry is not None:
            shift = float(np.linalg.norm(np.asarray(retry.grasp_point) - np.asarray(t.grasp_point))) * 1000.0
            self._log("info", f"batch {self.conveyor.batch_id}: cluster {t.cluster_id} will be retried at an "
                      f"alternative pose ({shift:.0f} mm, yaw {math.degrees(retry.grasp_yaw):.0f} deg) after the "
                      "frame's other targets")
        # Fingers open; lift back to B empty, from where the next approach starts.
        here = act.path.a
        retreat = build_trajectory([(act.path.b, Phase.RETURN, 0.0)], here, self.config.motion)
        try:
            joints = sample_joint_trajectory(retreat, self.kin, self.config.motion.control_rate)
        except UnreachableError:                    # B was checked on acceptance; keep the full path then
            return
        act.retreat_offset = act.grasp_end
        act.traj = retreat
        act.joints = joints

    def _set_state_from(self, act: _ActivePick, t: float) -> None:
        jt = act.joints
        k = int(min(len(jt.times) - 1, max(0, np.searchsorted(jt.times, t - 1e-12))))
        st = act.traj.sample(t)
        self.pose = ToolPose(float(st.position[0]), float(st.position[1]), float(st.position[2]), float(st.yaw))
        self._joints = jt.positions[k].copy()
        self._joint_vel = jt.velocities[k].copy()
        self._phase = st.phase

    def _finish_pick(self, act: _ActivePick, wall_now: float) -> None:
        oc = act.outcome
        cycle = act.retreat_offset + act.traj.duration
        if oc is not None and oc.success:
            self._stats.picked += 1
            self._looks_left = self.config.cycle.second_looks     # the pile changed: new looks when stuck again
            self._last_window = _window(act.traj) if self._last_window is None or not act.reevaluated \
                else self._last_window
        else:
            self._stats.failed += 1
        if self.timing is not None:
            self.timing.pick_cycle_times.append(cycle)
        result = oc.result if oc is not None else PickResult.FAILED_NOT_FOUND
        detail = oc.detail if oc is not None else "not judged"
        self.events.append(PickReport(self.conveyor.batch_id, act.target.cluster_id, act.target.priority,
                                      result, detail, tuple(oc.damaged) if oc else (), cycle))
        self._log("info" if result == PickResult.SUCCESS else "warn",
                  f"batch {self.conveyor.batch_id}: cluster {act.target.cluster_id} {result.name} "
                  f"({detail}), cycle {cycle:.3f} s")
        self._active = None
        self._phase = Phase.IDLE
        self._joint_vel = np.zeros(4)
        self.mode = "await_targets"
        pending = self.queue.take_pending(self.stale_reason)
        if pending is not None:
            self._note_decision(pending)
            self._report_refusals(pending, self.conveyor.batch_id)
            self._log("info", "applied targets that arrived during the pick: " + pending.message)
        self._after_plan_change(wall_now)

    def _resume(self, why: str) -> None:
        self._active = None
        self._phase = Phase.IDLE
        self._joint_vel = np.zeros(4)
        self._conveyor(self.conveyor.resume(self.sim_time, f"batch {self.conveyor.batch_id}: {why}"))
        self.mode = "resuming"
        self._mode_until = self.sim_time + self.config.cycle.resume_time
        if self.timing is not None:
            self.timing.resumed_at = self.sim_time
            self.completed.append(self.timing)
            left = self._remaining()
            line_time = self.sim_time + self.config.cycle.resume_time - self._line_mark
            self._line_mark = self.sim_time + self.config.cycle.resume_time
            report = None
            if self.ledger is not None:
                ids = self.world.clusters if self.world is not None else {}
                report = self.ledger.report(ids, self.config.cycle.max_attempts, [c.ok for c in self.timing.eq37],
                                            self.timing.pick_cycle_times, line_time, why)
                self.reports.append(report)
            self.events.append(BatchDone(self.timing, self._stats.picked, self._stats.failed,
                                         self._stats.refused, left, report))
            self._log("info", self.timing.summary())
            if report is not None:
                self._log("warn" if left and why != "batch sorted" and "acceptable" not in why else "info",
                          f"{report.summary()}; resumed: {why}")
                for d in report.left_detail:
                    self._log("info", f"batch {self.conveyor.batch_id}: left on the belt: {d}")


def _window(traj: Trajectory) -> float:
    """T_BC + T_CD + T_d + T_DC of a pick trajectory (from the start of TRANSFER to the end)."""
    idx = [i for i, s in enumerate(traj.segments) if s.phase == Phase.TRANSFER]
    if not idx:
        return math.nan
    return traj.duration - traj.starts[idx[0]]


__all__ = ["BatchDone", "ConveyorEvent", "EvaluationRequest", "LogEvent", "PickReport", "RobotSample",
           "SortingLine"]

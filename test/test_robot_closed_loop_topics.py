"""The closed-loop sorting cycle through real DDS topics (issue 9) and the robot-side faults (issue 12).

robot_sim_node runs in-process at time_scale 0 with rendering off (ground truth only); an
evaluator stand-in answers each /sim/ground_truth frame with targets at the truth's grasp
poses, in an order the test chooses. The per-batch report is read from /diagnostics, the
log levels from /rosout.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Point  # noqa: E402
from rcl_interfaces.msg import Log  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from grasp_fce_msgs.msg import (  # noqa: E402
    ConveyorState,
    GraspTarget,
    GraspTargetArray,
    PickOutcome,
    RobotState,
    SceneTruth,
)
from grasp_fce_robot_sim.node.ros_messages import BATCH_REPORT_STATUS, LINE_STATUS, batch_report_from_status  # noqa: E402
from grasp_fce_robot_sim.robot_sim_node import RobotSimNode  # noqa: E402

pytestmark = [pytest.mark.ros]

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE)
REFUSED = (PickOutcome.REFUSED_STALE, PickOutcome.REFUSED_UNREACHABLE, PickOutcome.REFUSED_DUPLICATE)
FAKE_EVALUATOR = Path(__file__).with_name("fake_evaluator_process.py")

# position_constraints, seed 1, 2 clusters: cluster 2 lies on cluster 1 and pins it (FAILED_PINNED while
# 2 is there); with 2 gone, 1 is picked at the same pose (checked by the tests below, not assumed).
PINNED_PILE = {"cycle.family": "position_constraints", "cycle.seed": 1, "cycle.n_clusters": 2}


def _overrides(**extra):
    values = {"cycle.time_scale": 0.0, "cycle.batches": 1, "cycle.family": "robot_pose", "cycle.seed": 3,
              "cycle.n_clusters": 3, "cycle.conveyor_transport_time": 0.2, "cycle.resume_time": 0.1,
              "cycle.target_timeout": 30.0, "render.enabled": False, "markers.rate": 0.0,
              "motion.control_rate": 50.0, "diagnostics.period": 0.2}
    values.update(extra)
    return [Parameter(k, value=v) for k, v in values.items()]


def _targets(truth: SceneTruth, order: list[int], poses: dict[int, tuple] | None = None) -> GraspTargetArray:
    out = GraspTargetArray(header=truth.header, batch_id=truth.batch_id, method="test")
    by_id = {c.id: c for c in truth.clusters}
    for prio, cid in enumerate(order, start=1):
        c = by_id[cid]
        point, yaw = (poses or {}).get(cid, (c.grasp_point, c.grasp_yaw))
        out.targets.append(GraspTarget(cluster_id=cid, priority=prio, grasp_frame_id="world", grasp_point=point,
                                       grasp_yaw=yaw))
    return out


class Line:
    """robot_sim_node plus an observer node (outcomes, states, truths, diagnostics, /rosout)."""

    def __init__(self, ros_context, **params):
        self.sim = RobotSimNode(context=ros_context, parameter_overrides=_overrides(**params))
        self.node = rclpy.create_node("line_observer", context=ros_context)
        self.truths, self.outcomes, self.states, self.reports, self.logs, self.line_status = [], [], [], [], [], []
        self.pub = self.node.create_publisher(GraspTargetArray, "/fce/grasp_targets", RELIABLE)
        self.node.create_subscription(SceneTruth, "/sim/ground_truth", self._on_truth, LATCHED)
        self.node.create_subscription(PickOutcome, "/robot/pick_outcome", self.outcomes.append, RELIABLE)
        self.node.create_subscription(ConveyorState, "/conveyor/state", self.states.append, LATCHED)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, RELIABLE)
        self.node.create_subscription(Log, "/rosout", self._on_log, QoSProfile(depth=500))
        self.answer = None                      # truth -> GraspTargetArray | None
        self.ex = SingleThreadedExecutor(context=ros_context)
        self.ex.add_node(self.sim)
        self.ex.add_node(self.node)

    def _on_truth(self, msg: SceneTruth) -> None:
        self.truths.append(msg)
        if self.answer is not None:
            out = self.answer(msg)
            if out is not None:
                self.pub.publish(out)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == BATCH_REPORT_STATUS:
                self.reports.append(batch_report_from_status(st))
            elif st.name == LINE_STATUS:
                self.line_status.append(st)

    def _on_log(self, msg: Log) -> None:
        if msg.name == "robot_sim_node":
            self.logs.append(msg)

    def judged(self) -> list[PickOutcome]:
        return [o for o in self.outcomes if o.result not in REFUSED]

    def close(self) -> None:
        self.ex.shutdown()
        self.sim.destroy_node()
        self.node.destroy_node()


def _lowest_first(truth: SceneTruth) -> list[int]:
    """The worst order for a pile: the supporting cluster before the one lying on it."""
    return [c.id for c in sorted(truth.clusters, key=lambda c: (len(c.resting_on), c.id))]


@pytest.mark.slow
@pytest.mark.parametrize("closed", [True, False], ids=["closed_loop", "open_loop"])
def test_a_pinned_pile_is_sorted_completely_in_the_closed_loop_only(ros_context, spin, closed):
    """The stand-in ranks the pinned (lower) cluster first. Closed loop: it fails (pinned), the upper one is
    picked, the next frame shows the settled pile and the lower one is picked after the upper. Open loop: one
    ranking per batch, so the lower one stays on the belt with its attempt used."""
    line = Line(ros_context, **PINNED_PILE, **{"cycle.reevaluate_after_each_pick": closed})
    line.answer = lambda truth: _targets(truth, _lowest_first(truth))
    try:
        assert spin(line.ex, lambda: line.reports, 60.0), [(o.cluster_id, o.result) for o in line.outcomes]
        first = line.truths[0]
        lower, upper = _lowest_first(first)
        report = line.reports[0]
        judged = [(o.cluster_id, o.result) for o in line.judged()]
        assert judged[:2] == [(lower, PickOutcome.FAILED_PINNED), (upper, PickOutcome.SUCCESS)], judged
        if closed:
            assert judged == [(lower, PickOutcome.FAILED_PINNED), (upper, PickOutcome.SUCCESS),
                              (lower, PickOutcome.SUCCESS)]
            assert (report.on_belt, report.sorted, report.attempts, report.left_on_belt) == (2, 2, 3, 0)
            assert report.grasps == {"FAILED_PINNED": 1, "SUCCESS": 2}     # by outcome, over /diagnostics
            # ... and by the band of the targets' planner score (grasp_score 0, the message's default)
            assert report.grasps_by_score == {"0_to_5": {"FAILED_PINNED": 1, "SUCCESS": 2}}
            assert len(line.truths) == 2 and [c.id for c in line.truths[1].clusters] == [lower]
            assert report.eq37_checked == 2 and report.eq37_held == 2
        else:
            assert len(judged) == 2 and len(line.truths) == 1
            assert (report.on_belt, report.sorted, report.attempts) == (2, 1, 2)
            assert report.grasps == {"FAILED_PINNED": 1, "SUCCESS": 1}
            assert report.left_on_belt == 1 and report.left["failed"] == 1, report
            tries = line.sim.line.config.cycle.max_attempts
            assert f"1 of {tries}, last: FAILED_PINNED" in report.left_detail[0], report.left_detail
        assert not [o for o in line.outcomes if o.result in REFUSED]        # nothing refused, nothing counted twice
    finally:
        line.close()


def _bad_pose(truth: SceneTruth, cid: int, shift_mm: float) -> tuple[Point, float]:
    """A grasp point on the stalk's B end, against the cluster's own berries (FAILED_STALK_TOO_SHORT),
    moved `shift_mm` along the stalk so that a retry differs from the failed pose."""
    c = next(c for c in truth.clusters if c.id == cid)
    a, b = c.stalk_a, c.stalk_b
    d = [b.x - a.x, b.y - a.y, b.z - a.z]
    n = sum(v * v for v in d) ** 0.5
    u = [v / n for v in d]
    s = -shift_mm / 1000.0
    return Point(x=b.x + u[0] * s, y=b.y + u[1] * s, z=b.z + u[2] * s), c.grasp_yaw


@pytest.mark.slow
def test_a_cluster_that_fails_twice_is_left_on_the_belt_with_its_reason(ros_context, spin):
    """Cluster X is offered first in every frame at a pose against its own berries, 6 mm further along the
    stalk each frame (a retry must differ from the failed pose). It fails twice (cycle.max_attempts 2), the
    third offer is refused once as 'attempts used up', and the batch report names X with its last failure.
    (retry_order priority: X stays first in every frame, as the stand-in ranks it.)"""
    line = Line(ros_context, **{"cycle.n_clusters": 3, "cycle.max_attempts": 2, "cycle.retry_order": "priority"})
    frames = []

    def answer(truth: SceneTruth) -> GraspTargetArray:
        frames.append(truth)
        ids = sorted(c.id for c in truth.clusters)
        x = min(c.id for c in line.truths[0].clusters)
        order = [x] + [i for i in ids if i != x] if x in ids else ids
        return _targets(truth, order, {x: _bad_pose(truth, x, 6.0 * len(frames))} if x in ids else None)

    line.answer = answer
    try:
        assert spin(line.ex, lambda: line.reports, 90.0), [(o.cluster_id, o.result, o.detail) for o in line.outcomes]
        x = min(c.id for c in line.truths[0].clusters)
        report = line.reports[0]
        xs = [o for o in line.judged() if o.cluster_id == x]
        assert len(xs) == 2 and all(not o.success for o in xs), [(o.result, o.detail) for o in xs]
        assert report.left["attempts_used"] == 1 and report.left_on_belt == 1, report
        detail = next(d for d in report.left_detail if d.startswith(f"cluster {x}:"))
        assert "attempts used up" in detail and "last: FAILED_" in detail, detail
        assert report.sorted == 2 and report.attempts == 4
        assert spin(line.ex, lambda: any(o.result in REFUSED for o in line.outcomes), 5.0)
        refused = [o for o in line.outcomes if o.result in REFUSED]
        assert [(o.cluster_id, o.result) for o in refused] == [(x, PickOutcome.REFUSED_DUPLICATE)], refused
        assert report.refused == 1 and "used up" in refused[0].detail
    finally:
        line.close()


@pytest.mark.slow
def test_a_failed_grasp_is_retried_at_the_targets_alternative_pose(ros_context, spin):
    """Cluster X is offered alone at a pose against its own berries (FAILED_STALK_TOO_SHORT) with two published
    alternatives: one 2 mm away (a repeat by the 5 mm / 10 deg rule, skipped) and the truth's grasp pose. The
    robot retries X at the second one on the same frame (the pile is unchanged after a failure, no new frame
    comes), it succeeds, and the two grasps (tool position at GRASP on /robot/state) lie > 5 mm apart."""
    line = Line(ros_context, **{"cycle.n_clusters": 3})
    grasps: list[tuple[int, tuple[float, float, float]]] = []
    base = line.sim.line.config.geometry.base_height

    def on_state(msg: RobotState) -> None:
        if msg.phase == RobotState.GRASP:
            grasps.append((int(msg.cluster_id), (msg.tool_position.x, msg.tool_position.y,
                                                 msg.tool_position.z + base)))

    line.node.create_subscription(RobotState, "/robot/state", on_state, RELIABLE)
    bad: dict[str, Point] = {}

    def answer(truth: SceneTruth) -> GraspTargetArray:
        x = min(c.id for c in line.truths[0].clusters)
        ids = sorted(c.id for c in truth.clusters)
        if x not in ids:
            return _targets(truth, ids)
        point, yaw = _bad_pose(truth, x, 0.0)
        bad["p"] = point
        out = _targets(truth, [x], {x: (point, yaw)})
        c = next(c for c in truth.clusters if c.id == x)
        near = Point(x=point.x + 0.002, y=point.y, z=point.z)
        out.targets[0].alternative_grasp_points = [near, c.grasp_point]
        out.targets[0].alternative_grasp_yaws = [yaw, c.grasp_yaw]
        out.targets[0].alternative_grasp_scores = [5.0, 4.0]
        return out

    line.answer = answer
    try:
        assert spin(line.ex, lambda: line.reports, 90.0), [(o.cluster_id, o.result, o.detail) for o in line.outcomes]
        x = min(c.id for c in line.truths[0].clusters)
        xs = [(o.result, o.detail) for o in line.judged() if o.cluster_id == x]
        assert [r for r, _ in xs] == [PickOutcome.FAILED_STALK_TOO_SHORT, PickOutcome.SUCCESS], xs
        report = line.reports[0]
        assert report.sorted == 3 and report.attempts == 4 and report.left_on_belt == 0, report
        assert not [o for o in line.outcomes if o.result in REFUSED]
        at_x = [p for cid, p in grasps if cid == x]
        first = np.array(at_x[0])
        second = np.array(at_x[-1])
        truth_x = next(c for c in line.truths[0].clusters if c.id == x).grasp_point
        assert np.linalg.norm(first - [bad["p"].x, bad["p"].y, bad["p"].z]) < 1e-3
        assert np.linalg.norm(second - [truth_x.x, truth_x.y, truth_x.z]) < 1e-3
        assert np.linalg.norm(second - first) > line.sim.line.config.cycle.retry_min_shift
        assert any("retried at an alternative pose" in m.msg for m in line.logs)
    finally:
        line.close()


@pytest.mark.slow
def test_same_grasp_point_under_two_ids_refused_at_warn_and_an_empty_array_warns(ros_context, spin):
    """Issue 12: a second target at the same grasp point under another id is refused (REFUSED_DUPLICATE) and
    logged at WARN; an empty array is not a silent INFO give-up: the line says so at WARN."""
    line = Line(ros_context, **{"cycle.n_clusters": 2})

    def answer(truth: SceneTruth) -> GraspTargetArray:
        if len(line.truths) > 1:
            return GraspTargetArray(header=truth.header, batch_id=truth.batch_id, method="test")   # empty
        out = _targets(truth, [truth.clusters[0].id])
        twin = GraspTarget(cluster_id=99, priority=2, grasp_frame_id="world", grasp_point=out.targets[0].grasp_point,
                           grasp_yaw=out.targets[0].grasp_yaw)
        out.targets.append(twin)
        return out

    line.answer = answer
    try:
        assert spin(line.ex, lambda: line.reports, 60.0)
        assert spin(line.ex, lambda: any(o.cluster_id == 99 for o in line.outcomes), 5.0)
        dup = [o for o in line.outcomes if o.cluster_id == 99]
        assert [o.result for o in dup] == [PickOutcome.REFUSED_DUPLICATE] and "same cluster" in dup[0].detail
        assert [o.success for o in line.judged()] == [True]                     # the grasp point taken once
        assert spin(line.ex, lambda: any("gave no targets" in m.msg for m in line.logs), 5.0)
        warns = [m for m in line.logs if m.level == Log.WARN]
        assert any("99" in m.msg and "REFUSED_DUPLICATE" in m.msg for m in warns), [m.msg for m in line.logs]
        assert all(m.level == Log.WARN for m in line.logs if "gave no targets" in m.msg)
        assert line.reports[0].left_on_belt == 1 and line.reports[0].refused == 1
    finally:
        line.close()


def _fake_evaluator(log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(FAKE_EVALUATOR)], env=os.environ.copy(),
                            stdout=log.open("a"), stderr=subprocess.STDOUT)


@pytest.mark.slow
def test_evaluator_killed_and_restarted_mid_batch_loses_no_cluster_and_picks_none_twice(ros_context, spin,
                                                                                       tmp_path):
    """The evaluator (a separate process answering each frame in truth-id order) is killed with SIGKILL after
    the first pick; the batch waits (frames published again, /diagnostics WARN) instead of being given up;
    a new evaluator process then answers every frame it gets (old latched ones are refused as stale) and the
    batch is sorted completely: every cluster picked exactly once."""
    line = Line(ros_context, **{"cycle.n_clusters": 4, "cycle.target_timeout": 0.5, "cycle.evaluation_retries": 40})
    log = tmp_path / "fake_evaluator.log"
    proc = _fake_evaluator(log)
    try:
        assert spin(line.ex, lambda: any(o.success for o in line.outcomes), 60.0), log.read_text()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        killed_at = time.monotonic()
        # The outage: frames are published again, the line warns, nothing is given up.
        assert spin(line.ex, lambda: any(st.level == DiagnosticStatus.WARN and "no targets for" in st.message
                                         for st in line.line_status), 20.0)
        truths_during = len(line.truths)
        assert not line.reports
        while time.monotonic() - killed_at < 3.0:
            line.ex.spin_once(timeout_sec=0.05)
        assert len(line.truths) > truths_during and not line.reports          # still waiting, frames repeated
        proc = _fake_evaluator(log)
        assert spin(line.ex, lambda: line.reports, 90.0), log.read_text()
        report = line.reports[0]
        ids = sorted(c.id for c in line.truths[0].clusters)
        picked = sorted(o.cluster_id for o in line.judged() if o.success)
        assert picked == ids, [(o.cluster_id, o.result, o.detail) for o in line.outcomes]
        assert (report.on_belt, report.sorted, report.left_on_belt) == (4, 4, 0), report
        assert all(o.result in (PickOutcome.SUCCESS, PickOutcome.REFUSED_STALE) for o in line.outcomes)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        line.close()


@pytest.mark.slow
def test_the_first_frame_waits_for_perception_and_the_evaluator(ros_context, spin):
    """The images of the first frame are best effort and volatile: published before the readers match they are
    lost. The frame waits until both image readers (perception) and a targets publisher (evaluator) are
    matched, so a late-starting pair still gets frame 1's images and the batch needs no repeat."""
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image

    sim = RobotSimNode(context=ros_context, parameter_overrides=_overrides(**{
        "render.enabled": True, "render.width": 64, "render.height": 48, "cycle.n_clusters": 1}))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sim)
    late = rclpy.create_node("late_perception", context=ros_context)
    images = {"left": [], "right": []}
    try:
        spin(ex, lambda: False, 2.0)                   # the batch has arrived and its frame is rendered by now
        assert sim.line.conveyor.state == ConveyorState.STOPPED_AT_EVALUATION
        for side in images:
            late.create_subscription(Image, f"/stereo/{side}/image_raw", images[side].append, qos_profile_sensor_data)
        spin(ex, lambda: False, 1.0)
        assert not images["left"], "published before a targets publisher was matched"
        late.create_publisher(GraspTargetArray, "/fce/grasp_targets", RELIABLE)
        ex.add_node(late)
        assert spin(ex, lambda: images["left"] and images["right"], 15.0)
        assert images["left"][0].header.stamp == images["right"][0].header.stamp
        assert sim.line._frame_index == 1                          # frame 1 itself, not a repeat
    finally:
        ex.shutdown()
        sim.destroy_node()
        late.destroy_node()

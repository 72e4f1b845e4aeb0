"""A full batch through DDS topics: ground truth in, ranked targets out, picks in the given order,
conveyor stop/sort/resume in sequence, outcomes reported, states and images published (time_scale 0)."""

from __future__ import annotations

import math

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import (  # noqa: E402
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from sensor_msgs.msg import Image, JointState  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from grasp_fce_common.node_main import StartupError  # noqa: E402
from grasp_fce_msgs.msg import (  # noqa: E402
    ConveyorState,
    GraspTarget,
    GraspTargetArray,
    PickOutcome,
    RobotState,
    SceneTruth,
)
from grasp_fce_robot_sim.robot_sim_node import RobotSimNode  # noqa: E402

pytestmark = [pytest.mark.ros]

LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _overrides(**extra):
    values = {"cycle.time_scale": 0.0, "cycle.batches": 1, "cycle.family": "robot_pose", "cycle.seed": 3,
              "cycle.n_clusters": 3, "cycle.conveyor_transport_time": 0.2, "cycle.resume_time": 0.1,
              "cycle.target_timeout": 30.0, "render.width": 128, "render.height": 96,
              "markers.rate": 0.0, "motion.control_rate": 50.0}
    values.update(extra)
    return [Parameter(k, value=v) for k, v in values.items()]


class FakeEvaluator:
    """Answers each ground truth with targets in a chosen order (reverse id), like the evaluator would."""

    def __init__(self, ros_context):
        self.node = rclpy.create_node("fake_evaluator", context=ros_context)
        self.truths, self.states, self.outcomes, self.robot, self.joints, self.images = [], [], [], [], [], []
        self.sent_order: list[int] = []
        self.pub = self.node.create_publisher(GraspTargetArray, "/fce/grasp_targets", RELIABLE)
        # a reply sent before this publisher has matched the robot's subscription would be lost (volatile):
        # replies wait here until it has
        self._unsent: list[GraspTargetArray] = []
        self.node.create_timer(0.02, self._flush)
        self.node.create_subscription(SceneTruth, "/sim/ground_truth", self._on_truth, LATCHED)
        self.node.create_subscription(ConveyorState, "/conveyor/state", self.states.append, LATCHED)
        self.node.create_subscription(PickOutcome, "/robot/pick_outcome", self.outcomes.append, RELIABLE)
        self.node.create_subscription(RobotState, "/robot/state", self.robot.append, RELIABLE)
        self.node.create_subscription(JointState, "/robot/joint_states", self.joints.append, RELIABLE)
        self.node.create_subscription(Image, "/stereo/left/image_raw", self.images.append, qos_profile_sensor_data)
        self.markers, self.diags = [], []
        self.node.create_subscription(MarkerArray, "/robot/markers", self.markers.append, RELIABLE)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, RELIABLE)

    def _on_truth(self, msg: SceneTruth) -> None:
        self.truths.append(msg)
        out = GraspTargetArray()
        out.header = msg.header
        out.batch_id = msg.batch_id
        out.method = "test"
        clusters = sorted(msg.clusters, key=lambda c: -c.id)
        for prio, c in enumerate(clusters, start=1):
            t = GraspTarget(cluster_id=c.id, priority=prio, grasp_frame_id="world", grasp_point=c.grasp_point,
                            grasp_yaw=c.grasp_yaw)
            out.targets.append(t)
        self.sent_order = [c.id for c in clusters]
        self._unsent.append(out)
        self._flush()

    def _flush(self) -> None:
        while self._unsent and self.pub.get_subscription_count() > 0:
            self.pub.publish(self._unsent.pop(0))


@pytest.mark.slow
def test_full_batch_through_topics(ros_context, spin):
    """Open loop (one evaluation per batch): the picks follow the one array's order."""
    sim = RobotSimNode(context=ros_context, parameter_overrides=_overrides(**{
        "markers.rate": 50.0, "cycle.reevaluate_after_each_pick": False}))
    ev = FakeEvaluator(ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sim)
    ex.add_node(ev.node)
    try:
        def batch_over():
            return (len(ev.outcomes) >= 3
                    and [s.state for s in ev.states][-1:] == [ConveyorState.MOVING]
                    and any(s.state == ConveyorState.RESUMING for s in ev.states))
        assert spin(ex, batch_over, timeout=60.0), (
            f"states {[s.state for s in ev.states]}, outcomes {[(o.cluster_id, o.result) for o in ev.outcomes]}")
        # Stop, sort, resume, in this order, for batch 1.
        seq = [s.state for s in ev.states]
        assert seq == [ConveyorState.MOVING, ConveyorState.STOPPED_AT_EVALUATION, ConveyorState.SORTING,
                       ConveyorState.RESUMING, ConveyorState.MOVING]
        assert [s.batch_id for s in ev.states[1:]] == [1, 1, 1, 1]
        # Picks in the order the targets gave, each reported once with a judged result.
        assert len(ev.truths) == 1 and ev.truths[0].batch_id == 1
        assert [o.cluster_id for o in ev.outcomes] == ev.sent_order
        assert [o.priority for o in ev.outcomes] == [1, 2, 3]
        assert all(o.result != PickOutcome.FAILED_NOT_FOUND for o in ev.outcomes)
        assert any(o.success for o in ev.outcomes)
        for o in ev.outcomes:
            assert o.success == (o.result == PickOutcome.SUCCESS)
            assert o.cycle_time > 1.0 and o.batch_id == 1
        # The images of the batch carry the ground truth's stamp.
        assert spin(ex, lambda: len(ev.images) >= 1, timeout=5.0)
        assert ev.images[0].header.stamp == ev.truths[0].header.stamp
        assert (ev.images[0].width, ev.images[0].height, ev.images[0].encoding) == (128, 96, "rgb8")
        # Robot state at the control rate through every phase of a pick, joints alongside.
        phases = {r.phase for r in ev.robot}
        assert {RobotState.APPROACH, RobotState.GRASP, RobotState.LIFT, RobotState.TRANSFER} <= phases
        assert {ev.sent_order[0]} <= {r.cluster_id for r in ev.robot}
        assert ev.joints and len(ev.joints[-1].position) == 4
        assert ev.robot[-1].header.frame_id == "robot_base"
        # Markers of the robot pose, and diagnostics with the batch's cycle times and the Eq 37 check.
        assert ev.markers and ev.markers[-1].markers[0].action == ev.markers[-1].markers[0].DELETEALL
        assert len(ev.markers[-1].markers[1].points) == 16            # 4 chains x (arm + forearm)

        def diag_with_batch():
            return any("last_batch" in {kv.key for kv in st.values} for d in ev.diags for st in d.status)
        assert spin(ex, diag_with_batch, timeout=5.0)
        st = next(st for d in ev.diags for st in d.status if "last_batch" in {kv.key for kv in st.values})
        keys = {kv.key: kv.value for kv in st.values}
        assert "eq37" in keys and float(keys["eq37_window_s"]) > 2.0
        assert float(keys["mean_cycle_time_s"]) > 1.0
    finally:
        ex.shutdown()
        sim.destroy_node()
        ev.node.destroy_node()


def test_stale_and_unknown_frame_targets_refused(ros_context, spin):
    # no second looks: this sender answers no frame, and the belt is to resume once the plan is empty
    sim = RobotSimNode(context=ros_context, parameter_overrides=_overrides(**{"render.enabled": False,
                                                                             "cycle.second_looks": 0}))
    node = rclpy.create_node("stale_sender", context=ros_context)
    outcomes, states = [], []
    node.create_subscription(PickOutcome, "/robot/pick_outcome", outcomes.append, RELIABLE)
    node.create_subscription(ConveyorState, "/conveyor/state", states.append, LATCHED)
    pub = node.create_publisher(GraspTargetArray, "/fce/grasp_targets", RELIABLE)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sim)
    ex.add_node(node)
    try:
        assert spin(ex, lambda: any(s.state == ConveyorState.STOPPED_AT_EVALUATION for s in states), 30.0)
        assert spin(ex, lambda: pub.get_subscription_count() > 0, 10.0)
        old = GraspTargetArray(batch_id=7)
        old.targets.append(GraspTarget(cluster_id=1, priority=1, grasp_frame_id="world"))
        pub.publish(old)
        odd = GraspTargetArray(batch_id=1)
        odd.targets.append(GraspTarget(cluster_id=2, priority=1, grasp_frame_id="camera"))
        far = GraspTarget(cluster_id=3, priority=2, grasp_frame_id="world")
        far.grasp_point.x = 5.0  # 5 m from the robot axis: outside the workspace
        odd.targets.append(far)
        odd.targets.append(GraspTarget(cluster_id=3, priority=3, grasp_frame_id="world"))  # same cluster again
        pub.publish(odd)
        assert spin(ex, lambda: len(outcomes) >= 4, 10.0)
        by_id = {o.cluster_id: o for o in outcomes}
        assert by_id[1].result == PickOutcome.REFUSED_STALE and "newer" in by_id[1].detail
        assert by_id[2].result == PickOutcome.REFUSED_UNREACHABLE and "frame" in by_id[2].detail
        threes = sorted((o.result, o.detail) for o in outcomes if o.cluster_id == 3)
        assert [r for r, _ in threes] == sorted([PickOutcome.REFUSED_UNREACHABLE, PickOutcome.REFUSED_DUPLICATE])
        dup = next(d for r, d in threes if r == PickOutcome.REFUSED_DUPLICATE)
        unreachable = next(d for r, d in threes if r == PickOutcome.REFUSED_UNREACHABLE)
        assert "twice" in dup and "workspace" in unreachable, threes
        assert all(o.cycle_time == 0.0 for o in outcomes)
        # The batch got no usable target: the belt resumes once the array is applied (empty plan).
        assert spin(ex, lambda: any(s.state == ConveyorState.RESUMING for s in states), 10.0)
    finally:
        ex.shutdown()
        sim.destroy_node()
        node.destroy_node()


def test_parameters_validated(ros_context):
    sim = RobotSimNode(context=ros_context, parameter_overrides=_overrides(**{"render.enabled": False}))
    try:
        bad = sim.set_parameters([Parameter("path.place_mode", value="catapult")])[0]
        assert not bad.successful and "path.place_mode" in bad.reason
        bad = sim.set_parameters([Parameter("path.s_bc", value=0.0)])[0]
        assert not bad.successful and "path.s_bc" in bad.reason
        ro = sim.set_parameters([Parameter("geometry.arm_length", value=0.5)])[0]
        assert not ro.successful
        ok = sim.set_parameters([Parameter("motion.profile", value="ruckig_blended")])[0]
        assert ok.successful and sim.line.config.motion.profile == "ruckig_blended"
        # queue rules take a changed value at once (the queue keeps its own copy)
        assert sim.line.queue.empty_grasp_radius == 0.015
        assert sim.set_parameters([Parameter("cycle.empty_grasp_radius", value=0.0)])[0].successful
        assert sim.line.queue.empty_grasp_radius == 0.0
        bad = sim.set_parameters([Parameter("cycle.empty_grasp_radius", value=-0.01)])[0]
        assert not bad.successful and "empty_grasp_radius" in bad.reason
        # every retry rule is live, not only the four the node used to copy (queue_settings maps them all)
        assert sim.line.queue.collision_retry_min_shift == 0.010
        assert sim.set_parameters([Parameter("cycle.collision_retry_min_shift", value=0.02),
                                   Parameter("cycle.retry_min_yaw_deg", value=20.0)])[0].successful
        assert sim.line.queue.collision_retry_min_shift == 0.02
        assert abs(sim.line.queue.retry_min_yaw - math.radians(20.0)) < 1e-12
        bad = sim.set_parameters([Parameter("cycle.collision_retry_min_shift", value=-0.01)])[0]
        assert not bad.successful and "collision_retry_min_shift" in bad.reason
        assert sim.line.queue.pinned_retry_area_change == 0.01
        assert sim.set_parameters([Parameter("cycle.pinned_retry_area_change", value=0.0)])[0].successful
        assert sim.line.queue.pinned_retry_area_change == 0.0
    finally:
        sim.destroy_node()


def test_bad_start_up_values_stop_the_node_naming_each(ros_context):
    """One policy for every node: a wrong start-up value (out of range, wrong type, or failing the config
    check) stops the node with every refused parameter named (main() turns it into exit 2, no traceback),
    instead of running with a configuration nobody wrote."""
    with pytest.raises(StartupError) as err:
        RobotSimNode(context=ros_context, parameter_overrides=_overrides(**{
            "render.enabled": False, "motion.a_max": -6.0, "cycle.family": 3, "path.place_mode": "catapult",
            "render.width": -5}))
    text = str(err.value)
    for name in ("cycle.family", "motion.a_max", "path.place_mode", "render.width"):
        assert f"parameter {name}:" in text, text
    assert "cycle.seed" not in text                     # the values that were fine are not named
    # A cross-check failure (each value fine alone) is refused the same way.
    with pytest.raises(StartupError, match="limits"):
        RobotSimNode(context=ros_context, parameter_overrides=_overrides(**{
            "render.enabled": False, "limits.actuator_min_deg": 100.0, "limits.actuator_max_deg": 90.0}))


def test_targets_of_a_frame_before_the_last_pick_are_refused_as_stale(ros_context, spin):
    """With re-evaluation after each pick, an array stamped with the frame before the pick answers a
    world that has changed: refused (REFUSED_STALE, saying so); the fresh answer is used."""
    sim = RobotSimNode(context=ros_context, parameter_overrides=_overrides(**{
        "render.enabled": False, "cycle.reevaluate_after_each_pick": True}))
    node = rclpy.create_node("late_evaluator", context=ros_context)
    outcomes, truths, arrays = [], [], []
    pub = node.create_publisher(GraspTargetArray, "/fce/grasp_targets", RELIABLE)

    def answer(msg: SceneTruth) -> None:
        truths.append(msg)
        out = GraspTargetArray(header=msg.header, batch_id=msg.batch_id, method="test")
        for prio, c in enumerate(sorted(msg.clusters, key=lambda c: -c.id), start=1):
            out.targets.append(GraspTarget(cluster_id=c.id, priority=prio, grasp_frame_id="world",
                                           grasp_point=c.grasp_point, grasp_yaw=c.grasp_yaw))
        if arrays:
            pub.publish(arrays[0])        # the answer to the first frame, arriving late
        arrays.append(out)
        pub.publish(out)

    node.create_subscription(SceneTruth, "/sim/ground_truth", answer, LATCHED)
    node.create_subscription(PickOutcome, "/robot/pick_outcome", outcomes.append, RELIABLE)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sim)
    ex.add_node(node)
    try:
        def stale():
            return [o for o in outcomes if o.result == PickOutcome.REFUSED_STALE]
        assert spin(ex, lambda: arrays and len(stale()) >= len(arrays[0].targets), 60.0), (
            f"truths {len(truths)}, outcomes {[(o.cluster_id, o.result) for o in outcomes]}")
        assert len(truths) >= 2 and truths[1].header.stamp != truths[0].header.stamp
        assert sorted(o.cluster_id for o in stale()) == sorted(t.cluster_id for t in arrays[0].targets)
        assert all("older frame" in o.detail and "changed" in o.detail for o in stale()), stale()
        # The pick that changed the world (it triggered the second frame) ends as a success, and the
        # fresh answer to the second frame is used: the next pick is reported too.
        assert spin(ex, lambda: sum(o.result not in (PickOutcome.REFUSED_STALE,) for o in outcomes) >= 2, 60.0), (
            [(o.cluster_id, o.result, o.detail) for o in outcomes])
        judged = [o for o in outcomes if o.result != PickOutcome.REFUSED_STALE]
        assert judged[0].result == PickOutcome.SUCCESS
        assert judged[1].cluster_id != judged[0].cluster_id
    finally:
        ex.shutdown()
        sim.destroy_node()
        node.destroy_node()


def test_a_late_answer_to_a_repeated_frame_of_the_same_world_is_used(ros_context, spin):
    """No targets within target_timeout: the frame is published again (new stamp, same world). An
    answer to the first publication still describes the world and is accepted, not refused as stale.
    target_timeout 1.0 s (was 0.3 s): on 2026-12-23 this machine's DDS delivery made the answer arrive after
    the third timeout every time, with the code that had passed the day before; 1.0 s keeps the order
    (answered after the repeat went out) with slack for slow delivery."""
    sim = RobotSimNode(context=ros_context, parameter_overrides=_overrides(**{
        "render.enabled": False, "cycle.target_timeout": 1.0, "cycle.evaluation_retries": 2}))
    node = rclpy.create_node("slow_evaluator", context=ros_context)
    outcomes, truths = [], []
    pub = node.create_publisher(GraspTargetArray, "/fce/grasp_targets", RELIABLE)

    def answer_late(msg: SceneTruth) -> None:
        truths.append(msg)
        if len(truths) != 2:
            return
        first = truths[0]                 # answer the FIRST frame, after the repeat went out
        out = GraspTargetArray(header=first.header, batch_id=first.batch_id, method="test")
        for prio, c in enumerate(sorted(first.clusters, key=lambda c: c.id), start=1):
            out.targets.append(GraspTarget(cluster_id=c.id, priority=prio, grasp_frame_id="world",
                                           grasp_point=c.grasp_point, grasp_yaw=c.grasp_yaw))
        pub.publish(out)

    node.create_subscription(SceneTruth, "/sim/ground_truth", answer_late, LATCHED)
    node.create_subscription(PickOutcome, "/robot/pick_outcome", outcomes.append, RELIABLE)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(sim)
    ex.add_node(node)
    try:
        assert spin(ex, lambda: len(outcomes) >= 1, 60.0), f"truths {len(truths)}"
        assert len(truths) >= 2 and truths[1].header.stamp != truths[0].header.stamp
        assert outcomes[0].result != PickOutcome.REFUSED_STALE, outcomes[0].detail
        assert outcomes[0].cycle_time > 1.0  # a real pick ran
    finally:
        ex.shutdown()
        sim.destroy_node()
        node.destroy_node()

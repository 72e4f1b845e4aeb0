"""Two sorting lines on one graph: every node's topics are relative, so a namespace keeps the lines
apart, and a parameter file written `/**/evaluator_node:` applies under any namespace."""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from test_evaluator_topics import table1_message  # noqa: E402

from grasp_fce_evaluator.evaluator_node import EvaluatorNode  # noqa: E402
from grasp_fce_msgs.msg import ClusterFactorArray, GraspTargetArray  # noqa: E402

pytestmark = pytest.mark.ros
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def test_two_evaluators_in_two_namespaces_answer_only_their_own_line(ros_context, spin, tmp_path):
    params = tmp_path / "line2.yaml"
    params.write_text("/**/evaluator_node:\n  ros__parameters:\n    method: existing_fce\n")
    line1 = EvaluatorNode(context=ros_context, namespace="/line1")
    line2 = EvaluatorNode(context=ros_context, namespace="/line2",
                          cli_args=["--ros-args", "--params-file", str(params)])
    probe = rclpy.create_node("namespace_probe", context=ros_context)
    got: dict[str, list[GraspTargetArray]] = {"line1": [], "line2": []}
    for line in got:
        probe.create_subscription(GraspTargetArray, f"/{line}/fce/grasp_targets", got[line].append, QOS)
    pub1 = probe.create_publisher(ClusterFactorArray, "/line1/fce/cluster_factors", QOS)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (line1, line2, probe):
        executor.add_node(node)
    try:
        assert line1.get_parameter("method").value == "improved_fce"
        assert line2.get_parameter("method").value == "existing_fce"   # the /**/ section followed it
        assert line1.targets_pub.topic_name == "/line1/fce/grasp_targets"
        msg = table1_message(batch_id=11)
        for _ in range(20):
            pub1.publish(msg)
            if spin(executor, lambda: bool(got["line1"]), timeout=1.0):
                break
        assert got["line1"] and got["line1"][0].batch_id == 11 and got["line1"][0].method == "improved_fce"
        spin(executor, lambda: bool(got["line2"]), timeout=1.5)
        assert got["line2"] == [], "line 2's evaluator answered a frame of line 1"
    finally:
        executor.shutdown()
        for node in (probe, line2, line1):
            node.destroy_node()

"""One stereo pair through perception_node and evaluator_node over real DDS topics (the shipped parameter
files), for the tests that follow a field along the chain: returns the ClusterFactorArray and the
GraspTargetArray that came back."""

from __future__ import annotations

import time
from pathlib import Path

import rclpy
from message_factory import stereo_messages

CONFIG = Path(__file__).resolve().parents[1] / "config"


def perception_evaluator_chain(ros_context, spin, left, right, cam, stamp_sec: int, probe: str,
                               timeout: float = 90.0):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, QoSReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, Image

    from grasp_fce_evaluator.evaluator_node import EvaluatorNode
    from grasp_fce_msgs.msg import ClusterFactorArray, GraspTargetArray
    from grasp_fce_perception.perception_node import PerceptionNode

    files = ["--ros-args"] + [a for f in ("gripper.yaml", "camera.yaml", "perception.yaml")
                              for a in ("--params-file", str(CONFIG / f))]
    perception = PerceptionNode(context=ros_context, cli_args=files)
    evaluator = EvaluatorNode(context=ros_context, cli_args=["--ros-args", "--params-file",
                                                             str(CONFIG / "evaluator.yaml")])
    io = rclpy.create_node(probe, context=ros_context)
    pubs = [io.create_publisher(t, n, qos_profile_sensor_data) for t, n in (
        (Image, "/stereo/left/image_raw"), (CameraInfo, "/stereo/left/camera_info"),
        (Image, "/stereo/right/image_raw"), (CameraInfo, "/stereo/right/camera_info"))]
    reliable = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE)
    factors: list = []
    targets: list = []
    io.create_subscription(ClusterFactorArray, "/fce/cluster_factors", factors.append, reliable)
    io.create_subscription(GraspTargetArray, "/fce/grasp_targets", targets.append, reliable)
    ex = SingleThreadedExecutor(context=ros_context)
    for n in (perception, evaluator, io):
        ex.add_node(n)
    msgs = stereo_messages(left, right, cam, stamp_sec)

    last_sent = [float("-inf")]

    def sent() -> bool:
        # the set again once a second until factors come back (the first may precede discovery): not
        # at every spin, where publishing two full-size images each time starved perception's worker
        # thread (19.5 s for one frame that takes 0.7 s alone; a CI run timed out at 90 s)
        if not factors and time.monotonic() - last_sent[0] >= 1.0:
            last_sent[0] = time.monotonic()
            for pub, m in zip(pubs, msgs, strict=True):
                pub.publish(m)
        return bool(targets)

    try:
        assert spin(ex, sent, timeout=timeout), f"factors {len(factors)}, targets {len(targets)}"
        return factors[-1], targets[-1]
    finally:
        ex.shutdown()
        for n in (perception, evaluator, io):
            n.destroy_node()

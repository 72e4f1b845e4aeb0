"""Every grasp_fce_msgs message survives a trip through real Fast DDS intact.

Publisher and subscriber are two rclpy nodes in one process (issue 2). The list
of messages comes from the installed interface package, so a new message is
covered without touching this test.
"""

from __future__ import annotations

import random
import zlib
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from ament_index_python.packages import get_package_share_directory  # noqa: E402
from message_factory import filled_message, message_class  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy  # noqa: E402

pytestmark = pytest.mark.ros


def _message_names() -> list[str]:
    share = Path(get_package_share_directory("grasp_fce_msgs"))
    return sorted(p.stem for p in (share / "msg").glob("*.msg"))


def test_all_messages_are_listed():
    names = _message_names()
    for expected in ("ClusterFactorArray", "GraspTargetArray", "ConveyorState", "RobotState",
                     "PickOutcome", "SceneTruth"):
        assert expected in names


@pytest.mark.parametrize("name", _message_names())
def test_message_round_trip_over_dds(ros_context, spin, name):
    cls = message_class(f"grasp_fce_msgs/{name}")
    sent = filled_message(cls, random.Random(zlib.crc32(name.encode())))  # stable across runs
    assert sent != cls(), "the factory must change every field"
    for field in cls.get_fields_and_field_types():  # each field on its own, so a lost one shows
        probe = cls()
        setattr(probe, field, getattr(sent, field))
        assert probe != cls(), f"{name}.{field} left at its default by the factory"

    qos = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    pub_node = rclpy.create_node("roundtrip_pub", context=ros_context)
    sub_node = rclpy.create_node("roundtrip_sub", context=ros_context)
    received: list[object] = []
    topic = f"/test/roundtrip/{name.lower()}"
    pub = pub_node.create_publisher(cls, topic, qos)
    sub_node.create_subscription(cls, topic, received.append, qos)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(pub_node)
    executor.add_node(sub_node)
    try:
        pub.publish(sent)
        assert spin(executor, lambda: bool(received), timeout=10.0), f"{name} never arrived"
        assert received[0] == sent
    finally:
        executor.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()


def test_service_types_import():
    from grasp_fce_msgs.srv import EvaluateFactors

    request = filled_message(EvaluateFactors.Request)
    assert request.factors.clusters, "request carries a filled ClusterFactorArray"
    assert hasattr(EvaluateFactors.Response(), "targets")

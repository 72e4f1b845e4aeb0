"""REP-2003: the simulated camera offers its images reliable, so a reliable reader (RViz's default)
gets them as a best-effort one does; perception keeps reading with sensor-data QoS; bags offer the
same reliable profile for the image topics."""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402

from grasp_fce_robot_sim.bags.bag_io import open_bag  # noqa: E402
from grasp_fce_robot_sim.record_scenes import main as record_main  # noqa: E402
from grasp_fce_robot_sim.robot_sim_node import RobotSimNode  # noqa: E402

pytestmark = [pytest.mark.ros]


def test_a_reliable_reader_gets_the_simulated_images(ros_context, spin):
    overrides = {"cycle.time_scale": 0.0, "cycle.batches": 1, "cycle.family": "robot_pose", "cycle.seed": 3,
                 "cycle.n_clusters": 2, "render.width": 128, "render.height": 96, "markers.rate": 0.0}
    sim = RobotSimNode(context=ros_context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    reader = rclpy.create_node("reliable_image_reader", context=ros_context)
    got: dict[str, list] = {"reliable": [], "best_effort": [], "info": []}
    reliable = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    reader.create_subscription(Image, "/stereo/left/image_raw", got["reliable"].append, reliable)
    reader.create_subscription(Image, "/stereo/right/image_raw", got["best_effort"].append, qos_profile_sensor_data)
    reader.create_subscription(CameraInfo, "/stereo/left/camera_info", got["info"].append, reliable)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    executor.add_node(reader)
    try:
        assert spin(executor, lambda: got["reliable"] and got["best_effort"] and got["info"], timeout=60.0), \
            {k: len(v) for k, v in got.items()}
        assert (got["reliable"][0].width, got["reliable"][0].height) == (128, 96)
        pubs = sim.get_publishers_info_by_topic("/stereo/left/image_raw")
        assert pubs and all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
    finally:
        executor.shutdown()
        reader.destroy_node()
        sim.destroy_node()


def test_recorded_image_topics_offer_reliable(tmp_path):
    out = tmp_path / "bag"
    assert record_main(["--output", str(out), "--batches", "1", "--family", "robot_pose",
                        "--resolution", "160x120"]) == 0
    with open_bag(out) as bag:
        offered = {name: topic.qos for name, topic in bag.topics.items()}
    for topic in ("/stereo/left/image_raw", "/stereo/right/image_raw", "/stereo/left/camera_info"):
        assert offered[topic] and all(q.reliability == "reliable" for q in offered[topic]), (topic, offered[topic])

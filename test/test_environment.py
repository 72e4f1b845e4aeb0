"""The environment set-up is idempotent and the shipped configuration is well-formed."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_second_setup_run_rebuilds_nothing():
    """Issue 2: a second run of the set-up installs and builds nothing."""
    result = subprocess.run(
        ["bash", "-c", f". {ROOT}/scripts/setup_env.sh && python -c 'import rclpy, grasp_fce_msgs.msg'"],
        capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stderr
    # The test run itself already went through setup_env, so everything is there.
    assert "installing requirements" not in result.stderr
    assert "colcon build" not in result.stderr


def test_wheel_cmake_paths_fixed():
    venv_share = ROOT / ".venv" / "share"
    offenders = [p for p in venv_share.rglob("*.cmake") if "/opt/python/cp311-cp311" in p.read_text(errors="ignore")]
    assert not offenders, f"build-machine paths left in {offenders[:3]}"


@pytest.mark.parametrize("path", sorted((ROOT / "config").glob("*.yaml")), ids=lambda p: p.name)
def test_config_files_are_ros_parameter_files(path):
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict) and data, f"{path.name}: empty or not a mapping"
    for node_name, section in data.items():
        assert node_name.startswith("/"), f"{path.name}: top-level key {node_name!r} is not a node name"
        assert isinstance(section, dict) and set(section) == {"ros__parameters"}, (
            f"{path.name}: {node_name} must hold exactly 'ros__parameters'")


def test_every_python_package_is_standard_ament_python():
    for pkg in ("grasp_fce_perception", "grasp_fce_evaluator", "grasp_fce_robot_sim"):
        base = ROOT / "src" / pkg
        assert (base / "resource" / pkg).is_file()
        assert (base / pkg / "__init__.py").is_file()
        cfg = (base / "setup.cfg").read_text()
        assert f"$base/lib/{pkg}" in cfg
        xml = (base / "package.xml").read_text()
        assert 'format="3"' in xml and "<build_type>ament_python</build_type>" in xml


@pytest.mark.ros
def test_runs_on_other_domain_ids_do_not_hear_each_other(ros_context, spin):
    """Issue 2: the conftest gives each run its own ROS_DOMAIN_ID and keeps discovery on localhost.
    A listener on this run's domain hears a talker on the same domain (control) but not one on another."""
    import os

    rclpy = pytest.importorskip("rclpy")
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
    from std_msgs.msg import String

    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    own = int(os.environ["ROS_DOMAIN_ID"])
    assert ros_context.get_domain_id() == own
    other_id = own % 100 + 1  # another valid id, different from ours
    other = rclpy.context.Context()
    rclpy.init(context=other, domain_id=other_id)
    qos = QoSProfile(depth=5, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    listener = rclpy.create_node("isolation_listener", context=ros_context)
    same_talker = rclpy.create_node("isolation_talker_same", context=ros_context)
    other_talker = rclpy.create_node("isolation_talker_other", context=other)
    heard: list[str] = []
    listener.create_subscription(String, "/test/isolation", lambda m: heard.append(m.data), qos)
    same_pub = same_talker.create_publisher(String, "/test/isolation", qos)
    other_pub = other_talker.create_publisher(String, "/test/isolation", qos)
    executor = SingleThreadedExecutor(context=ros_context)
    other_executor = SingleThreadedExecutor(context=other)
    executor.add_node(listener)
    executor.add_node(same_talker)
    other_executor.add_node(other_talker)
    try:
        other_pub.publish(String(data="other domain"))  # transient local: a late joiner would still get it
        same_pub.publish(String(data="same domain"))
        assert spin(executor, lambda: "same domain" in heard, timeout=10.0), "control message never arrived"
        for _ in range(20):  # give the other domain every chance to leak in
            other_executor.spin_once(timeout_sec=0.05)
            executor.spin_once(timeout_sec=0.05)
        assert heard == ["same domain"]
        assert "isolation_talker_other" not in {n for n, _ in listener.get_node_names_and_namespaces()}
    finally:
        executor.shutdown()
        other_executor.shutdown()
        listener.destroy_node()
        same_talker.destroy_node()
        other_talker.destroy_node()
        rclpy.try_shutdown(context=other)

"""Two machines: the cameras' computer (perception + evaluator) and the robot's (robot_sim_node) in two
network namespaces joined by a veth pair, discovery beyond localhost through static peers; a batch is
sorted across them (docs/environment.md, "Two hosts")."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
INSTALL = ROOT / "install"

OBSERVER = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from grasp_fce_msgs.msg import PickOutcome
    rclpy.init()
    node = rclpy.create_node("two_hosts_observer")
    seen = []
    node.create_subscription(PickOutcome, "/robot/pick_outcome", seen.append,
                             QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < deadline and not any(o.success for o in seen):
        rclpy.spin_once(node, timeout_sec=0.2)
    ok = sum(1 for o in seen if o.success)
    print(f"OUTCOMES {len(seen)} SUCCESS {ok}", flush=True)
    sys.exit(0 if ok else 1)
""")


def _run(*args: str) -> None:
    subprocess.run(args, check=True, capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("needs root and iproute2 to make network namespaces (ip netns)")
    tag = uuid.uuid4().hex[:6]
    cams, robot = f"gf_cam_{tag}", f"gf_rob_{tag}"
    try:
        _run("ip", "netns", "add", cams)
        _run("ip", "netns", "add", robot)
        _run("ip", "link", "add", f"vc{tag}", "type", "veth", "peer", "name", f"vr{tag}")
        _run("ip", "link", "set", f"vc{tag}", "netns", cams)
        _run("ip", "link", "set", f"vr{tag}", "netns", robot)
        for ns, dev, addr in ((cams, f"vc{tag}", "10.77.0.1/24"), (robot, f"vr{tag}", "10.77.0.2/24")):
            _run("ip", "-n", ns, "addr", "add", addr, "dev", dev)
            _run("ip", "-n", ns, "link", "set", dev, "up")
            _run("ip", "-n", ns, "link", "set", "lo", "up")
    except subprocess.CalledProcessError as error:
        subprocess.run(["ip", "netns", "del", cams], capture_output=True)
        subprocess.run(["ip", "netns", "del", robot], capture_output=True)
        pytest.skip(f"cannot make network namespaces here: {error.stderr.strip()}")
    try:
        yield cams, robot
    finally:
        subprocess.run(["ip", "netns", "del", cams], capture_output=True)
        subprocess.run(["ip", "netns", "del", robot], capture_output=True)


def _env(peer: str) -> dict[str, str]:
    env = os.environ.copy()
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    env["ROS_STATIC_PEERS"] = peer
    return env


def _exe(package: str, name: str) -> str:
    return str(INSTALL / package / "lib" / package / name)


def test_a_batch_is_sorted_across_two_hosts(two_hosts):
    cams, robot = two_hosts
    cam_env, robot_env = _env("10.77.0.2"), _env("10.77.0.1")
    procs = []
    try:
        procs.append(subprocess.Popen(
            ["ip", "netns", "exec", cams, _exe("grasp_fce_evaluator", "evaluator_node"), "--ros-args",
             "--params-file", str(CONFIG / "evaluator.yaml")],
            env=cam_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
        procs.append(subprocess.Popen(
            ["ip", "netns", "exec", cams, _exe("grasp_fce_perception", "perception_node"), "--ros-args",
             "--params-file", str(CONFIG / "gripper.yaml"), "--params-file", str(CONFIG / "camera.yaml"),
             "--params-file", str(CONFIG / "perception.yaml")],
            env=cam_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
        procs.append(subprocess.Popen(
            ["ip", "netns", "exec", robot, _exe("grasp_fce_robot_sim", "robot_sim_node"), "--ros-args",
             "--params-file", str(CONFIG / "gripper.yaml"), "--params-file", str(CONFIG / "camera.yaml"),
             "--params-file", str(CONFIG / "world.yaml"), "--params-file", str(CONFIG / "robot.yaml"),
             "-p", "cycle.batches:=1", "-p", "cycle.family:=robot_pose", "-p", "cycle.seed:=2",
             "-p", "cycle.time_scale:=0.0", "-p", "markers.rate:=0.0"],
            env=robot_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT))
        start = time.monotonic()
        observer = subprocess.run(["ip", "netns", "exec", robot, sys.executable, "-c", OBSERVER, "150"],
                                  env=robot_env, capture_output=True, text=True, timeout=200)
        logs = ""
        if observer.returncode != 0:
            for p in procs:
                p.terminate()
            logs = "\n".join(p.communicate(timeout=20)[0].decode()[-2000:] for p in procs)
        assert observer.returncode == 0, f"no cluster sorted across the hosts:\n{observer.stdout}\n{logs}"
        assert "SUCCESS" in observer.stdout
        print(f"sorted across two hosts after {time.monotonic() - start:.1f} s: {observer.stdout.strip()}")
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()

"""Repository-wide pytest set-up.

DDS isolation: every test run picks its own ROS domain id and keeps discovery
on localhost, so two runs on one machine (or a developer's nodes) never hear
each other. The id is set before any test imports rclpy.
"""

from __future__ import annotations

import os
import random
import time
from collections.abc import Callable, Iterator

import pytest


def _pick_domain_id() -> int:
    # 1..100: valid for Fast DDS on every platform; pid mixes concurrent runs apart.
    rnd = random.Random(os.getpid() ^ time.time_ns())
    return rnd.randint(1, 100)


if "GRASP_FCE_TEST_DOMAIN_ID" not in os.environ:
    os.environ["GRASP_FCE_TEST_DOMAIN_ID"] = str(_pick_domain_id())
os.environ["ROS_DOMAIN_ID"] = os.environ["GRASP_FCE_TEST_DOMAIN_ID"]
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")


def pytest_report_header(config: pytest.Config) -> str:
    return (
        f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}"
    )


@pytest.fixture
def ros_context() -> Iterator[object]:
    """A fresh rclpy Context for one test, shut down afterwards (rclpy's own test style)."""
    rclpy = pytest.importorskip("rclpy")
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def spin_until(executor: object, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
    """Spin `executor` until `predicate()` is true or `timeout` seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=0.05)
    return predicate()


@pytest.fixture
def spin() -> Callable[..., bool]:
    return spin_until

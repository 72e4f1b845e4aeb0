"""run_node: a stop while a callback is at work is a normal stop; a bad start-up value exits 2."""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.msg import Log  # noqa: E402

from grasp_fce_common.node_main import STARTUP_EXIT_CODE, StartupError, run_node  # noqa: E402

pytestmark = [pytest.mark.ros]


def _publishing_after_shutdown():
    """A node whose timer shuts the context down and then publishes, as a callback does under SIGINT."""
    node = rclpy.create_node("stops_mid_callback")
    pub = node.create_publisher(Log, "run_node_test", 1)

    def tick() -> None:
        rclpy.shutdown()
        pub.publish(Log(msg="after shutdown"))       # raises RCLError: the context is invalid

    node.create_timer(0.01, tick)
    return node


def test_an_rcl_error_after_shutdown_is_a_normal_stop():
    run_node("stops_mid_callback", _publishing_after_shutdown, args=[])   # returns, no exception
    assert not rclpy.ok()


def test_an_rcl_error_while_the_context_is_valid_propagates():
    def broken():
        node = rclpy.create_node("fails_mid_callback")

        def tick() -> None:
            raise RuntimeError("a real failure in a callback")

        node.create_timer(0.01, tick)
        return node

    with pytest.raises(RuntimeError, match="a real failure"):
        run_node("fails_mid_callback", broken, args=[])


def test_a_startup_error_exits_2_naming_the_node(capsys):
    def refuse():
        raise StartupError("cycle.max_attempts must be >= 1, got 0")

    with pytest.raises(SystemExit) as exit_info:
        run_node("refusing_node", refuse, args=[])
    assert exit_info.value.code == STARTUP_EXIT_CODE
    assert "refusing_node: refusing to start: cycle.max_attempts" in capsys.readouterr().err

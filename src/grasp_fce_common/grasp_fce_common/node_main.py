"""The nodes' `main()`: the Jazzy pattern plus one policy for a bad start-up value.

Every node refuses to start on a parameter that is wrong at start-up (a file
that is not YAML, a value out of range, an unknown name in its own section):
one line naming the problem on stderr, exit status 2. A node that kept its
default instead would run with a configuration nobody wrote.

Ctrl-C (SIGINT) is a normal stop, exit status 0. rclpy's signal handler shuts the
context down at once, so a timer callback that is still running then fails to
publish ("publisher's context is invalid"), or the executor fails to build its next
wait set; both raise RCLError out of spin. Seen at the end of scripts/main.sh runs
as tracebacks in the robot's and perception's logs. An RCLError after the context
was shut down is therefore the stop itself; one while the context is valid is a
real failure and propagates.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

STARTUP_EXIT_CODE = 2


class StartupError(Exception):
    """Raised by a node's constructor for a configuration it must not start with."""


def run_node(name: str, factory: Callable[[], Any], args: list[str] | None = None,
             refusals: tuple[type[BaseException], ...] = ()) -> None:
    """rclpy.init, spin the node `factory()` builds, shut down; exit 2 on a bad start-up value."""
    import rclpy
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException, ParameterException
    from rclpy.executors import ExternalShutdownException

    try:
        rclpy.init(args=args)
    except RuntimeError as error:  # rclpy's RCLError, e.g. a --params-file that is not valid YAML
        print(f"{name}: cannot start: {error}", file=sys.stderr)
        raise SystemExit(STARTUP_EXIT_CODE) from None
    node = None
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:  # rclpy's RCLError: after shutdown (SIGINT mid-callback) a stop, else a real failure
        if rclpy.ok():
            raise
    except (StartupError, InvalidParameterValueException, InvalidParameterTypeException, ParameterException,
            *refusals) as error:
        print(f"{name}: refusing to start: {error}", file=sys.stderr)
        raise SystemExit(STARTUP_EXIT_CODE) from None
    finally:
        if node is not None:
            node.destroy_node()
        try:
            rclpy.try_shutdown()
        except RuntimeError:  # rclpy's RCLError: SIGINT's handler shut the context down between
            if rclpy.ok():    # try_shutdown's check and its call (seen once in CI: the node exited 1)
                raise

"""The sorting line as a list of nodes: one description for scripts/run_pipeline.py and the launch file.

Both start the same three nodes with the same parameter files and overrides, so the runner and
`ros2 launch grasp_fce_robot_sim sorting_line.launch.py` cannot drift apart. Pure (no rclpy,
no launch): the launch file turns each NodeDescription into a launch_ros Node, the runner into
a command line.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

METHODS = ("improved_fce", "existing_fce")


@dataclass(frozen=True)
class NodeDescription:
    """One node of the line: what to start, with which parameter files and run-time overrides."""

    package: str
    executable: str
    param_files: tuple[str, ...]                 # names in config/, applied in this order
    overrides: Mapping[str, Any] = field(default_factory=dict)   # nested ros__parameters, applied last

    @property
    def name(self) -> str:
        return self.executable


def cycle_overrides(batches: int, family: str, seed: int, n_clusters: int = 0, time_scale: float = 1.0,
                    closed_loop: bool = True) -> dict[str, Any]:
    """robot_sim_node's cycle.* choices of one run (runner and launch file alike)."""
    return {"batches": int(batches), "family": str(family), "seed": int(seed), "n_clusters": int(n_clusters),
            "time_scale": float(time_scale), "reevaluate_after_each_pick": bool(closed_loop)}


def line_nodes(method: str = "improved_fce", cycle: Mapping[str, Any] | None = None,
               evaluator_config: str = "evaluator.yaml") -> list[NodeDescription]:
    """evaluator_node (ranking with `method`), perception_node, robot_sim_node (cycle overrides).

    evaluator_config: the evaluator's parameter file, a name in config/ (evaluator.yaml with the
    article-structure hand-set judgements, evaluator_calibrated.yaml) or a path of the user's.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    return [
        NodeDescription("grasp_fce_evaluator", "evaluator_node", (evaluator_config,), {"method": method}),
        NodeDescription("grasp_fce_perception", "perception_node", ("gripper.yaml", "camera.yaml", "perception.yaml")),
        NodeDescription("grasp_fce_robot_sim", "robot_sim_node",
                        ("gripper.yaml", "camera.yaml", "world.yaml", "robot.yaml"),
                        {"cycle": dict(cycle)} if cycle else {}),
    ]


def override_document(node: NodeDescription) -> dict[str, Any]:
    """The node's overrides as a parameter file keyed `/**/<name>`, so it applies under any namespace.

    (A `-p name:=value` binds to /** and loses to the node's own section of a parameter file, ROS's
    precedence, so the overrides go into a file given after the shipped ones.)
    """
    return {f"/**/{node.name}": {"ros__parameters": dict(node.overrides)}}


def command(node: NodeDescription, install: Path, config: Path, override_file: Path | None,
            namespace: str = "") -> list[str]:
    """The command line that starts `node` from its installed entry point (what `ros2 run` starts)."""
    cmd = [str(install / node.package / "lib" / node.package / node.executable), "--ros-args"]
    if namespace:
        cmd += ["-r", f"__ns:={namespace}"]
    for name in node.param_files:
        cmd += ["--params-file", str(config / name)]   # an absolute name stays as it is
    if override_file is not None:
        cmd += ["--params-file", str(override_file)]
    return cmd

"""ros2 launch grasp_fce_robot_sim sorting_line.launch.py [namespace:=/line2] [method:=existing_fce] ...

Starts the simulated sorting line: evaluator_node, perception_node and robot_sim_node with the
shipped parameter files and the run's overrides, from the same description scripts/run_pipeline.py
uses (grasp_fce_robot_sim.line_description), so the two cannot drift apart.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from grasp_fce_common.parameter_file import find_config
from grasp_fce_robot_sim.line_description import cycle_overrides, line_nodes, override_document

ARGUMENTS = {
    "namespace": ("", "namespace of the whole line, e.g. /line2 (topics are relative)"),
    "method": ("improved_fce", "evaluator method: improved_fce or existing_fce"),
    "evaluator_config": ("evaluator.yaml", "evaluator parameter file: evaluator.yaml (hand-set judgements), "
                         "evaluator_calibrated.yaml, or a path"),
    "family": ("mixed", "scene family of the simulated world (docs/world.md)"),
    "seed": ("1", "world seed"),
    "batches": ("3", "conveyor batches, 0 = forever"),
    "clusters": ("0", "clusters per batch, 0 = the family's own number"),
    "time_scale": ("1.0", "robot motion: 1 = real time, 0 = as fast as possible"),
    "closed_loop": ("true", "re-image and re-rank after every pick (false: one evaluation per batch)"),
}


def nodes_for(values: dict[str, str]) -> list[dict]:
    """launch_ros Node arguments for resolved launch arguments (tested without launch installed)."""
    cycle = cycle_overrides(values["batches"], values["family"], values["seed"], values["clusters"],
                            float(values["time_scale"]), values["closed_loop"].strip().lower() in ("true", "1", "yes"))
    out = []
    for node in line_nodes(values["method"], cycle, values["evaluator_config"]):
        params: list[str] = []
        for name in node.param_files:
            path = Path(name) if Path(name).is_absolute() else find_config(name)
            if path is None:
                raise RuntimeError(f"sorting_line.launch.py: no installed config/{name}")
            params.append(str(path))
        if node.overrides:
            with tempfile.NamedTemporaryFile("w", prefix=f"{node.name}_", suffix=".yaml", delete=False) as handle:
                yaml.safe_dump(override_document(node), handle)
            params.append(str(Path(handle.name)))
        out.append({"package": node.package, "executable": node.executable, "name": node.name,
                    "namespace": values["namespace"], "parameters": params, "output": "screen"})
    return out


def _setup(context: object) -> list:
    values = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    return [Node(**kwargs) for kwargs in nodes_for(values)]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in ARGUMENTS.items()]
        + [OpaqueFunction(function=_setup)]
    )

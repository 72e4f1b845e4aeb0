"""Reading ROS parameter files (`/node_name: ros__parameters: {...}`) without rclpy.

The camera, gripper and world configurations are shared by several nodes and
by offline tools, which read them from the same files the nodes are started
with; one implementation keeps their lookup rules identical.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """{'a': {'b': 1}} -> {'a.b': 1}: nested keys as ROS parameter names."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def find_parameter_block(data: object, name: str, node_keys: Iterable[str] | None = None) -> Any | None:
    """The `name` block of a parsed parameter file, or None.

    A bare file (`name:` at the top) is accepted as it is; otherwise the first
    node section (of `node_keys`, default all of them, in file order) whose
    `ros__parameters` holds `name` gives it.
    """
    if not isinstance(data, dict):
        return None
    if name in data:
        return data[name]
    for key in data if node_keys is None else node_keys:
        section = data.get(key)
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            block = section["ros__parameters"].get(name)
            if block is not None:
                return block
    return None


def find_config(name: str, package: str) -> Path | None:
    """config/<name> of this checkout ($GRASP_FCE_ROOT, or above the module), else of `package`'s share."""
    candidates = []
    if os.environ.get("GRASP_FCE_ROOT"):
        candidates.append(Path(os.environ["GRASP_FCE_ROOT"]) / "config" / name)
    candidates += [parent / "config" / name for parent in Path(__file__).resolve().parents]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory(package)) / "config" / name)
    except Exception:  # not installed (plain source tree) or no ament index
        pass
    return next((c for c in candidates if c.is_file()), None)

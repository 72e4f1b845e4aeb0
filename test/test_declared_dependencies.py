"""Every package declares, in package.xml, each package its code imports (rosdep can install them).

Runtime modules need an exec_depend; test modules a test_depend (or exec_depend). Imports
inside a try/except ImportError or through pytest.importorskip are optional and need none.
"""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("grasp_fce_common", "grasp_fce_evaluator", "grasp_fce_perception", "grasp_fce_robot_sim")

# import name -> rosdep key, for what is not a ROS package of the same name (docs/environment.md)
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "cv2": "python3-opencv",
    "rosbags": "python3-rosbags-pip",
    "mcap": "python3-mcap-pip",
    "ruckig": "python3-ruckig-pip",
    "ahpy": "python3-ahpy-pip",
    "hypothesis": "python3-hypothesis",
    "pytest": "python3-pytest",
    "zstandard": "python3-zstandard",
    "lz4": "python3-lz4",
}
ROS_PACKAGES = {
    "rclpy", "rcl_interfaces", "ament_index_python", "builtin_interfaces", "rosgraph_msgs", "std_msgs",
    "std_srvs", "sensor_msgs", "geometry_msgs", "visualization_msgs", "diagnostic_msgs", "launch",
    "launch_ros", "grasp_fce_msgs", *PACKAGES,
}


def _optional_lines(tree: ast.AST) -> set[int]:
    """Lines of imports guarded by `except ImportError` (optional by design)."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Try) and any(
            (isinstance(h.type, ast.Name) and h.type.id in ("ImportError", "ModuleNotFoundError"))
            or (isinstance(h.type, ast.Tuple) and any(getattr(e, "id", "") in ("ImportError", "ModuleNotFoundError")
                                                     for e in h.type.elts))
            for h in node.handlers
        ):
            for inner in node.body:
                for sub in ast.walk(inner):
                    if isinstance(sub, ast.Import | ast.ImportFrom):
                        lines.add(sub.lineno)
    return lines


def _skipped_when_missing(tree: ast.AST) -> set[str]:
    """Top-level packages a test asks for with pytest.importorskip("pkg..."): optional for that file."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "importorskip" and node.args \
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            names.add(node.args[0].value.split(".")[0])
    return names


def imported_top_levels(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    optional = _optional_lines(tree)
    names: set[str] = set()
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in optional:
            continue
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names - _skipped_when_missing(tree)


def required_keys(files: list[Path], local: set[str]) -> dict[str, set[str]]:
    """rosdep key -> the files that need it."""
    need: dict[str, set[str]] = {}
    for f in files:
        for name in imported_top_levels(f):
            if name in sys.stdlib_module_names or name in local or name == "__future__":
                continue
            key = name if name in ROS_PACKAGES else ROSDEP_KEYS.get(name.lower())
            assert key is not None, f"{f}: imports {name!r}, which has no rosdep key in this test's table"
            need.setdefault(key, set()).add(str(f.relative_to(ROOT)) if f.is_relative_to(ROOT) else str(f))
    return need


def declared(package: str) -> tuple[set[str], set[str]]:
    root = ET.parse(ROOT / "src" / package / "package.xml").getroot()
    runtime = {e.text for tag in ("depend", "exec_depend") for e in root.findall(tag)}
    test = {e.text for e in root.findall("test_depend")}
    return runtime, test


@pytest.mark.parametrize("package", PACKAGES)
def test_every_import_is_declared(package):
    src = ROOT / "src" / package
    code = sorted((src / package).rglob("*.py"))
    tests = sorted((src / "test").rglob("*.py")) if (src / "test").is_dir() else []
    local = {package} | {p.stem for p in tests}
    runtime, test = declared(package)
    missing_run = {k: v for k, v in required_keys(code, local).items() if k not in runtime and k != package}
    assert not missing_run, f"{package}/package.xml lacks exec_depend for {missing_run}"
    missing_test = {k: v for k, v in required_keys(tests, local).items()
                    if k not in runtime | test and k != package}
    assert not missing_test, f"{package}/package.xml lacks test_depend for {missing_test}"


def test_the_checker_sees_an_undeclared_import(tmp_path):
    f = tmp_path / "mod.py"
    f.write_text("import numpy\ntry:\n    import ruckig\nexcept ImportError:\n    ruckig = None\n"
                 "def late():\n    import cv2\n")
    assert imported_top_levels(f) == {"numpy", "cv2"}   # function-level imports count, guarded ones do not
    assert set(required_keys([f], set())) == {"python3-numpy", "python3-opencv"}


def test_every_pip_key_has_a_shipped_rosdep_rule():
    import yaml

    rules = yaml.safe_load((ROOT / "rosdep" / "grasp_fce.yaml").read_text())
    used = set()
    for package in PACKAGES:
        runtime, test = declared(package)
        used |= {k for k in runtime | test if k.endswith("-pip")}
    assert used <= set(rules), f"no rule in rosdep/grasp_fce.yaml for {sorted(used - set(rules))}"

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

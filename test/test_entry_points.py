"""Each node's entry point starts, takes --ros-args --params-file, and exits 0 on SIGINT.

The executables are the ones colcon installed (install/<pkg>/lib/<pkg>/<exe>),
the files `ros2 run` starts on a full ROS install. Start-up is checked from the
ROS graph: the node must appear under its name before it is interrupted.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]

NODES = [
    ("grasp_fce_perception", "perception_node", ["gripper.yaml", "camera.yaml", "perception.yaml"]),
    ("grasp_fce_evaluator", "evaluator_node", ["evaluator.yaml"]),
    ("grasp_fce_robot_sim", "robot_sim_node", ["gripper.yaml", "camera.yaml", "world.yaml", "robot.yaml"]),
]


def _node_names(node: object) -> set[str]:
    return {name for name, _ns in node.get_node_names_and_namespaces()}


@pytest.mark.parametrize(("package", "executable", "param_files"), NODES)
def test_entry_point_starts_and_exits_on_sigint(ros_context, package, executable, param_files):
    exe = ROOT / "install" / package / "lib" / package / executable
    assert exe.is_file(), f"{exe} not installed (colcon build)"
    args = [str(exe), "--ros-args"]
    for name in param_files:
        path = ROOT / "config" / name
        assert path.is_file(), f"missing parameter file {path}"
        args += ["--params-file", str(path)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=os.environ.copy())
    observer = rclpy.create_node("entry_point_observer", context=ros_context)
    try:
        deadline = time.monotonic() + 30.0
        while executable not in _node_names(observer) and time.monotonic() < deadline:
            assert proc.poll() is None, (
                f"{executable} exited early ({proc.returncode}):\n{proc.stdout.read().decode()}")
            time.sleep(0.2)
        assert executable in _node_names(observer), f"{executable} never joined the ROS graph"
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=20.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise AssertionError(f"{executable} did not stop within 20 s of SIGINT") from None
        assert proc.returncode == 0, f"{executable} exited {proc.returncode} on SIGINT:\n{out.decode()}"
        assert "Traceback" not in out.decode(), out.decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        observer.destroy_node()


BROKEN_EVALUATOR_FILES = [
    ("not_yaml", "/evaluator_node:\n  ros__parameters:\n    model: [\n", "Couldn't parse params file"),
    ("out_of_range", "/evaluator_node:\n  ros__parameters:\n    sigma: -1.0\n", "sigma out of range"),
    ("wrong_type", "/evaluator_node:\n  ros__parameters:\n    sigma: abc\n", "expecting type 'DOUBLE'"),
    ("bad_choice", "/evaluator_node:\n  ros__parameters:\n    operator: bogus\n",
     "operator must be one of weighted_average"),
    ("inconsistent", "/evaluator_node:\n  ros__parameters:\n    sigma: 0.05\n",
     "subtree 'e12' (order 4) is inconsistent"),
]


@pytest.mark.parametrize(("case", "content", "message"), BROKEN_EVALUATOR_FILES,
                         ids=[c[0] for c in BROKEN_EVALUATOR_FILES])
def test_evaluator_refuses_a_broken_params_file_with_a_message(tmp_path, case, content, message):
    """A broken parameter file stops the node with a clear message and exit code 2, no traceback."""
    exe = ROOT / "install" / "grasp_fce_evaluator" / "lib" / "grasp_fce_evaluator" / "evaluator_node"
    path = tmp_path / f"{case}.yaml"
    path.write_text(content)
    proc = subprocess.run([str(exe), "--ros-args", "--params-file", str(path)], capture_output=True, text=True,
                          timeout=60, env=os.environ.copy(), check=False)
    output = proc.stdout + proc.stderr
    assert proc.returncode == 2, output
    assert "Traceback" not in output, output
    assert message in output, output


BROKEN_PARAMS = "/{node}:\n  ros__parameters:\n    some_list: [1, 2\n"  # not YAML: unclosed list


@pytest.mark.parametrize(("package", "executable"), [
    *[(p, e) for p, e, _ in NODES],
    ("grasp_fce_robot_sim", "bag_play"),
])
def test_unparsable_params_file_gives_one_clear_error(tmp_path, package, executable):
    """A parameter file that is not YAML stops the program with the reason, not a traceback."""
    bad = tmp_path / "broken.yaml"
    bad.write_text(BROKEN_PARAMS.format(node=executable))
    exe = ROOT / "install" / package / "lib" / package / executable
    extra = [str(ROOT / "no_such_bag")] if executable == "bag_play" else []
    result = subprocess.run([str(exe), *extra, "--ros-args", "--params-file", str(bad)],
                            capture_output=True, text=True, timeout=60, check=False)
    out = result.stdout + result.stderr
    assert result.returncode == 2, out
    assert "Traceback" not in out, out
    assert "broken.yaml" in out and "cannot start" in out, out


TOOLS = [
    ("grasp_fce_evaluator", "fce_evaluate"),
    ("grasp_fce_evaluator", "fce_calibrate"),
    ("grasp_fce_perception", "stereo_calibrate"),
    ("grasp_fce_robot_sim", "record_scenes"),
    ("grasp_fce_robot_sim", "bag_play"),
    ("grasp_fce_robot_sim", "bag_recover"),
    ("grasp_fce_robot_sim", "preview_images"),
]


@pytest.mark.parametrize(("package", "executable"), TOOLS)
def test_every_tool_is_an_installed_entry_point_that_answers_help(package, executable):
    exe = ROOT / "install" / package / "lib" / package / executable
    assert exe.is_file(), f"{exe} not installed (console_scripts in src/{package}/setup.py)"
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout.lower() and executable in out.stdout, out.stdout

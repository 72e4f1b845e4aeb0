"""Fault injection on text inputs (issue 12): malformed model/parameter files and factor tables.

fce_evaluate ends each with exit 2 and one line; evaluator_node refuses each at run time with the
reason and keeps ranking with its previous model (node alive), and at start-up exits 2 with one line.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from reference_data import PAPER_TABLE1  # noqa: E402

from grasp_fce_evaluator.evaluator_node import EvaluatorNode  # noqa: E402
from grasp_fce_msgs.msg import ClusterFactorArray, ClusterFactors, GraspTargetArray  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EVALUATOR_EXE = ROOT / "install" / "grasp_fce_evaluator" / "lib" / "grasp_fce_evaluator" / "evaluator_node"

RECURSIVE_ALIAS = "evaluator_node:\n  ros__parameters: &p {method: improved_fce, loop: *p}\n"


def _alias_bomb(levels: int = 7, keys: int = 9) -> str:
    """A few hundred bytes that expand to keys**levels values (4.8 million for 7 x 9)."""
    lines = ["evaluator_node:", "  ros__parameters:", f"    l0: &l0 [{', '.join(['1'] * keys)}]"]
    for i in range(1, levels):
        lines.append(f"    l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * keys)}]")
    return "\n".join(lines) + "\n"


@pytest.fixture
def bad_files(tmp_path):
    files = {
        "recursive_alias": tmp_path / "recursive.yaml",
        "alias_bomb": tmp_path / "bomb.yaml",
    }
    files["recursive_alias"].write_text(RECURSIVE_ALIAS)
    files["alias_bomb"].write_text(_alias_bomb())
    return files


def _fce_evaluate(*args: str) -> tuple[subprocess.CompletedProcess, float]:
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "grasp_fce_evaluator.cli", *args], capture_output=True, text=True,
                          timeout=60)
    return done, time.monotonic() - start


def _assert_one_line_exit_2(done: subprocess.CompletedProcess, *fragments: str) -> str:
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fce_evaluate: error: "), done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("option", ["--config", "--model-file"])
@pytest.mark.parametrize("case", ["recursive_alias", "alias_bomb"])
def test_fce_evaluate_refuses_alias_files_with_one_line(bad_files, option, case):
    done, seconds = _fce_evaluate(str(PAPER_TABLE1), option, str(bad_files[case]))
    _assert_one_line_exit_2(done, str(bad_files[case]), "anchor", "refused")
    assert seconds < 10  # the bomb is refused, not expanded (it took 12.5 s and 808 MB)


def test_fce_evaluate_refuses_a_csv_field_over_the_csv_limit(tmp_path):
    header = "id,e211,e212,e213,e214,e221,e222,e223,e224,e231,e232,e233,e234,e235,e236,e237,e238"
    table = tmp_path / "huge_field.csv"
    table.write_text(header + "\n1," + ",".join(["0.5"] * 16) + "\n2," + "9" * 131_073 + "," +
                     ",".join(["0.5"] * 15) + "\n")
    done, _ = _fce_evaluate(str(table))  # was a _csv.Error traceback
    _assert_one_line_exit_2(done, f"{table}, line 3: not readable as CSV (field larger than field limit (131072))")
    table.write_text(header + "\n1," + ",".join(["0.5"] * 16) + "\n2," + "9" * 2000 + "," + ",".join(["0.5"] * 15))
    done, _ = _fce_evaluate(str(table))  # under the csv module's limit, over ours
    _assert_one_line_exit_2(done, f"{table}, line 3: a field of 2000 characters (limit 1000)")


def test_fce_evaluate_refuses_deeply_nested_json(tmp_path):
    table = tmp_path / "deep.json"
    table.write_text("[" * 100_000 + "]" * 100_000)
    done, _ = _fce_evaluate(str(table))
    _assert_one_line_exit_2(done, f"{table}: JSON nested deeper than 16 levels")
    shallow_but_deep = tmp_path / "deep20.json"  # parses fine, still refused
    shallow_but_deep.write_text(json.dumps({"clusters": [[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]}))
    done, _ = _fce_evaluate(str(shallow_but_deep))
    _assert_one_line_exit_2(done, "JSON nested deeper than 16 levels")


def test_fce_evaluate_refuses_a_table_file_that_is_too_large(tmp_path):
    table = tmp_path / "big.csv"
    with table.open("w") as fh:
        fh.write("x" * (16 * 2**20 + 1))
    done, _ = _fce_evaluate(str(table))
    _assert_one_line_exit_2(done, f"{table}: {16 * 2**20 + 1} bytes, more than a factor table's limit")


def test_evaluator_node_start_up_with_an_alias_model_file_exits_2_with_one_line(bad_files):
    assert EVALUATOR_EXE.is_file(), "colcon build first"
    done = subprocess.run([str(EVALUATOR_EXE), "--ros-args", "--params-file", str(ROOT / "config" / "evaluator.yaml"),
                           "-p", f"model_file:={bad_files['recursive_alias']}"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stdout + done.stderr
    text = (done.stdout + done.stderr).strip()
    assert "Traceback" not in text and "RecursionError" not in text
    error_lines = [line for line in text.splitlines() if "anchor" in line]
    assert len(error_lines) == 1 and str(bad_files["recursive_alias"]) in error_lines[0]


# ---------------------------------------------------------------- the running node: refused, alive
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _table1_message(batch_id: int) -> ClusterFactorArray:
    document = json.loads(PAPER_TABLE1.read_text())
    msg = ClusterFactorArray()
    msg.header.frame_id = "stereo_left_optical"
    msg.batch_id = batch_id
    msg.factor_names = list(document["factor_order"])
    for index, cluster in enumerate(document["clusters"]):
        c = ClusterFactors(id=100 + index, grasp_frame_id="world")
        c.values = [float(cluster["absolute"][k]) for k in document["factor_order"]]
        msg.clusters.append(c)
    return msg


@pytest.fixture
def node_rig(ros_context):
    node = EvaluatorNode(context=ros_context)
    probe = rclpy.create_node("fault_probe", context=ros_context)
    targets: list[GraspTargetArray] = []
    probe.create_subscription(GraspTargetArray, "/fce/grasp_targets", targets.append, QOS)
    publisher = probe.create_publisher(ClusterFactorArray, "/fce/cluster_factors", QOS)
    client = probe.create_client(SetParameters, "/evaluator_node/set_parameters")
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    try:
        yield node, client, publisher, targets, executor
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()


def _set(spin, executor, client, name: str, value) -> tuple[object, float]:
    msg = ParameterValue()
    if isinstance(value, str):
        msg.type, msg.string_value = ParameterType.PARAMETER_STRING, value
    else:
        msg.type, msg.integer_value = ParameterType.PARAMETER_INTEGER, value
    start = time.monotonic()
    future = client.call_async(SetParameters.Request(parameters=[ParameterMsg(name=name, value=msg)]))
    assert spin(executor, future.done, timeout=20.0), f"set {name}: no answer (parameter service hung)"
    return future.result().results[0], time.monotonic() - start


def _still_ranks(spin, executor, publisher, targets, batch_id: int) -> GraspTargetArray:
    before = len(targets)
    for _ in range(20):
        publisher.publish(_table1_message(batch_id))
        if spin(executor, lambda: any(t.batch_id == batch_id for t in targets[before:]), timeout=1.0):
            return next(t for t in targets[before:] if t.batch_id == batch_id)
    raise AssertionError(f"batch {batch_id}: no targets, the node stopped ranking")


@pytest.mark.ros
def test_evaluator_node_refuses_bad_model_files_and_big_calibration_at_run_time(node_rig, spin, bad_files):
    node, client, publisher, targets, executor = node_rig
    assert spin(executor, client.service_is_ready, timeout=10.0)
    first = _still_ranks(spin, executor, publisher, targets, batch_id=1)
    before = node.evaluator
    for case, path in bad_files.items():
        result, seconds = _set(spin, executor, client, "model_file", str(path))
        assert not result.successful, case
        assert "model_file" in result.reason and "anchor" in result.reason and str(path) in result.reason
        assert seconds < 5.0, f"{case}: the service answered after {seconds:.1f} s"
        assert node.evaluator is before and node.get_parameter("model_file").value == ""
    result, _ = _set(spin, executor, client, "calibration_samples", 200_000)
    assert not result.successful and node.get_parameter("calibration_samples").value == 20000
    after = _still_ranks(spin, executor, publisher, targets, batch_id=2)  # alive, same model
    assert [t.cluster_id for t in after.targets] == [t.cluster_id for t in first.targets]

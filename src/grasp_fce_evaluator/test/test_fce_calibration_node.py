"""A file written by fce_calibrate loads in evaluator_node the standard way (--params-file, parsed by
rcl) and passes the node's consistency checks; the shipped config/evaluator_calibrated.yaml too."""

from __future__ import annotations

import os

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from grasp_fce_common.parameter_file import find_config  # noqa: E402
from grasp_fce_evaluator.calibration_cli import main as calibrate_main  # noqa: E402
from grasp_fce_evaluator.calibration_data import frame_record, write_dataset  # noqa: E402
from grasp_fce_evaluator.calibration_run import evaluators  # noqa: E402
from grasp_fce_evaluator.model_config import load_parameter_file  # noqa: E402

pytestmark = [pytest.mark.ros]


def _node_from(params_file):
    from grasp_fce_evaluator.evaluator_node import EvaluatorNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int.from_bytes(os.urandom(1), "little") % 100 + 100)
    try:
        node = EvaluatorNode(context=context, cli_args=["--ros-args", "--params-file", str(params_file)])
        try:
            ev = node.evaluator
            matrices = {n: s.matrix.copy() for n, s in ev.model.subtrees.items()}
            ranges = (ev.baseline.range_low.copy(), ev.baseline.range_high.copy())
            accepted = [r.accepted for r in ev.consistency + ev.baseline_consistency]
            ignored = list(node.ignored_parameters)
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    return matrices, ranges, accepted, ignored


def test_calibrated_file_loads_in_evaluator_node(tmp_path, capsys):
    flat = load_parameter_file(find_config("evaluator.yaml", "grasp_fce_evaluator"))
    ev = evaluators(flat)["improved"]
    rng = np.random.default_rng(9)
    frames = []
    for k in range(24):
        b = int(rng.integers(3, 7))
        x = rng.normal(size=(b, 16)) * 10.0
        order = np.argsort(-x[:, 3], kind="stable")        # people who only look at occlusion (e24)
        frames.append(frame_record(f"f{k}", f"g{k % 3}", list(range(b)), x, ev.leaves, [int(i) for i in order]))
    data = tmp_path / "data.json"
    write_dataset(data, ev.leaves, frames)
    out = tmp_path / "cal.yaml"
    assert calibrate_main([str(data), "--output", str(out), "--folds", "0"]) == 0
    capsys.readouterr()
    matrices, ranges, accepted, ignored = _node_from(out)
    written = load_parameter_file(out)
    assert all(accepted) and ignored == []
    for name, m in matrices.items():
        assert np.allclose(m.ravel(), written[f"model.{name}.matrix"]), name
    assert np.allclose(ranges[0], written["baseline.range_low"])
    # the calibration did move the judgements towards e24: its weight under e12 is now the largest
    e12 = matrices["e12"]
    assert e12[0, 1:].min() > 1.0


def test_shipped_calibrated_file_loads_in_evaluator_node():
    try:
        path = find_config("evaluator_calibrated.yaml", "grasp_fce_evaluator")
    except Exception:   # not shipped beside this package
        path = None
    if path is None or not os.path.isfile(path):
        pytest.skip("config/evaluator_calibrated.yaml not found")
    _, _, accepted, ignored = _node_from(path)
    assert all(accepted) and ignored == []

"""Robustness of Eq 4 and of the evaluator's input (issue 11, item 6): round-off spans, huge values,
subtrees beyond the RI table, duplicate cluster ids, strict JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grasp_fce_evaluator.cli import main as cli_main
from grasp_fce_evaluator.evaluator import FceEvaluator
from grasp_fce_evaluator.hierarchy import ModelError
from grasp_fce_evaluator.relative_factors import normalise_over_frame
from grasp_fce_evaluator.settings import settings_from_mapping


def test_a_one_ulp_span_is_equal_not_stretched_to_0_1(evaluator):
    rng = np.random.default_rng(4)
    values = rng.normal(size=(5, 16)) * 10.0
    values[:, 4] = 0.3                              # e25 equal in every cluster ...
    before = evaluator.evaluate(values).order.tolist()
    values[2, 4] = 0.30000000000000004              # ... up to one ulp
    result = evaluator.evaluate(values)
    assert result.order.tolist() == before
    assert result.degenerate[4]
    # without a resolution the ulp guard alone still calls it equal; a real difference is kept
    e, degenerate = normalise_over_frame(np.array([[0.3], [0.30000000000000004], [0.3]]), 0.5, None)
    assert degenerate[0] and np.all(e == 0.5)
    e, degenerate = normalise_over_frame(np.array([[0.3], [0.31], [0.3]]), 0.5, np.array([0.001]))
    assert not degenerate[0] and e[:, 0].tolist() == [0.0, 1.0, 0.0]
    # the configured resolution decides: 0.01 mm apart is "equal" at the default for e21
    e, degenerate = normalise_over_frame(np.array([[5.0], [5.005]]), 0.5, np.array([0.01]))
    assert degenerate[0]


def test_resolution_is_configurable_and_checked(flat_config):
    flat = dict(flat_config)
    flat["model.resolution"] = [0.0] * 15 + [1000.0]     # theta211 never counts as different
    ev = FceEvaluator.from_parameters(flat, settings_from_mapping(flat))
    values = np.zeros((3, 16))
    values[:, 15] = [0.0, 90.0, -90.0]
    assert ev.evaluate(values).degenerate[15]
    flat["model.resolution"] = [0.0] * 15
    with pytest.raises(ModelError, match=r"model\.resolution has 15 values for 16 leaves"):
        FceEvaluator.from_parameters(flat, settings_from_mapping(flat))
    flat["model.resolution"] = [0.0] * 15 + [-1.0]
    with pytest.raises(ModelError, match="resolution of leaf 'theta211' is -1"):
        FceEvaluator.from_parameters(flat, settings_from_mapping(flat))


@pytest.mark.parametrize("method", ["improved_fce", "existing_fce"])
def test_values_near_the_float_limit_give_finite_scores_and_the_same_order(evaluator, method):
    ev = evaluator.with_settings(evaluator.settings.replace(method=method))
    rng = np.random.default_rng(1)
    values = rng.normal(size=(4, 16)) * 10.0
    values[:, 0] = [1e308, -1e308, 0.0, 5e307]      # max - min overflows to inf without care
    result = ev.evaluate(values)
    assert np.all(np.isfinite(result.scores)) and np.all(np.isfinite(result.membership))
    assert sorted(result.order.tolist()) == [0, 1, 2, 3]
    if method == "improved_fce":   # Eq 4 on huge values is Eq 4 on the same values scaled down
        scaled = values.copy()
        scaled[:, 0] /= 1e307
        assert result.order.tolist() == ev.evaluate(scaled).order.tolist()
        assert np.allclose(result.relative[:, 0], ev.evaluate(scaled).relative[:, 0])


def test_cli_json_is_strict_for_huge_values(tmp_path, capsys):
    from conftest import CONFIG  # the package test's own conftest (shipped configuration)

    leaves = ["e21", "e22", "e23", "e24", "e25", "e26", "e27", "e28", "e29", "x210", "y210", "z210",
              "x211", "y211", "z211", "theta211"]
    rows = [[1e308, 5, 5, 90, 0.2, 300, 90, 1, 40, 0.1, 0.2, -0.9, 10, 10, 10, 0],
            [-1e308, 9, 3, 80, 0.3, 200, 95, 2, 30, 0.2, 0.1, -0.9, 0, 0, 0, 5]]
    path = tmp_path / "t.csv"
    path.write_text(",".join(leaves) + "\n" + "\n".join(",".join(map(repr, r)) for r in rows) + "\n")
    assert cli_main([str(path), "--config", str(CONFIG), "--json"]) == 0
    text = capsys.readouterr().out
    doc = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert sorted(doc["order"]) == [0, 1]


def _wide_model(flat_config, n):
    """The shipped model with the root's four children replaced by n leaves."""
    leaves = [f"f{i}" for i in range(n)]
    return {**{k: v for k, v in flat_config.items() if not k.startswith(("model.", "baseline."))},
            "model.root": "r", "model.leaves": leaves, "model.effects": [1] * n, "model.subtrees": ["r"],
            "model.r.children": leaves, "model.r.matrix": [1.0] * (n * n),
            "baseline.criteria": ["c"], "baseline.criteria_matrix": [1.0], "baseline.c.leaves": leaves,
            "baseline.c.matrix": [1.0] * (n * n), "baseline.range_low": [0.0] * n, "baseline.range_high": [1.0] * n}


def test_a_subtree_beyond_the_random_index_table_is_refused_with_the_reason(flat_config):
    flat = _wide_model(flat_config, 16)
    with pytest.raises(ModelError, match=r"subtree 'r' \(order 16\).*beyond the random index table \(n <= 15\)"):
        FceEvaluator.from_parameters(flat, settings_from_mapping(flat))
    ok = _wide_model(flat_config, 15)       # the table's last order still works
    FceEvaluator.from_parameters(ok, settings_from_mapping(ok))


def test_cli_exits_2_with_one_line_for_a_16_child_subtree(flat_config, tmp_path, capsys):
    from grasp_fce_evaluator.calibration_cli import parameter_file_text

    cfg = tmp_path / "wide.yaml"
    cfg.write_text(parameter_file_text(_wide_model(flat_config, 16), ["16 leaves under the root"]))
    table = tmp_path / "t.csv"
    table.write_text(",".join(f"f{i}" for i in range(16)) + "\n" + ",".join(["1"] * 16) + "\n")
    assert cli_main([str(table), "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "beyond the random index table" in err


def test_duplicate_cluster_ids_refuse_the_frame():
    msgs = pytest.importorskip("grasp_fce_msgs.msg")
    from grasp_fce_evaluator.ros_messages import frame_from_message

    leaves = [f"f{i}" for i in range(3)]
    msg = msgs.ClusterFactorArray()
    msg.factor_names = leaves
    for cid in (4, 7, 4):
        c = msgs.ClusterFactors()
        c.id = cid
        c.values = [1.0, 2.0, float(cid)]
        msg.clusters.append(c)
    frame = frame_from_message(msg, leaves)
    assert frame.values.shape == (0, 3) and frame.clusters == []
    assert any("cluster id 4 appears 2 times; frame not evaluated" in w for w in frame.warnings)
    msg.clusters[2].id = 5
    assert len(frame_from_message(msg, leaves).clusters) == 3

"""fce_evaluate: CSV and JSON input, the --json object, clear errors with exit code 2."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from grasp_fce_common.parameter_file import find_config
from grasp_fce_evaluator.cli import main

CONFIG = find_config("evaluator.yaml", "grasp_fce_evaluator")
PAPER_TABLE1 = Path(__file__).resolve().parent / "data" / "paper_table1.json"  # the article's Table 1
TABLE1 = PAPER_TABLE1


def run(capsys, *args):
    code = main([*map(str, args), "--config", str(CONFIG)])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_output_on_paper_table(capsys, table1):
    code, out, _ = run(capsys, TABLE1, "--json")
    assert code == 0
    data = json.loads(out)
    for key in ("relative", "weights", "consistency", "membership", "order"):
        assert key in data
    assert len(data["relative"]) == 5 and "theta211" in data["relative"][0]
    published = table1["relative"]
    ours = np.array([[row[leaf] for leaf in table1["leaves"]] for row in data["relative"]])
    assert np.abs(ours[:, :9] - published[:, :9]).max() <= 0.0015
    assert sum(data["weights"].values()) == pytest.approx(1.0)
    assert set(data["consistency"]) == {"priority", "e11", "e12", "e13", "e14", "e210", "e211"}
    assert {"saaty_cr", "article_threshold", "calibrated_threshold", "mu"} <= set(data["consistency"]["e12"])
    assert sorted(data["order"]) == [0, 1, 2, 3, 4]
    assert np.allclose([sum(j) for j in data["membership"]], 1.0)
    assert data["difference_ratios"]["e21"] == pytest.approx(1.344, abs=6e-4)
    # the shapes issue 3 names: leaf -> weight, per subtree every index and threshold, J per cluster
    assert list(data["weights"]) == table1["leaves"]
    assert all(list(row) == table1["leaves"] for row in data["relative"])
    figures = {"order", "lambda_max", "saaty_ci", "random_index", "saaty_cr", "saaty_limit", "mu", "expected_mu",
               "article_threshold", "calibrated_threshold", "sigma", "saaty_ok", "article_ok", "calibrated_ok"}
    for subtree, report in data["consistency"].items():
        assert figures <= set(report), subtree
    assert [len(j) for j in data["membership"]] == [5] * 5  # grades = 0: one grade per cluster
    scores = [data["scores"][i] for i in data["order"]]
    assert scores == sorted(scores, reverse=True)  # first grasp first


def test_csv_input_same_result_as_json(capsys, tmp_path, table1):
    path = tmp_path / "table.csv"
    header = ["t211" if leaf == "theta211" else leaf for leaf in table1["leaves"]]
    order = list(reversed(range(16)))  # columns in any order
    lines = [",".join(header[i] for i in order)]
    lines += [",".join(repr(float(row[i])) for i in order) for row in table1["absolute"]]
    path.write_text("\n".join(lines) + "\n")
    code, out, _ = run(capsys, path, "--json")
    assert code == 0
    _, out_json, _ = run(capsys, TABLE1, "--json")
    assert json.loads(out)["order"] == json.loads(out_json)["order"]


def test_csv_with_byte_order_mark_is_read(capsys, tmp_path, table1):
    """Spreadsheets save CSV with a UTF-8 byte order mark; the first header name must still match."""
    path = tmp_path / "excel.csv"
    lines = [",".join(table1["leaves"])] + [",".join(repr(float(v)) for v in row) for row in table1["absolute"]]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8-sig")
    code, out, err = run(capsys, path, "--json")
    assert code == 0, err
    _, out_json, _ = run(capsys, TABLE1, "--json")
    assert json.loads(out)["order"] == json.loads(out_json)["order"]


def test_readable_report_and_options(capsys):
    code, out, _ = run(capsys, TABLE1, "--method", "existing_fce", "--ordering", "max_membership")
    assert code == 0
    assert "method existing_fce" in out and "order (first grasp first)" in out and "difference ratios" in out


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("bad.csv", "e21,e22\n1,2\n", r"line 1 \(header\): factor 'e23' is missing"),
        ("bad2.csv", None, "line 3, column 'e24': expected a number, got 'abc'"),
        ("bad3.csv", None, "line 2: 15 fields, the header has 16"),
        ("bad.json", '{"clusters": [{"absolute": {"e21": 1}}]}', r"clusters\[0\].absolute: factor 'e22' is missing"),
        ("bad2.json", '{"clusters": [', "not valid JSON at line 1"),
        ("bad3.json", '{"rows": []}', "field 'clusters'"),
    ],
)
def test_malformed_files_exit_2_naming_line_or_field(capsys, tmp_path, table1, name, content, match):
    if content is None:
        header = ",".join(table1["leaves"])
        good = ",".join("1.0" for _ in range(16))
        if name == "bad2.csv":
            bad = good.split(",")
            bad[3] = "abc"
            content = "\n".join([header, good, ",".join(bad)]) + "\n"
        else:
            content = "\n".join([header, ",".join("1.0" for _ in range(15))]) + "\n"
    path = tmp_path / name
    path.write_text(content)
    code, out, err = run(capsys, path)
    assert code == 2 and out == ""
    assert "Traceback" not in err
    assert re.search(match, err), err


def test_bad_option_and_bad_config(capsys, tmp_path):
    code, _, err = run(capsys, TABLE1, "--sigma", "-1")
    assert code == 2 and "sigma" in err and "minimum" in err
    cfg = tmp_path / "broken.yaml"
    cfg.write_text("/evaluator_node:\n  ros__parameters:\n    model: [\n")
    code = main([str(TABLE1), "--config", str(cfg)])
    err = capsys.readouterr().err
    assert code == 2 and "not valid YAML at line" in err


def test_model_file_option_replaces_the_model(capsys, tmp_path):
    import yaml

    document = yaml.safe_load(CONFIG.read_text())["/**/evaluator_node"]["ros__parameters"]
    model = {"model": document["model"], "baseline": document["baseline"]}
    model["model"]["e11"]["matrix"] = [1.0, 9.0, 0.2, 0.111111, 1.0, 7.0, 5.0, 0.142857, 1.0]
    path = tmp_path / "model.yaml"
    path.write_text(yaml.safe_dump(model))
    code, out, err = run(capsys, TABLE1, "--model-file", path)
    assert code == 2 and "subtree 'e11' (order 3) is inconsistent" in err
    model["model"]["e11"]["matrix"] = [1.0, 1.0, 1.0] * 3
    path.write_text(yaml.safe_dump(model))
    code, out, _ = run(capsys, TABLE1, "--model-file", path, "--json")
    assert code == 0 and json.loads(out)["weights"]["e23"] == pytest.approx(json.loads(out)["weights"]["e21"])

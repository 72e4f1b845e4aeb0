"""bench_prioritization --perceived-dataset: calibration frames as the closed-loop line sees them (issue 11)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "bench_prioritization.py"


@pytest.mark.slow
def test_perceived_dataset_is_read_by_fce_calibrate(tmp_path):
    from grasp_fce_evaluator.calibration_data import OUTCOMES, read_dataset
    from grasp_fce_evaluator.calibration_run import evaluators
    from grasp_fce_evaluator.model_config import load_parameter_file

    out = tmp_path / "perceived.json"
    run = subprocess.run([sys.executable, str(BENCH), "--perceived-dataset", str(out), "--seed", "9", "--batches",
                          "1", "--families", "position_constraints", "--perceived-states", "2", "-q"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    leaves = evaluators(dict(load_parameter_file(ROOT / "config" / "evaluator.yaml")))["improved"].leaves
    frames = read_dataset(out, leaves)
    assert 1 <= len(frames) <= 2                      # the pile, and the pile after one clean pick
    for f in frames:
        assert f.reference is None                    # detections are not world clusters: no reference order
        assert f.group == "seed9"
        assert set(f.outcomes) == set(range(len(f.labels)))   # every detection has the line's outcome
        assert set(f.outcomes.values()) <= set(OUTCOMES)
    if len(frames) == 2:                              # a clean pick took one cluster away
        assert len(frames[1].labels) <= len(frames[0].labels) + 1
    assert "perceived frames" in run.stdout

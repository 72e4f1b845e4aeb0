"""benchmarks/bench_height_map.py: its --json line, and what it measures: SGBM flat on the belt and low at
the berry tops (the bias the grasp planner's obstacle heights carry, docs/perception.md "Eighth round")."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_height_map.py"


@pytest.mark.slow
def test_json_line_and_the_bias_at_the_berry_tops():
    out = subprocess.run([sys.executable, str(BENCH), "--families", "robot_pose", "--scenes", "1", "--json"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    fam = report["families"]["robot_pose"]
    assert set(fam) == {"belt", "foreground", "berry_tops"}
    assert all(fam[s]["n"] > 100 for s in fam)
    assert abs(fam["belt"]["median_mm"]) < 2.0                 # the belt is matched at its height
    assert -8.0 < fam["berry_tops"]["median_mm"] < -2.0        # the caps are smoothed: the tops stand low
    assert fam["berry_tops"]["p90_mm"] < 0.5
    assert report["all"]["berry_tops"]["n"] == fam["berry_tops"]["n"]

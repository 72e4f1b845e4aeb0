"""`--plot DIR` of the benchmarks: PNG figures drawn from the same JSON object `--json` prints."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import plots  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG and path.stat().st_size > 5000


def test_prioritization_and_perception_figures(tmp_path):
    prio = {"methods": {m: {"mean_ap": 0.3, "first_pick_safety": 0.9, "ok_rate": 0.7,
                            "per_family": {f: {"ap": 0.2 + i / 10, "first_pick_safety": 0.8, "ok_rate": 0.6}
                                           for i, f in enumerate(("mixed", "robot_pose"))}}
                        for m in ("improved", "existing", "random")}}
    perc = {"families": {f: {"own_stalk_recall": 0.9, "false_detection_rate": 0.02, "stalk_a_p90_mm": 4.0,
                             "stalk_b_p90_mm": 8.0, "grasp_on_stalk_rate": 0.97, "time_median_ms": 140.0}
                         for f in ("mixed", "stalk_features")},
            "time_median_ms": 140.0, "stage_median_ms": {"segmentation": 30.0, "stereo": 50.0}, "belt": "grey"}
    paths = plots.prioritization(prio, tmp_path) + plots.perception(perc, tmp_path)
    assert sorted(p.name for p in paths) == ["perception_errors.png", "perception_stages.png",
                                             "prioritization_ap.png", "prioritization_first_pick.png"]
    assert all(_is_png(p) for p in paths)


def test_bench_cycle_plots_and_prints_json_last(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_cycle.py"), "--batches", "1",
                          "--json", "--plot", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    article = result["profiles"][0]
    assert article["profile"].startswith("poly345") and abs(article["a_to_d_s"] - 2.2218) < 1e-3   # Eq 36
    assert _is_png(tmp_path / "cycle_breakdown.png")
    again = tmp_path / "again"
    saved = tmp_path / "cycle.json"
    saved.write_text(out.stdout)
    redraw = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "plots.py"), "cycle", str(saved),
                             str(again)], capture_output=True, text=True, timeout=120)
    assert redraw.returncode == 0 and _is_png(again / "cycle_breakdown.png"), redraw.stderr

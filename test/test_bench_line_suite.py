"""benchmarks/bench_line_suite.py: per-family sums and shares of the ceiling from bench_line runs, the
runs below 80 % named, the ceiling's counts equal to the pure ceiling's, and bad options refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "bench_line_suite.py"
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_line_suite as suite  # noqa: E402
from test_bench_line import _ceiling  # noqa: E402


def _method(on_belt: int, sorted_: int, damaged: int = 0, attempts: int = 0, per_min: float | None = 6.0) -> dict:
    return {"on_belt": on_belt, "sorted": sorted_, "damaged": damaged, "attempts": attempts, "refused": 1,
            "successes": sorted_, "sorted_per_min": per_min}


def test_totals_sum_the_runs_and_divide_by_the_ceiling():
    runs = [{"family": "mixed", "seed": 1, "methods": {"improved_fce": _method(10, 6, 1, 9, 6.0),
                                                       "ceiling": _method(10, 8, 0, 8, 8.0)}},
            {"family": "mixed", "seed": 2, "methods": {"improved_fce": _method(12, 9, 2, 12, 4.5),
                                                       "ceiling": _method(12, 10, 1, 10, 5.0)}}]
    t = suite.totals(runs)
    line = t["methods"]["improved_fce"]
    assert (t["runs"], line["on_belt"], line["sorted"], line["damaged"], line["attempts"]) == (2, 22, 15, 3, 21)
    assert line["line_time_s"] == pytest.approx(60.0 + 120.0)          # 6 / 6.0 min + 9 / 4.5 min
    assert line["s_per_sorted"] == pytest.approx(180.0 / 15, abs=1e-3)
    assert t["of_ceiling"] == {"improved_fce": pytest.approx(15 / 18)}
    # seed 1 sorts 6 of 8 (75 %): below 80 %; seed 2 sorts 9 of 10: not
    assert suite.below(runs) == {"improved_fce": [["mixed", 1, 6, 8]]}


def test_the_gaps_to_the_ceiling_are_summed_over_the_runs():
    runs = [{"family": "mixed", "seed": s, "methods": {"improved_fce": _method(10, 6), "ceiling": _method(10, 8)},
             "gap_to_ceiling": {"improved_fce": {"pinned": p, "never_seen": 2 - p, "pinned_under.never_seen": p}}}
            for s, p in ((1, 2), (2, 1))]
    gap = suite.totals(runs)["gap_to_ceiling"]["improved_fce"]
    assert (gap["pinned"], gap["never_seen"], gap["pinned_under.never_seen"]) == (3, 1, 3)


def test_the_damage_causes_are_summed_and_tabled_only_when_a_run_has_them(capsys):
    runs = [{"family": "mixed", "seed": s, "methods": {"improved_fce": _method(10, 6, 3)},
             **({"damage_causes": {"improved_fce": {"hidden": 1, "stalk_over_it": 2}}} if s < 3 else {})}
            for s in (1, 2, 3)]
    t = suite.totals(runs)
    assert t["damage_causes"] == {"improved_fce": {"hidden": 2, "stalk_over_it": 4}}
    suite.print_tables(runs, {"mixed": t}, t, {})
    out = capsys.readouterr().out
    assert "=== damaged clusters by what the frame before the pick showed of them" in out
    row = next(line for line in out.splitlines() if line.startswith("all ") and "improved_fce" in line
               and line.split()[-1].isdigit() and len(line.split()) == 2 + 9)
    assert row.split()[2:] == ["2", "0", "0", "0", "0", "4", "0", "0", "0"]
    assert "damage_causes" not in suite.totals(runs[2:])          # without the flag: no key, no table


def test_the_grasps_by_outcome_are_summed_and_a_run_without_them_adds_none():
    runs = [{"family": "mixed", "seed": s, "methods": {"improved_fce": _method(10, 6) | extra}}
            for s, extra in ((1, {"grasp_outcomes": {"SUCCESS": 6, "FAILED_PINNED": 2}}),
                             (2, {"grasp_outcomes": {"SUCCESS": 6, "FAILED_NOT_FOUND": 1}}), (3, {}))]
    got = suite.totals(runs)["methods"]["improved_fce"]["grasp_outcomes"]
    assert got == {"SUCCESS": 12, "FAILED_PINNED": 2, "FAILED_NOT_FOUND": 1}


def test_the_grasps_by_planner_score_are_summed_and_tabled_with_each_bands_success_share(capsys):
    runs = [{"family": "mixed", "seed": s, "methods": {"improved_fce": _method(10, 6) | extra,
                                                        "ceiling": _method(10, 8) | {"grasp_outcomes_by_plan_score":
                                                                                     {"none": {"SUCCESS": 8}}}}}
            for s, extra in ((1, {"grasp_outcomes_by_plan_score": {"5_and_up": {"SUCCESS": 5, "FAILED_PINNED": 1},
                                                                   "-5_to_0": {"SUCCESS": 1, "FAILED_NOT_FOUND": 2}}}),
                             (2, {"grasp_outcomes_by_plan_score": {"5_and_up": {"SUCCESS": 3}}}), (3, {}))]
    t = suite.totals(runs)
    got = t["methods"]["improved_fce"]["grasp_outcomes_by_plan_score"]
    assert got == {"5_and_up": {"SUCCESS": 8, "FAILED_PINNED": 1}, "-5_to_0": {"SUCCESS": 1, "FAILED_NOT_FOUND": 2}}
    suite.print_score_bands(t)
    rows = {tuple(line.split()[:4]) for line in capsys.readouterr().out.splitlines()}
    assert ("improved_fce", "-5_to_0", "3", "33.3%") in rows and ("improved_fce", "5_and_up", "9", "88.9%") in rows
    assert not any(r[:1] == ("ceiling",) for r in rows)      # no scores: no rows


def test_without_the_ceiling_there_is_no_share_and_nothing_below():
    runs = [{"family": "mixed", "seed": 1, "methods": {"improved_fce": _method(10, 0, per_min=None)}}]
    t = suite.totals(runs)
    assert t["of_ceiling"] == {"improved_fce": None} and t["methods"]["improved_fce"]["s_per_sorted"] is None
    assert suite.below(runs) == {}


@pytest.mark.parametrize("args, expected", [
    (["--families", "mixed,no_such_family"], "no_such_family"),
    (["--seeds", "1,x"], "--seeds"),
    (["--jobs", "0"], "--jobs"),
])
def test_bad_options_are_refused_with_what_was_wrong(args, expected):
    out = subprocess.run([sys.executable, str(BENCH), *args], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and expected in out.stderr


def test_a_failing_run_stops_the_suite_with_its_command():
    out = subprocess.run([sys.executable, str(BENCH), "--families", "robot_pose", "--seeds", "3", "--batches", "1",
                          "--set", "stalk.no_such_thing=1"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 1 and "bench_line.py" in out.stderr and "stalk.no_such_thing" in out.stderr


def test_the_ceiling_suite_sums_the_pure_ceiling_per_family():
    out = subprocess.run([sys.executable, str(BENCH), "--families", "robot_pose,stalk_features", "--seeds", "3,4",
                          "--batches", "1", "--methods", "ceiling", "--jobs", "2", "--json"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    for fam in ("robot_pose", "stalk_features"):
        expected = [_ceiling(fam, seed, 1) for seed in (3, 4)]
        got = report["families"][fam]["methods"]["ceiling"]
        assert (got["on_belt"], got["sorted"]) == (sum(e[0] for e in expected), sum(e[1] for e in expected))
    assert report["all"]["runs"] == 4 and len(report["runs"]) == 4 and report["below_80"] == {}

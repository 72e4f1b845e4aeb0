"""The prioritisation benchmark's core (benchmarks/bench_prioritization.py) on two seeds of one family:
invariants of the oracle, the precision of Eq 34-35 and the simulated picks."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("grasp_fce_evaluator.evaluator")
pytest.importorskip("grasp_fce_perception.factors")

ROOT = Path(__file__).resolve().parents[3]
BENCH = ROOT / "benchmarks" / "bench_prioritization.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_prioritization", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("bench_prioritization", module)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def records():
    bp = _bench()
    out = []
    for seed in (1, 2):
        ctx = bp.make_context(seed, robot_files=[ROOT / "config" / "robot.yaml", ROOT / "config" / "gripper.yaml"])
        out.append(bp.run_batch("robot_pose", 0, ctx))
    return bp, out


@pytest.mark.slow
def test_oracle_is_a_permutation_and_its_own_order_is_perfect(records):
    bp, recs = records
    from grasp_fce_robot_sim.world.scene_generator import generate_batch

    for seed, rec in zip((1, 2), recs, strict=True):
        world = generate_batch("robot_pose", seed, 0)
        assert sorted(rec.oracle.order) == sorted(world.clusters) == rec.ids
        assert len(set(rec.oracle.order)) == len(rec.ids)
        oracle_run = rec.methods["oracle"].outcome
        assert bp.correct_count(rec.methods["oracle"].order, rec.oracle.order) == len(rec.ids)
        assert oracle_run.ordering_faults() == []           # no pick fails for having come too early
        # Executing the oracle's order gives exactly the picks the oracle planned.
        assert [s.result for s in oracle_run.steps] == [s.result for s in rec.oracle.outcome.steps]
        assert rec.oracle_method == "exhaustive"             # robot_pose batches are small (3-7 clusters)
        for name, m in rec.methods.items():
            assert sorted(m.order) == rec.ids, name
            # The exhaustive oracle has the most successes of any order and, among those, the least damage.
            assert (m.outcome.successes, -sum(len(s.damaged) for s in m.outcome.steps)) <= \
                (oracle_run.successes, -sum(len(s.damaged) for s in oracle_run.steps)), name


@pytest.mark.slow
def test_precision_is_in_range_and_the_random_floor_is_below_the_oracle(records):
    bp, recs = records
    assert bp.precision(recs, "oracle") == 1.0
    for name in recs[0].methods:
        ap = bp.precision(recs, name)
        assert 0.0 <= ap <= 1.0, name
        s = bp.summarise(recs, name)
        assert 0.0 <= s.success_rate <= 1.0 and -1.0 <= s.tau <= 1.0
        assert s.attempts == sum(len(r.ids) for r in recs)
    assert bp.precision(recs, "random") < bp.precision(recs, "oracle")
    assert bp.summarise(recs, "random").tau < 1.0
    for name in ("improved/expected_grade", "existing"):
        assert bp.summarise(recs, name).eval_ms > 0.0
    assert bp.ap_difference(recs, "oracle", "oracle") == (0.0, 0.0, 0.0)
    d, lo, hi = bp.ap_difference(recs, "random", "oracle")
    assert d == pytest.approx(bp.precision(recs, "random") - 1.0) and lo <= d <= hi <= 0.0


def test_precision_counts_equal_positions():
    bp = _bench()
    assert bp.correct_count([1, 2, 3, 4], [1, 3, 2, 4]) == 2
    assert bp.kendall_tau([4, 3, 2, 1], [1, 2, 3, 4]) == -1.0
    assert bp.factor_agreement([3.0, 2.0, 1.0], [1, 2, 3], [1, 2, 3], +1) == 1.0
    assert bp.factor_agreement([3.0, 2.0, 1.0], [1, 2, 3], [1, 2, 3], -1) == -1.0
    with pytest.raises(ValueError, match="not permutations"):
        bp.correct_count([1, 2], [1, 3])

"""The prioritisation benchmark's core (benchmarks/bench_prioritization.py) on two seeds of one family:
invariants of the oracle, the precision of Eq 34-35, first-pick safety and the simulated picks.
The metrics themselves are grasp_fce_evaluator.order_metrics (test_order_metrics.py); this test needs
the checkout's benchmarks/ folder and is skipped without it (an installed package alone)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("grasp_fce_evaluator.evaluator")
pytest.importorskip("grasp_fce_perception.factors")

ROOT = Path(__file__).resolve().parents[3]
BENCH = ROOT / "benchmarks" / "bench_prioritization.py"
if not BENCH.is_file():
    pytest.skip("benchmarks/bench_prioritization.py is not beside this package (installed without the checkout)",
                allow_module_level=True)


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
        oracle_run = rec.methods["reference"].outcome
        assert bp.correct_count(rec.methods["reference"].order, rec.oracle.order) == len(rec.ids)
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
    assert bp.precision(recs, "reference") == 1.0
    for name in recs[0].methods:
        ap = bp.precision(recs, name)
        assert 0.0 <= ap <= 1.0, name
        s = bp.summarise(recs, name)
        assert 0.0 <= s.success_rate <= 1.0 and -1.0 <= s.tau <= 1.0
        assert s.attempts == sum(len(r.ids) for r in recs)
    assert bp.precision(recs, "random") < bp.precision(recs, "reference")
    assert bp.summarise(recs, "random").tau < 1.0
    for name in ("improved", "existing"):
        assert bp.summarise(recs, name).eval_ms > 0.0
    assert bp.ap_difference(recs, "reference", "reference") == (0.0, 0.0, 0.0)
    d, lo, hi = bp.ap_difference(recs, "random", "reference")
    assert d == pytest.approx(bp.precision(recs, "random") - 1.0) and lo <= d <= hi <= 0.0


@pytest.mark.slow
def test_first_pick_outcomes_agree_with_the_simulated_first_pick(records):
    bp, recs = records
    for rec in recs:
        assert set(rec.first_outcomes) == set(rec.ids)
        for name, m in rec.methods.items():
            first = m.outcome.steps[0]
            expected = "failed" if not first.success else ("damaged" if first.damaged else "success")
            assert rec.first_outcomes[m.order[0]] == expected, name
        if rec.clean:   # the exhaustive reference never starts with an unclean pick when a clean one exists
            assert rec.methods["reference"].order[0] in rec.clean
    assert bp.summarise(recs, "reference").first_pick_safety == 1.0


def test_factor_agreement_signs():
    bp = _bench()
    assert bp.factor_agreement([3.0, 2.0, 1.0], [1, 2, 3], [1, 2, 3], +1) == 1.0
    assert bp.factor_agreement([3.0, 2.0, 1.0], [1, 2, 3], [1, 2, 3], -1) == -1.0


@pytest.mark.slow
def test_written_dataset_reads_back_for_calibration(records, tmp_path):
    """--write-dataset's frames are what fce_calibrate reads: same values, reference and outcomes."""
    from grasp_fce_evaluator.calibration_data import frame_record, read_dataset, write_dataset

    _bp, recs = records
    leaves = ["e21", "e22", "e23", "e24", "e25", "e26", "e27", "e28", "e29", "x210", "y210", "z210",
              "x211", "y211", "z211", "theta211"]
    path = tmp_path / "set.json"
    write_dataset(path, leaves, [frame_record(f"robot_pose/{k}/0", f"seed{k}", r.ids, r.values, leaves,
                                              r.oracle.order, r.first_outcomes) for k, r in enumerate(recs)])
    frames = read_dataset(path, leaves)
    for f, r in zip(frames, recs, strict=True):
        assert f.labels == tuple(str(i) for i in r.ids)
        assert f.values.tolist() == r.values.tolist()
        assert f.order_labels(f.reference) == [str(i) for i in r.oracle.order]
        assert {f.labels[k] for k in f.clean_rows} == {str(i) for i in r.clean}

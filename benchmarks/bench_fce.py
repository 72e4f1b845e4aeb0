"""Evaluation time per frame (2..50 clusters) and weights+consistency time against AHPy.

    . scripts/setup_env.sh && python benchmarks/bench_fce.py [--repeats 300]

Prints figures only (no assertions); docs/fce.md records them.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import time
from pathlib import Path

import ahpy
import numpy as np

from grasp_fce_evaluator.ahp import local_weights
from grasp_fce_evaluator.consistency import calibrated_threshold, check_consistency
from grasp_fce_evaluator.evaluator import FceEvaluator
from grasp_fce_evaluator.model_config import load_parameter_file
from grasp_fce_evaluator.settings import settings_from_mapping

ROOT = Path(os.environ.get("GRASP_FCE_ROOT", Path(__file__).resolve().parents[1]))
CLUSTERS = (2, 3, 5, 10, 20, 30, 50)


def timed(fn, repeats):
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def random_frame(evaluator, b, rng):
    low, high = evaluator.baseline.range_low, evaluator.baseline.range_high
    return rng.uniform(low, high, (b, len(low)))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=300)
    args = parser.parse_args()
    flat = load_parameter_file(ROOT / "config" / "evaluator.yaml")
    settings = settings_from_mapping(flat)
    evaluator = FceEvaluator.from_parameters(flat, settings)
    existing = evaluator.with_settings(settings.replace(method="existing_fce"))
    rng = np.random.default_rng(1)
    print("evaluation time per frame (median of", args.repeats, "runs), ms")
    print(f"{'clusters':>8} {'improved_fce':>13} {'existing_fce':>13}")
    for b in CLUSTERS:
        frame = random_frame(evaluator, b, rng)
        t_improved = timed(lambda f=frame: evaluator.evaluate(f), args.repeats)
        t_existing = timed(lambda f=frame: existing.evaluate(f), args.repeats)
        print(f"{b:>8} {1000 * t_improved:13.3f} {1000 * t_existing:13.3f}")

    matrices = [(name, sub.matrix) for name, sub in evaluator.model.subtrees.items()]

    def ours_cold():
        calibrated_threshold.cache_clear()
        ours()

    def ours():
        for name, m in matrices:
            local_weights(m, "eigenvector")
            check_consistency(m, name, settings.sigma, "eigenvector", "all", "saaty2005")

    def theirs():
        for name, m in matrices:
            keys = [f"f{i}" for i in range(len(m))]
            if len(m) < 2:
                continue
            comparisons = {(keys[i], keys[j]): m[i, j] for i, j in itertools.combinations(range(len(m)), 2)}
            ahpy.Compare(name, comparisons, random_index="saaty")

    ours()  # warm the calibration cache
    t_ours = timed(ours, args.repeats)
    t_theirs = timed(theirs, args.repeats)
    t_cold = timed(ours_cold, 3)
    print()
    print(f"weights + consistency of the {len(matrices)} model matrices (eigenvector, Saaty CR; ours also the")
    print("article's threshold and the cached calibrated critical value):")
    print(f"  grasp_fce_evaluator {1000 * t_ours:.3f} ms, AHPy {1000 * t_theirs:.3f} ms, ratio ours/AHPy "
          f"{t_ours / t_theirs:.3f}")
    print(f"  with a cold calibration cache (Monte Carlo {settings.calibration_samples} matrices per order): "
          f"{1000 * t_cold:.1f} ms")


if __name__ == "__main__":
    main()

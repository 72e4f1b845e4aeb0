"""benchmarks/bench_ap_bound.py: the AP bounds of issue 11 (one-frame evaluators against the reference order).

Invariants that would fail if a bound were computed wrongly: the vectorised CO equals order_metrics'
correct_count; the first-frame keys order by tier, then damage, then success probability; on real
batches the look-ahead bound's first pick is always the reference's, and the in-sample fits never fall
below the orders they start from (the hand-set FCE, then the positive fit)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_ap_bound.py"


def _module():
    spec = importlib.util.spec_from_file_location("bench_ap_bound", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bench_ap_bound"] = mod      # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def _frame(mod, ids, reference, **info):
    n = len(ids)
    base = {"tier": [0] * n, "n_damaged": [0] * n, "probability": [1.0] * n, "travel_start": [0.1] * n,
            "lookahead": None}
    base.update(info)
    return mod.Frame("f", 1, 0, ids, [[0.0] * 16] * n, reference, "greedy", **base)


def test_vectorised_correct_count_equals_order_metrics():
    from grasp_fce_evaluator.order_metrics import correct_count

    mod = _module()
    rng = np.random.default_rng(3)
    frames, feats = [], []
    for k in range(30):
        b = int(rng.integers(2, 9))
        ids = sorted(int(i) for i in rng.choice(50, size=b, replace=False))
        frames.append(_frame(mod, ids, [int(i) for i in rng.permutation(ids)]))
        feats.append(rng.normal(size=(b, 3)))
        if k % 3 == 0:
            feats[-1][:, :] = 0.0          # all tied: the order falls back to the rows (ids ascending)
    data = mod.pad(feats, frames)
    w = rng.normal(size=3)
    got = data.correct(w)
    for k, (f, x) in enumerate(zip(frames, feats, strict=True)):
        order = [f.ids[int(i)] for i in np.lexsort((np.arange(len(f.ids)), -(x @ w)))]
        assert got[k] == correct_count(order, f.reference)


def test_first_frame_sort_orders_by_tier_damage_then_probability():
    mod = _module()
    ids = [1, 2, 3, 4, 5]
    f = _frame(mod, ids, ids, tier=[2, 0, 1, 0, 1], n_damaged=[0, 0, 2, 0, 1],
               probability=[1.0, 0.5, 1.0, 0.9, 1.0], travel_start=[0.1, 0.1, 0.1, 0.3, 0.1])
    info = {k: getattr(f, k) for k in ("tier", "n_damaged", "probability", "travel_start", "lookahead")}
    grasps = {c: SimpleNamespace(point=np.array([0.0, 0.1 * c, 0.0]), yaw=0.0) for c in ids}
    ctx = SimpleNamespace(oracle=SimpleNamespace(start=(0.0, 0.0, 0.45)),
                          robot=SimpleNamespace(path=SimpleNamespace(s_ab=0.05, place_mode="offset",
                                                                     place_direction=(0.0, -1.0), s_bc=1.0)))
    orders = mod.first_frame_orders(info, ids, grasps, ctx)
    assert orders["first_frame_sort"] == [4, 2, 5, 3, 1]
    for name in ("first_frame_planned", "first_frame_lookahead"):   # tiers and probabilities decide here too
        assert orders[name] == [4, 2, 5, 3, 1]


@pytest.mark.slow
def test_bounds_on_real_batches(tmp_path):
    saved = tmp_path / "frames.json"
    out = subprocess.run([sys.executable, str(BENCH), "--seed", "3", "--batches", "1", "--families",
                          "robot_pose,cluster_features", "--search-steps", "200", "--save", str(saved), "--json",
                          "-q"], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    m = report["methods"]
    for name, r in m.items():
        assert 0.0 <= r["ap"] <= 1.0, name
    # the look-ahead bound takes the reference's own first pick on every frame
    assert m["first_frame_lookahead"]["positions"][0] == 1.0
    # the direct search starts from the hand-set judgements (positive fit) and never accepts a loss
    assert m["fce_linear"]["correct"] >= m["improved"]["correct"]
    assert m["signed_linear"]["correct"] >= m["fce_linear"]["correct"]
    # --load reproduces the figures that need no fitting without simulating again
    again = subprocess.run([sys.executable, str(BENCH), "--load", str(saved), "--search-steps", "200", "--json"],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    m2 = json.loads(again.stdout.strip().splitlines()[-1])["methods"]
    for name in ("improved", "first_frame_sort", "first_frame_planned", "resimulated_start", "random"):
        assert m2[name]["correct"] == m[name]["correct"], name

"""How well a grasp order agrees with a reference, and how safe its first pick is (article Eq 34-35).

Pure functions on orders (sequences of cluster ids, first grasp first); used by
the calibration report (fce_calibrate) and benchmarks/bench_prioritization.py.

- Eq 34-35: a cluster is correct (CO) when its priority (position) equals the
  reference's, an error (ER) otherwise; AP = CO / (ER + CO) over all clusters.
- Kendall's tau: a softer agreement (pairs in the same relative order).
- First-pick safety: the share of evaluations whose rank-1 target succeeds
  without damage, over the evaluations where such a pick exists (the measure
  that matters in the closed loop, where only the first target is executed
  before the pile is imaged again).
- Paired bootstrap over evaluations for a difference of two methods.
"""

from __future__ import annotations

from collections.abc import Collection, Hashable, Sequence

import numpy as np

__all__ = [
    "average_precision",
    "correct_count",
    "first_pick_safe",
    "first_pick_safety",
    "kendall_tau",
    "paired_bootstrap",
]


def correct_count(order: Sequence[Hashable], reference: Sequence[Hashable]) -> int:
    """CO of Eq 34: clusters whose priority (position in the order) equals the reference's."""
    if sorted(map(str, order)) != sorted(map(str, reference)) or len(set(order)) != len(order):
        raise ValueError(f"orders are not permutations of the same ids: {list(order)} vs {list(reference)}")
    return sum(a == b for a, b in zip(order, reference, strict=True))


def average_precision(orders: Sequence[Sequence[Hashable]], references: Sequence[Sequence[Hashable]]) -> float:
    """AP = CO / (ER + CO) (Eq 35) pooled over all clusters of all evaluations; NaN when there are none."""
    if len(orders) != len(references):
        raise ValueError(f"{len(orders)} orders for {len(references)} references")
    co = sum(correct_count(o, r) for o, r in zip(orders, references, strict=True))
    total = sum(len(r) for r in references)
    return co / total if total else float("nan")


def kendall_tau(order: Sequence[Hashable], reference: Sequence[Hashable]) -> float:
    """Kendall's tau between two orders of the same ids (1 = identical, -1 = reversed; 1 for n < 2)."""
    pos = {cid: k for k, cid in enumerate(reference)}
    ranks = [pos[c] for c in order]
    n = len(ranks)
    if n < 2:
        return 1.0
    s = sum(1 if ranks[i] < ranks[j] else -1 for i in range(n) for j in range(i + 1, n))
    return s / (n * (n - 1) / 2)


def first_pick_safe(order: Sequence[Hashable], clean: Collection[Hashable]) -> bool | None:
    """Whether the rank-1 target is a clean pick (succeeds without damage if taken now);
    None when the evaluation has no clean pick at all (it then does not count)."""
    if not clean:
        return None
    return bool(order) and order[0] in clean


def first_pick_safety(orders: Sequence[Sequence[Hashable]], clean_sets: Sequence[Collection[Hashable]]) -> float:
    """Share of evaluations whose rank-1 target is a clean pick, among those where a clean pick exists
    (NaN when none has one)."""
    if len(orders) != len(clean_sets):
        raise ValueError(f"{len(orders)} orders for {len(clean_sets)} sets of clean picks")
    flags = [first_pick_safe(o, c) for o, c in zip(orders, clean_sets, strict=True)]
    counted = [f for f in flags if f is not None]
    return sum(counted) / len(counted) if counted else float("nan")


def paired_bootstrap(numerator_a: Sequence[float], numerator_b: Sequence[float], denominator: Sequence[float],
                     resamples: int = 2000, seed: int = 0, level: float = 0.95) -> tuple[float, float, float]:
    """Difference of two pooled ratios sum(a)/sum(n) - sum(b)/sum(n) over evaluations, and its paired
    bootstrap interval (evaluations resampled with replacement; both methods see the same resample).

    For AP: a, b = CO per evaluation of the two methods, n = clusters per evaluation. For first-pick
    safety: a, b = 1/0 per counted evaluation, n = 1. Returns (difference, low, high)."""
    a = np.asarray(numerator_a, dtype=float)
    b = np.asarray(numerator_b, dtype=float)
    n = np.asarray(denominator, dtype=float)
    if not (a.shape == b.shape == n.shape) or a.ndim != 1:
        raise ValueError(f"paired_bootstrap: lengths differ ({a.shape}, {b.shape}, {n.shape})")
    if a.size == 0 or n.sum() <= 0:
        return float("nan"), float("nan"), float("nan")
    diff = float((a.sum() - b.sum()) / n.sum())
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, a.size, size=(resamples, a.size))
    den = n[idx].sum(axis=1)
    boot = (a[idx].sum(axis=1) - b[idx].sum(axis=1)) / np.where(den > 0, den, np.nan)
    tail = (1.0 - level) / 2.0
    low, high = np.nanquantile(boot, [tail, 1.0 - tail])
    return diff, float(low), float(high)

"""PNG figures of the benchmarks' results (`--plot DIR`), drawn from the same JSON object `--json` prints.

One function per benchmark; each takes that benchmark's JSON object and writes its figures into a
folder, so a figure can also be redrawn later from a saved JSON line:
    python benchmarks/plots.py prioritization result.json out/
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no screen
import matplotlib.pyplot as plt


def _grouped_bars(ax: Any, groups: Sequence[str], series: Mapping[str, Sequence[float | None]], ylabel: str,
                  percent: bool = False) -> None:
    """One bar per series within each group; missing values (None/NaN) are left out."""
    n = max(len(series), 1)
    width = 0.8 / n
    for i, (name, values) in enumerate(series.items()):
        xs = [g + (i - (n - 1) / 2) * width for g in range(len(groups))]
        ys = [float("nan") if v is None else float(v) * (100.0 if percent else 1.0) for v in values]
        ax.bar(xs, ys, width, label=name)
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels(groups, rotation=20, ha="right")
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)


def _save(fig: Any, out: Path, name: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def prioritization(result: Mapping[str, Any], out: Path) -> list[Path]:
    """Mean AP (Eq 34-35) and first-pick safety per method and family (bench_prioritization)."""
    methods = result["methods"]
    families = sorted({f for m in methods.values() for f in m.get("per_family", {})})
    paths = []
    for key, label, fname in (("ap", "mean AP (%)", "prioritization_ap.png"),
                              ("first_pick_safety", "first-pick safety (%)", "prioritization_first_pick.png")):
        fig, ax = plt.subplots(figsize=(9, 4.5))
        series = {m: [v.get("per_family", {}).get(f, {}).get(key) for f in families] for m, v in methods.items()}
        _grouped_bars(ax, families, series, label, percent=True)
        ax.set_title(f"{label} per family and method")
        paths.append(_save(fig, out, fname))
    return paths


def perception(result: Mapping[str, Any], out: Path) -> list[Path]:
    """Recall, stalk-end errors and time per family, and the per-stage times (bench_perception)."""
    fams = result["families"]
    names = list(fams)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    _grouped_bars(axes[0], names, {k: [fams[f].get(k) for f in names]
                                   for k in ("own_stalk_recall", "grasp_on_stalk_rate", "false_detection_rate")},
                  "share (%)", percent=True)
    axes[0].set_title("detection")
    _grouped_bars(axes[1], names, {k: [fams[f].get(k) for f in names] for k in ("stalk_a_p90_mm", "stalk_b_p90_mm")},
                  "p90 error (mm)")
    axes[1].set_title("stalk ends A and B")
    _grouped_bars(axes[2], names, {"time_median_ms": [fams[f].get("time_median_ms") for f in names]}, "ms per frame")
    axes[2].set_title(f"time (belt {result.get('belt', '?')})")
    paths = [_save(fig, out, "perception_errors.png")]
    stages = result.get("stage_median_ms") or {}
    if stages:
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.barh(list(stages), list(stages.values()))
        ax.set_xlabel("median ms per frame")
        ax.set_title("perception stage times")
        ax.invert_yaxis()
        paths.append(_save(fig, out, "perception_stages.png"))
    return paths


def cycle(result: Mapping[str, Any], out: Path) -> list[Path]:
    """Pick-cycle breakdown per motion profile (bench_cycle): A->D, the rest of the pick, the Eq 37 window."""
    rows = result["profiles"]
    labels = [r["profile"] for r in rows]
    fig, ax = plt.subplots(figsize=(9, 4.5))
    a_to_d = [r["a_to_d_s"] for r in rows]
    rest = [max(r["cycle_success_s"] - r["a_to_d_s"], 0.0) if math.isfinite(r["cycle_success_s"]) else 0.0
            for r in rows]
    ax.bar(labels, a_to_d, label="A -> D (lift, transfer, lower)")
    ax.bar(labels, rest, bottom=a_to_d, label="approach, grasp, release, return")
    ax.plot(labels, [r["eq37_window_s"] for r in rows], "k_", markersize=30, label="Eq 37 window T_total + T_d")
    ax.set_ylabel("s per successful pick")
    ax.set_title("pick cycle per motion profile")
    ax.tick_params(axis="x", rotation=20)
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(axis="y", alpha=0.3)
    return [_save(fig, out, "cycle_breakdown.png")]


KINDS = {"prioritization": prioritization, "perception": perception, "cycle": cycle}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Redraw a benchmark's figures from its saved --json line.")
    ap.add_argument("kind", choices=sorted(KINDS))
    ap.add_argument("json_file", type=Path, help="a file holding the benchmark's JSON object (its last line)")
    ap.add_argument("out", type=Path, help="folder for the PNG files")
    a = ap.parse_args(argv)
    try:
        result = json.loads(a.json_file.read_text().strip().splitlines()[-1])
    except (OSError, ValueError, IndexError) as exc:
        print(f"plots: cannot read {a.json_file}: {exc}", file=sys.stderr)
        return 2
    for path in KINDS[a.kind](result, a.out):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

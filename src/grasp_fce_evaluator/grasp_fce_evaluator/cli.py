"""fce_evaluate: rank the clusters of a factor table offline, no robot and no ROS needed.

    fce_evaluate table.csv|table.json [--config evaluator.yaml] [--method ...] [--json]

The model and options come from the evaluator's parameter file (the node's own
file); every option can be overridden on the command line. Exit codes: 0 ok,
2 bad input or configuration (message on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from grasp_fce_evaluator.difference_ratio import difference_ratios
from grasp_fce_evaluator.evaluator import EvaluationResult, FceEvaluator, FrameError
from grasp_fce_evaluator.factor_table import FactorTable, FactorTableError, read_factor_table
from grasp_fce_evaluator.hierarchy import ModelError
from grasp_fce_evaluator.model_config import default_config_path, load_parameter_file
from grasp_fce_evaluator.settings import OPTION_SPECS, SettingsError, settings_from_mapping

EXIT_BAD_INPUT = 2
CLI_OPTIONS = [s for s in OPTION_SPECS if s.name not in ("model_file", "pose_leaves")]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fce_evaluate", description="Grasp-priority FCE of a factor table (CSV or JSON)."
    )
    parser.add_argument("table", help="CSV (header of leaf names, one row per cluster) or JSON like paper_table1.json")
    parser.add_argument("--config", help="evaluator parameter file (default: $GRASP_FCE_ROOT/config/evaluator.yaml)")
    parser.add_argument("--model-file", help="YAML with model.* / baseline.* keys replacing those of --config")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the report")
    for spec in CLI_OPTIONS:
        kind = type(spec.default)
        kwargs: dict[str, Any] = {"help": f"{spec.description} (config default {spec.default!r})"}
        if spec.choices:
            kwargs["choices"] = spec.choices
        elif kind in (int, float):
            kwargs["type"] = kind
        parser.add_argument("--" + spec.name.replace("_", "-"), dest=spec.name, default=None, **kwargs)
    return parser


def load_evaluator(args: argparse.Namespace) -> FceEvaluator:
    """Options from the parameter file, overridden by the command line; model validated."""
    flat = load_parameter_file(args.config or default_config_path())
    for spec in CLI_OPTIONS:
        value = getattr(args, spec.name)
        if value is not None:
            flat[spec.name] = value
    model_file = args.model_file or flat.get("model_file") or ""
    if model_file:
        model_flat = load_parameter_file(model_file)
        flat = {k: v for k, v in flat.items() if not k.startswith(("model.", "baseline."))}
        flat.update({k: v for k, v in model_flat.items() if k.startswith(("model.", "baseline."))})
    settings = settings_from_mapping(flat)
    return FceEvaluator.from_parameters(flat, settings)


def json_report(result: EvaluationResult, table: FactorTable) -> dict[str, Any]:
    out = result.to_json()
    out["labels"] = list(table.labels)
    ratios = difference_ratios(table.values, table.leaves)
    # strict JSON: a ratio with e_max == 0 is infinite -> null
    out["difference_ratios"] = {k: (v if np.isfinite(v) else None) for k, v in ratios.items()}
    if table.published_relative is not None:
        out["published_relative_max_deviation"] = float(np.max(np.abs(result.relative - table.published_relative)))
    return out


def strict_json(value: Any) -> Any:
    """NaN / inf -> null, recursively: strict JSON parsers reject NaN, so --json never writes it."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


def text_report(result: EvaluationResult, table: FactorTable) -> str:
    leaves = result.leaves
    lines = [f"method {result.method}, ordering {result.ordering}, {len(table.labels)} clusters"]
    lines.append("")
    lines.append("order (first grasp first):")
    for rank, c in enumerate(result.order, start=1):
        lines.append(f"  {rank:>2}. cluster {table.labels[c]:<6} {result.explanations[c]}")
    lines.append("")
    lines.append("relative factor values with effects (Eq 4-5):")
    lines.append("  cluster " + " ".join(f"{leaf:>8}" for leaf in leaves))
    for c, row in enumerate(result.relative):
        lines.append(f"  {table.labels[c]:<7} " + " ".join(f"{v:8.3f}" for v in row))
    if result.degenerate.any():
        lines.append("  equal in every cluster (neutral): " + " ".join(np.array(leaves)[result.degenerate]))
    lines.append("")
    lines.append("global leaf weights (Eq 11-13" + (")" if result.method == "improved_fce" else "; Eq 2)"))
    lines.append("  " + "  ".join(f"{leaf} {w:.4f}" for leaf, w in result.weights.items()))
    lines.append("")
    lines.append("consistency (CR Saaty < 0.1 | mu <= E(mu)+1.29 sqrt(D(mu)) | mu <= calibrated):")
    for r in result.consistency:
        lines.append(
            f"  {r.subtree:<18} n={r.order:<2} CR {r.saaty_cr:.4f} | mu {r.mu:.4f} <= {r.article_threshold:.4f}"
            f" | <= {r.calibrated_threshold:.4f}  rule {r.rule}: {'accepted' if r.accepted else 'REJECTED'}"
        )
    lines.append("")
    lines.append("evaluation vectors J (d1 = grasp first):")
    for c, row in enumerate(result.membership):
        lines.append(f"  {table.labels[c]:<7} " + " ".join(f"{v:.3f}" for v in row) + f"  grade d{result.grades[c]}")
    ratios = difference_ratios(table.values, table.leaves)
    lines.append("")
    lines.append("difference ratios RP (Eq 31-33): " + "  ".join(f"{k} {v:.3f}" for k, v in ratios.items()))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        evaluator = load_evaluator(args)
        table = read_factor_table(args.table, evaluator.leaves)
        result = evaluator.evaluate(table.values)
    except (ModelError, SettingsError, FactorTableError, FrameError) as error:
        print(f"fce_evaluate: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    text = json.dumps(strict_json(json_report(result, table)), indent=1, allow_nan=False) if args.json \
        else text_report(result, table)
    try:
        print(text)
        sys.stdout.flush()
    except BrokenPipeError:  # e.g. piped into `head`: not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""fce_calibrate: judgements from labelled frames -> an evaluator parameter file, with a report.

    fce_calibrate DATA.json [DATA.json ...] --output evaluator_calibrated.yaml [--config evaluator.yaml]
                  [--objective auto|reference|outcomes|first_pick|both] [--scale saaty|continuous] [--max-ratio R]
                  [--regularisation L] [--range-quantile Q] [--min-frames N] [--folds K] [--bootstrap B]
                  [--seed S] [--report REPORT.json] [--note TEXT] [--json]

Reads data sets (calibration_data.py), fits the comparison matrices of every
subtree of the configured tree (improved FCE) and of the existing FCE's criteria
and schemes with its ranges (calibration.py), cross-validates over groups of
frames (calibration_run.py) and writes a ROS parameter file that evaluator_node
loads with --params-file and fce_evaluate with --config: the input's options and
tree, the new matrices (all passing the configured consistency rule) and a
header saying how it was made. Prints agreement before / after on the training
frames and on held-out frames, the weights before / after and the judgements
that moved most. Exit 0 ok; 2 bad data or options (one line on stderr, and
nothing is written).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from grasp_fce_evaluator.calibration import OBJECTIVES, SCALES, CalibrationError, CalibrationOptions
from grasp_fce_evaluator.calibration_data import DatasetError, read_dataset
from grasp_fce_evaluator.calibration_run import (
    METHODS,
    calibrate_parameters,
    cross_validate,
    difference,
    evaluators,
    moved,
    score_frames,
    summary,
    weight_table,
)
from grasp_fce_evaluator.cli import strict_json
from grasp_fce_evaluator.hierarchy import ModelError
from grasp_fce_evaluator.model_config import NODE_NAME, default_config_path, load_parameter_file
from grasp_fce_evaluator.settings import SettingsError

EXIT_BAD_INPUT = 2


def build_parser() -> argparse.ArgumentParser:
    d = CalibrationOptions()
    p = argparse.ArgumentParser(prog="fce_calibrate", description="Fit the FCE's judgements to labelled frames.")
    p.add_argument("data", nargs="+", help="calibration data set(s) (JSON, see docs/fce.md)")
    p.add_argument("--output", required=True, help="parameter file to write (e.g. config/evaluator_calibrated.yaml)")
    p.add_argument("--config", help="input parameter file: options, tree, prior judgements (default evaluator.yaml)")
    p.add_argument("--objective", choices=OBJECTIVES, default=d.objective)
    p.add_argument("--scale", choices=SCALES, default=d.scale, help="Saaty 1-9 judgements or continuous ratios")
    p.add_argument("--max-ratio", type=float, default=d.max_ratio, help="largest ratio between two siblings")
    p.add_argument("--regularisation", type=float, default=d.regularisation,
                   help="pull of the log-weights towards the input judgements")
    p.add_argument("--range-quantile", type=float, default=d.range_quantile,
                   help="existing FCE ranges: per-leaf quantile q and 1-q of the data (0 = min/max)")
    p.add_argument("--min-frames", type=int, default=d.min_frames, help="refuse fewer informative frames")
    p.add_argument("--folds", type=int, default=5, help="cross-validation folds over groups (0 = none)")
    p.add_argument("--bootstrap", type=int, default=2000, help="bootstrap resamples for the intervals")
    p.add_argument("--seed", type=int, default=0, help="seed of the folds and the bootstrap")
    p.add_argument("--report", help="also write the report as JSON to this file")
    p.add_argument("--note", default="", help="text added to the rationale of every judgement (e.g. the seeds)")
    p.add_argument("--json", action="store_true", help="last stdout line: the report as one JSON object")
    return p


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """{'model.e11.matrix': [...]} -> {'model': {'e11': {'matrix': [...]}}} (ROS parameter nesting)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = list(value) if isinstance(value, tuple) else value
    return out


class _PlainDumper(yaml.SafeDumper):
    """No anchors / aliases (&id001 / *id001) for repeated lists: parameter files refuse them."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def parameter_file_text(flat: Mapping[str, Any], header: Sequence[str]) -> str:
    """A ROS parameter file for evaluator_node (floats stay floats: rcl wants homogeneous arrays)."""
    body = yaml.dump({f"/{NODE_NAME}": {"ros__parameters": unflatten(flat)}}, Dumper=_PlainDumper, sort_keys=False,
                     default_flow_style=None, width=110, allow_unicode=False)
    return "".join(f"# {line}\n" for line in header) + body


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)   # mkstemp makes 0600; the file is a normal config file
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _pct(value: float | None) -> str:
    return "   -  " if value is None or (isinstance(value, float) and math.isnan(value)) else f"{100 * value:6.2f}"


def _interval(d: list[float] | None) -> str:
    if d is None:
        return "-"
    return f"{100 * d[0]:+6.2f} pp [{100 * d[1]:+6.2f}, {100 * d[2]:+6.2f}]"


def run(args: argparse.Namespace) -> dict[str, Any]:
    options = CalibrationOptions(args.objective, args.scale, args.max_ratio, args.regularisation,
                                 args.range_quantile, args.min_frames)
    config = Path(args.config) if args.config else default_config_path()
    flat = load_parameter_file(config)
    leaves = evaluators(flat)["improved"].leaves
    frames = [f for path in args.data for f in read_dataset(path, leaves)]
    calibrated = calibrate_parameters(frames, flat, options, args.note)
    before, after = evaluators(flat), evaluators(calibrated.flat)
    report: dict[str, Any] = {
        "objective": calibrated.objective, "scale": options.scale, "frames": len(frames),
        "groups": calibrated.groups, "data": [str(p) for p in args.data], "config": str(config),
        "options": {k: v for k, v in options.__dict__.items()},
        "training": {}, "held_out": None,
        "weights": {"before": weight_table(flat), "after": weight_table(calibrated.flat)},
        "moved": moved(flat, calibrated.flat),
        "consistency": {f"{m} {n}": r.as_dict() for m, fit in (("improved", calibrated.improved),
                                                               ("existing", calibrated.existing))
                        for n, r in fit.reports.items()},
    }
    for m in METHODS:
        b, a = score_frames(before[m], frames), score_frames(after[m], frames)
        report["training"][m] = {"before": summary(b), "after": summary(a),
                                 "after_minus_before": difference(a, b, args.bootstrap, args.seed)}
    if args.folds:
        cv = cross_validate(frames, flat, options, args.folds, args.seed)
        held: dict[str, Any] = {"folds": cv.folds}
        for m in METHODS:
            held[m] = {"before": summary(cv.before[m]), "after": summary(cv.after[m]),
                       "after_minus_before": difference(cv.after[m], cv.before[m], args.bootstrap, args.seed)}
        held["improved_minus_existing_after"] = difference(cv.after["improved"], cv.after["existing"],
                                                           args.bootstrap, args.seed)
        report["held_out"] = held
    def shown(path: Any) -> str:   # relative to the working directory when below it (reproducible header)
        try:
            return str(Path(path).resolve().relative_to(Path.cwd()))
        except ValueError:
            return str(path)

    header = [
        "Evaluator parameters with CALIBRATED judgements (fce_calibrate; docs/fce.md 'Calibration').",
        f"Input (options, tree, prior judgements): {shown(config)}",
        f"Data: {', '.join(shown(p) for p in args.data)} ({len(frames)} frames; groups "
        f"{', '.join(calibrated.groups)})",
        f"Objective {calibrated.objective}, scale {options.scale}, max ratio {options.max_ratio:g}, "
        f"regularisation {options.regularisation:g}, range quantile {options.range_quantile:g}.",
    ]
    if args.note:
        header.append(args.note)
    if report["held_out"]:
        h = report["held_out"]["improved"]
        header.append(f"Held-out ({len(report['held_out']['folds'])} folds over groups): improved AP "
                      f"{_pct(h['before']['ap']).strip()} % -> {_pct(h['after']['ap']).strip()} %, first-pick safety "
                      f"{_pct(h['before']['first_pick_safety']).strip()} % -> "
                      f"{_pct(h['after']['first_pick_safety']).strip()} %.")
    report["_text"] = parameter_file_text(calibrated.flat, header)
    return report


def print_report(report: Mapping[str, Any]) -> None:
    print(f"fce_calibrate: {report['frames']} frames, groups {', '.join(report['groups'])}; objective "
          f"{report['objective']}, scale {report['scale']}")
    print(f"\n{'':12s} {'method':9s} {'AP % before':>11s} {'after':>7s} {'tau before':>10s} {'after':>6s} "
          f"{'safe1 % before':>14s} {'after':>7s}   after - before (AP; 95 % paired bootstrap)")
    blocks = [("training", report["training"])]
    if report["held_out"]:
        blocks.append(("held-out", report["held_out"]))
    for label, block in blocks:
        for m in METHODS:
            r = block[m]
            tb, ta = r["before"]["tau"], r["after"]["tau"]
            print(f"{label:12s} {m:9s} {_pct(r['before']['ap']):>11s} {_pct(r['after']['ap']):>7s} "
                  f"{'-' if tb is None else f'{tb:.3f}':>10s} {'-' if ta is None else f'{ta:.3f}':>6s} "
                  f"{_pct(r['before']['first_pick_safety']):>14s} {_pct(r['after']['first_pick_safety']):>7s}   "
                  f"{_interval(r['after_minus_before']['ap'])}")
    if report["held_out"]:
        d = report["held_out"]["improved_minus_existing_after"]
        print(f"\nheld-out, both calibrated: improved - existing AP {_interval(d['ap'])}, first-pick safety "
              f"{_interval(d['first_pick_safety'])}  (folds: {', '.join(report['held_out']['folds'])})")
    print("\nglobal leaf weights before -> after:")
    wb, wa = report["weights"]["before"], report["weights"]["after"]
    for leaf in wb["improved"]:
        print(f"  {leaf:9s} improved {wb['improved'][leaf]:.3f} -> {wa['improved'][leaf]:.3f}   "
              f"existing {wb['existing'][leaf]:.3f} -> {wa['existing'][leaf]:.3f}")
    print("\njudgements that moved most (a_ij before -> after):")
    for m in report["moved"]:
        print(f"  {m['method']:9s} {m['subtree']:9s} {m['pair'][0]:>8s} : {m['pair'][1]:<8s} "
              f"{m['before']:7.3f} -> {m['after']:7.3f}")
    print("\nconsistency of the written matrices (rule as configured; baseline: Saaty CR):")
    for name, r in report["consistency"].items():
        print(f"  {name:22s} n={r['order']:<2d} CR {r['saaty_cr']:.4f} mu {r['mu']:.4f} "
              f"{'accepted' if r['accepted'] else 'REJECTED'}")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        report = run(args)
    except (DatasetError, CalibrationError, ModelError, SettingsError) as error:
        print(f"fce_calibrate: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    text = report.pop("_text")
    try:
        _write_atomic(Path(args.output), text)
        if args.report:
            _write_atomic(Path(args.report), json.dumps(strict_json(report), indent=1, allow_nan=False) + "\n")
    except OSError as error:
        print(f"fce_calibrate: error: cannot write {error.filename}: {error.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print_report(report)
    print(f"\nwrote {args.output}" + (f" and {args.report}" if args.report else ""))
    if args.json:
        print(json.dumps(strict_json(report), allow_nan=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())

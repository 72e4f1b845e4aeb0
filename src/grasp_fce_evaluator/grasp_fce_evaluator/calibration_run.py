"""One calibration run: fit both methods on labelled frames, write the judgements into a parameter set,
cross-validate over groups of frames, and measure agreement before and after.

`calibrate_parameters` turns frames + the input parameters (options, tree, hand-set
judgements) into new flat parameters whose matrices are the fitted judgements
(calibration.py) and whose baseline ranges are fitted from the same frames; the
result is validated by building an FceEvaluator from it, i.e. by exactly the
checks the node applies. `cross_validate` repeats the fit with each group of
frames held out and scores the held-out frames with the real evaluator (not
with the fitted linear score), so the figures are what the node would do.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grasp_fce_evaluator.ahp import eigenvector_weights
from grasp_fce_evaluator.calibration import (
    CalibrationError,
    CalibrationOptions,
    MethodFit,
    baseline_tree,
    check_enough,
    fit_data,
    fit_local_weights,
    fitted_ranges,
    improved_tree,
    moved_judgements,
    resolve_objective,
    snap_tree,
)
from grasp_fce_evaluator.calibration_data import LabelledFrame, check_contradictions
from grasp_fce_evaluator.consistency import check_consistency
from grasp_fce_evaluator.evaluator import FceEvaluator, baseline_desirability
from grasp_fce_evaluator.hierarchy import ModelError
from grasp_fce_evaluator.order_metrics import correct_count, first_pick_safe, kendall_tau, paired_bootstrap
from grasp_fce_evaluator.relative_factors import prepare_values
from grasp_fce_evaluator.settings import settings_from_mapping

METHODS = ("improved", "existing")


@dataclass
class Calibrated:
    """The new parameters and what went into them."""

    flat: dict[str, Any]
    objective: str
    improved: MethodFit
    existing: MethodFit
    frames: int
    groups: list[str]


def _as_list(matrix: np.ndarray) -> list[float]:
    """Row-major, 6 significant digits (a_ij a_ji stays within 1e-5 of 1 even for 1/1000)."""
    return [float(f"{float(x):.6g}") for x in np.asarray(matrix).ravel()]


def _prior_local(evaluator: FceEvaluator) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Local weights of the input judgements: improved subtrees and baseline criteria / schemes."""
    improved = {n: np.asarray(w) for n, w in evaluator.local_weights.items()}
    base = {"criteria": eigenvector_weights(evaluator.baseline.criteria_matrix)}
    base.update({c: eigenvector_weights(m) for c, (_, m, _) in evaluator.baseline.schemes.items()})
    return improved, base


def calibrate_parameters(frames: Sequence[LabelledFrame], flat: Mapping[str, Any],
                         options: CalibrationOptions, note: str = "") -> Calibrated:
    """Fit both methods on `frames`; return validated flat parameters (input options and tree kept)."""
    if not frames:
        raise CalibrationError("too few frames: the data set has none")
    check_contradictions(frames)
    objective = resolve_objective(options.objective, frames)
    check_enough(frames, objective, options.min_frames)
    settings = settings_from_mapping(flat)
    base = FceEvaluator.from_parameters(flat, settings)
    improved_ev = base.with_settings(settings.replace(method="improved_fce"))
    model = base.model
    prior_improved, prior_base = _prior_local(base)

    def check_improved(matrix: np.ndarray, name: str):
        return check_consistency(matrix, name, settings.sigma, settings.weight_method, settings.consistency_rule,
                                 settings.ri_table, settings.calibration_quantile, settings.calibration_samples,
                                 settings.calibration_seed)

    def check_baseline(matrix: np.ndarray, name: str):
        return check_consistency(matrix, f"baseline {name}", settings.sigma, "eigenvector", "saaty",
                                 settings.ri_table, settings.calibration_quantile, settings.calibration_samples,
                                 settings.calibration_seed)

    tree_i = improved_tree(model)
    fit_i = fit_local_weights(tree_i, fit_data(frames, improved_ev.leaf_desirability), objective,
                              prior_improved, options)
    snapped_i = snap_tree(tree_i, fit_i, options.scale, settings.weight_method, check_improved)

    def prepare(values: np.ndarray) -> np.ndarray:
        return prepare_values(values, model.leaves, settings.pose_difference, settings.pose_leaves)

    low, high = fitted_ranges(frames, prepare, options.range_quantile)

    def existing_features(values: np.ndarray) -> np.ndarray:
        return baseline_desirability(prepare(values), low, high, model.effects)

    tree_b = baseline_tree(base.baseline, model.leaves)
    fit_b = fit_local_weights(tree_b, fit_data(frames, existing_features), objective, prior_base, options)
    snapped_b = snap_tree(tree_b, fit_b, options.scale, "eigenvector", check_baseline)
    snapped_b.ranges = (low, high)

    groups = sorted({f.group for f in frames})
    why = (f"calibrated by fce_calibrate ({objective} objective, {options.scale} scale, {len(frames)} frames of "
           f"groups {', '.join(groups)}{'; ' + note if note else ''})")
    out = dict(flat)
    for name, matrix in snapped_i.matrices.items():
        out[f"model.{name}.matrix"] = _as_list(matrix)
        out[f"model.{name}.rationale"] = why
    out["baseline.criteria_matrix"] = _as_list(snapped_b.matrices["criteria"])
    out["baseline.criteria_rationale"] = why
    for c in base.baseline.criteria:
        out[f"baseline.{c}.matrix"] = _as_list(snapped_b.matrices[c])
        out[f"baseline.{c}.rationale"] = why
    out["baseline.range_low"] = [float(f"{v:.6g}") for v in low]
    out["baseline.range_high"] = [float(f"{v:.6g}") for v in high]
    # ranges rounded to 6 digits must still contain the data: widen by the rounding
    out["baseline.range_low"] = [min(r, float(v)) for r, v in zip(out["baseline.range_low"], low, strict=True)]
    out["baseline.range_high"] = [max(r, float(v)) for r, v in zip(out["baseline.range_high"], high, strict=True)]
    out["model.resolution"] = [float(v) for v in base.resolution]
    try:
        FceEvaluator.from_parameters(out, settings_from_mapping(out))
    except ModelError as error:   # a bug of ours if it happens: never write an invalid file
        raise CalibrationError(f"calibrated parameters do not validate: {error}") from error
    return Calibrated(out, objective, snapped_i, snapped_b, len(frames), groups)


@dataclass
class FrameScore:
    """One frame scored by one evaluator: CO (Eq 34), clusters, tau, first pick safe (None: no clean pick)."""

    correct: int | None
    clusters: int
    tau: float | None
    safe: bool | None


def score_frames(evaluator: FceEvaluator, frames: Sequence[LabelledFrame]) -> list[FrameScore]:
    out = []
    for f in frames:
        order = [int(r) for r in evaluator.evaluate(f.values).order]
        if f.reference is not None:
            co = correct_count(order, list(f.reference))
            tau = kendall_tau(order, list(f.reference))
        else:
            co, tau = None, None
        out.append(FrameScore(co, len(f.labels), tau, first_pick_safe(order, f.clean_rows)))
    return out


def summary(scores: Sequence[FrameScore]) -> dict[str, float | int | None]:
    """AP (Eq 35, pooled over the frames with a reference), mean tau, first-pick safety."""
    ref = [s for s in scores if s.correct is not None]
    safe = [s.safe for s in scores if s.safe is not None]
    return {
        "ap": sum(s.correct for s in ref) / sum(s.clusters for s in ref) if ref else None,
        "tau": float(np.mean([s.tau for s in ref])) if ref else None,
        "first_pick_safety": sum(safe) / len(safe) if safe else None,
        "frames": len(scores),
    }


def difference(a: Sequence[FrameScore], b: Sequence[FrameScore], resamples: int,
               seed: int) -> dict[str, list[float] | None]:
    """Paired bootstrap (frames resampled) of AP and first-pick safety, a - b: [difference, low, high]."""
    ref = [(x, y) for x, y in zip(a, b, strict=True) if x.correct is not None]
    out: dict[str, list[float] | None] = {"ap": None, "first_pick_safety": None}
    if ref:
        out["ap"] = list(paired_bootstrap([x.correct for x, _ in ref], [y.correct for _, y in ref],
                                          [x.clusters for x, _ in ref], resamples, seed))
    safe = [(x, y) for x, y in zip(a, b, strict=True) if x.safe is not None]
    if safe:
        out["first_pick_safety"] = list(paired_bootstrap([float(x.safe) for x, _ in safe],
                                                         [float(y.safe) for _, y in safe], [1.0] * len(safe),
                                                         resamples, seed))
    return out


def evaluators(flat: Mapping[str, Any]) -> dict[str, FceEvaluator]:
    """improved (grades 0, the configured ordering) and existing evaluators of one parameter set."""
    settings = settings_from_mapping(flat)
    base = FceEvaluator.from_parameters(flat, settings)
    return {"improved": base.with_settings(settings.replace(method="improved_fce", grades=0)),
            "existing": base.with_settings(settings.replace(method="existing_fce"))}


def folds_of(frames: Sequence[LabelledFrame], folds: int, seed: int) -> list[tuple[str, list[int]]]:
    """Held-out index sets: one per group (leave-one-group-out) when there are 2..`folds` groups, else
    `folds` sets of whole groups; with a single group, `folds` random sets of frames (said in the name)."""
    groups = sorted({f.group for f in frames})
    if len(groups) >= 2:
        if len(groups) <= folds:
            return [(g, [k for k, f in enumerate(frames) if f.group == g]) for g in groups]
        rng = np.random.default_rng(seed)
        shuffled = [groups[i] for i in rng.permutation(len(groups))]
        chunks = [shuffled[i::folds] for i in range(folds)]
        return [("+".join(sorted(c)), [k for k, f in enumerate(frames) if f.group in c]) for c in chunks]
    rng = np.random.default_rng(seed)
    idx = rng.permutation(len(frames))
    return [(f"frames fold {i + 1} (one group only)", sorted(int(k) for k in idx[i::folds])) for i in range(folds)]


@dataclass
class CrossValidation:
    """Held-out scores of every frame (each frame held out once), before and after, per method."""

    folds: list[str]
    before: dict[str, list[FrameScore]] = field(default_factory=dict)
    after: dict[str, list[FrameScore]] = field(default_factory=dict)
    held_out_frames: list[int] = field(default_factory=list)


def cross_validate(frames: Sequence[LabelledFrame], flat: Mapping[str, Any], options: CalibrationOptions,
                   folds: int = 5, seed: int = 0) -> CrossValidation:
    """Fit on all but one fold, score the fold with the real evaluators; every frame is held out once."""
    if folds < 2:
        raise CalibrationError(f"cross-validation needs at least 2 folds, got {folds}")
    plan = folds_of(frames, folds, seed)
    before = evaluators(flat)
    cv = CrossValidation([name for name, _ in plan], {m: [] for m in METHODS}, {m: [] for m in METHODS})
    train_options = CalibrationOptions(**{**options.__dict__, "min_frames": 1})
    for _name, held in plan:
        if not held:
            continue
        held_set = set(held)
        train = [f for k, f in enumerate(frames) if k not in held_set]
        test = [frames[k] for k in held]
        if not train:
            raise CalibrationError("cross-validation: a fold leaves no training frames")
        after = evaluators(calibrate_parameters(train, flat, train_options).flat)
        for m in METHODS:
            cv.before[m].extend(score_frames(before[m], test))
            cv.after[m].extend(score_frames(after[m], test))
        cv.held_out_frames.extend(held)
    return cv


def weight_table(flat: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """Global leaf weights of both methods of a parameter set."""
    ev = evaluators(flat)
    leaves = ev["improved"].leaves
    return {"improved": dict(zip(leaves, map(float, ev["improved"].leaf_weights), strict=True)),
            "existing": dict(zip(leaves, map(float, ev["existing"].baseline_leaf_weights), strict=True))}


def moved(before_flat: Mapping[str, Any], after_flat: Mapping[str, Any], top: int = 10) -> list[dict[str, Any]]:
    """The judgements that moved most, both methods (log ratio)."""
    out = []
    for method in METHODS:
        b, a = evaluators(before_flat)[method], evaluators(after_flat)[method]
        if method == "improved":
            children = {n: s.children for n, s in b.model.subtrees.items()}
            mb = {n: s.matrix for n, s in b.model.subtrees.items()}
            ma = {n: s.matrix for n, s in a.model.subtrees.items()}
        else:
            children = {"criteria": b.baseline.criteria, **{c: m for c, (m, _, _) in b.baseline.schemes.items()}}
            mb = {"criteria": b.baseline.criteria_matrix, **{c: x for c, (_, x, _) in b.baseline.schemes.items()}}
            ma = {"criteria": a.baseline.criteria_matrix, **{c: x for c, (_, x, _) in a.baseline.schemes.items()}}
        for node, i, j, x, y in moved_judgements(children, mb, ma, top):
            out.append({"method": method, "subtree": node, "pair": [i, j], "before": x, "after": y})
    out.sort(key=lambda m: -abs(np.log(m["after"] / m["before"])))
    return out[:top]

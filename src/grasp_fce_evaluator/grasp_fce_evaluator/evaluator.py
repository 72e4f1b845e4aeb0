"""The whole evaluation of one frame: improved FCE (article 2.2) or the existing FCE (2.1).

`FceEvaluator` is built once from settings and the configured models; building
validates every matrix and its consistency, so an evaluator that exists is valid
(the node swaps evaluators only when a new one could be built). `evaluate` is
then a pure function of one frame's absolute factor table (b clusters x L leaves).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grasp_fce_evaluator.ahp import eigenvector_weights, local_weights
from grasp_fce_evaluator.composition import evaluate_tree
from grasp_fce_evaluator.consistency import ConsistencyReport, check_consistency
from grasp_fce_evaluator.hierarchy import HierarchyModel, ModelError
from grasp_fce_evaluator.membership import grade_centres, grade_count, membership_rows
from grasp_fce_evaluator.model_config import BaselineModel, baseline_from_parameters, hierarchy_from_parameters
from grasp_fce_evaluator.ordering import expected_scores, max_membership_grades, total_order
from grasp_fce_evaluator.relative_factors import (
    default_resolution,
    desirability,
    prepare_values,
    relative_factor_set,
)
from grasp_fce_evaluator.settings import EvaluatorSettings


class FrameError(ValueError):
    """The factor table of a frame cannot be evaluated (shape, non-finite values)."""


def baseline_desirability(prepared: np.ndarray, low: np.ndarray, high: np.ndarray,
                          effects: np.ndarray) -> np.ndarray:
    """Existing FCE: absolute values mapped linearly to [0, 1] through the fixed ranges (clipped),
    reversed for negative effects; 1 = grasp first. Halved like Eq 4, so no range overflows."""
    mapped = (prepared / 2.0 - low / 2.0) / (high / 2.0 - low / 2.0)
    mapped = np.clip(mapped, 0.0, 1.0)
    return np.where(np.asarray(effects)[None, :] > 0, mapped, 1.0 - mapped)


def global_weights(model: HierarchyModel, local: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Eq 11-13: v_root = 1, v_child = v_parent * w_local(child); returns every factor's weight."""
    weights = {model.root: 1.0}
    for name in model.top_down():
        for child, w in zip(model.subtrees[name].children, local[name], strict=True):
            weights[child] = weights[name] * float(w)
    return weights


def baseline_weights(baseline: BaselineModel, leaves: Sequence[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Eq 2: w_Pi = sum_j w_Cj w_Pij with eigenvector weights (the classic three-layer AHP).

    Returns (leaf weights in leaf order, per-criterion contribution matrix rows for explanation).
    """
    w_c = eigenvector_weights(baseline.criteria_matrix)
    total = np.zeros(len(leaves))
    per_criterion = {}
    for w_cj, criterion in zip(w_c, baseline.criteria, strict=True):
        members, matrix, _ = baseline.schemes[criterion]
        w_p = eigenvector_weights(matrix)
        part = np.zeros(len(leaves))
        for member, w in zip(members, w_p, strict=True):
            part[leaves.index(member)] += w_cj * w
        per_criterion[criterion] = part
        total += part
    return total, per_criterion


@dataclass
class EvaluationResult:
    """Everything one frame's evaluation produced; indices refer to the input rows."""

    method: str
    ordering: str
    leaves: tuple[str, ...]
    relative: np.ndarray            # (b, L) Eq 4-5 values with effects
    degenerate: np.ndarray          # (L,) factors with max == min in this frame
    weights: dict[str, float]       # leaf -> global weight
    factor_weights: dict[str, float]  # every factor -> global weight (improved) or criteria (existing)
    consistency: list[ConsistencyReport]
    membership: np.ndarray          # (b, N) comprehensive evaluation vector J (Eq 17 / Eq 3)
    grades: np.ndarray              # (b,) Eq 18 grade, 1-based
    scores: np.ndarray              # (b,) expected desirability of J
    order: np.ndarray               # cluster indices, first grasp first
    contribution_names: list[str]
    contributions: np.ndarray       # (b, categories + leaves)
    explanations: list[str] = field(default_factory=list)

    @property
    def priorities(self) -> np.ndarray:
        """Priority of each input row (1 = grasp first)."""
        priority = np.empty(len(self.order), dtype=int)
        priority[self.order] = np.arange(1, len(self.order) + 1)
        return priority

    def to_json(self) -> dict[str, Any]:
        """The CLI's --json object (relative, weights, consistency, membership, order, ...)."""
        return {
            "method": self.method,
            "ordering": self.ordering,
            "leaves": list(self.leaves),
            "relative": [
                {leaf: float(v) for leaf, v in zip(self.leaves, row, strict=True)} for row in self.relative
            ],
            "degenerate_factors": [leaf for leaf, d in zip(self.leaves, self.degenerate, strict=True) if d],
            "weights": {leaf: float(w) for leaf, w in self.weights.items()},
            "factor_weights": {k: float(v) for k, v in self.factor_weights.items()},
            "consistency": {r.subtree: r.as_dict() for r in self.consistency},
            "membership": [[float(x) for x in row] for row in self.membership],
            "grades": [int(g) for g in self.grades],
            "scores": [float(s) for s in self.scores],
            "order": [int(i) for i in self.order],
            "priorities": [int(p) for p in self.priorities],
            "contributions": [
                {n: float(c) for n, c in zip(self.contribution_names, row, strict=True)}
                for row in self.contributions
            ],
            "explanations": list(self.explanations),
        }


class FceEvaluator:
    """Validated evaluator for one configuration (settings + tree + baseline)."""

    def __init__(self, settings: EvaluatorSettings, model: HierarchyModel, baseline: BaselineModel) -> None:
        self.settings = settings
        self.model = model
        self.baseline = baseline
        self.leaves = model.leaves
        # pose_leaves only matter in magnitude mode; a model without the article's leaves
        # must not need them set to run with the default (signed) mode
        unknown = [p for p in settings.pose_leaves if p not in model.leaves]
        if unknown and settings.pose_difference == "magnitude":
            raise ModelError(f"pose_leaves names {unknown[0]!r}, which is not a model leaf")
        self.local_weights = {
            name: local_weights(sub.matrix, settings.weight_method) for name, sub in model.subtrees.items()
        }
        self.consistency = [
            check_consistency(
                sub.matrix, name, settings.sigma, settings.weight_method, settings.consistency_rule,
                settings.ri_table, settings.calibration_quantile, settings.calibration_samples,
                settings.calibration_seed,
            )
            for name, sub in model.subtrees.items()
        ]
        self.baseline_consistency = [
            check_consistency(matrix, label, settings.sigma, "eigenvector", "saaty", settings.ri_table,
                              settings.calibration_quantile, settings.calibration_samples,
                              settings.calibration_seed)
            for label, matrix in [("baseline criteria", baseline.criteria_matrix)]
            + [(f"baseline {c}", m) for c, (_, m, _) in baseline.schemes.items()]
        ]
        failures = [r.failure_reason() for r in self.consistency + self.baseline_consistency if not r.accepted]
        if failures:
            raise ModelError("; ".join(failures))
        self.factor_weights = global_weights(model, self.local_weights)
        self.leaf_weights = np.array([self.factor_weights[leaf] for leaf in model.leaves])
        self.baseline_leaf_weights, self.baseline_parts = baseline_weights(baseline, model.leaves)
        self.category_masks = {
            c: np.array([model.category_of(leaf) == c for leaf in model.leaves]) for c in model.categories
        }
        self.resolution = model.resolution if model.resolution is not None else default_resolution(model.leaves)

    @classmethod
    def from_parameters(cls, flat: Mapping[str, Any], settings: EvaluatorSettings) -> FceEvaluator:
        """Build from flat parameter names (model.*, baseline.* and the options)."""
        model = hierarchy_from_parameters(flat, settings.reciprocal_tolerance)
        baseline = baseline_from_parameters(flat, model.leaves, settings.reciprocal_tolerance)
        return cls(settings, model, baseline)

    def with_settings(self, settings: EvaluatorSettings) -> FceEvaluator:
        """A new evaluator with other options and the same models (validates again)."""
        return FceEvaluator(settings, self.model, self.baseline)

    @property
    def all_consistency(self) -> list[ConsistencyReport]:
        if self.settings.method == "existing_fce":
            return self.baseline_consistency
        return self.consistency

    def check_frame(self, values: np.ndarray) -> np.ndarray:
        """Return values as a (b, L) float array or raise FrameError saying what is wrong."""
        array = np.asarray(values, dtype=float)
        if array.ndim != 2 or array.shape[1] != len(self.leaves):
            raise FrameError(f"factor table has shape {array.shape}; expected (clusters, {len(self.leaves)})")
        bad = np.argwhere(~np.isfinite(array))
        if bad.size:
            row, col = bad[0]
            raise FrameError(f"cluster row {row}: factor {self.leaves[col]} is {array[row, col]}")
        return array

    def leaf_desirability(self, values: np.ndarray) -> np.ndarray:
        """u per cluster and leaf in [0, 1] (1 = grasp first) as this method's membership grades it:
        Eq 4-5 effect-adjusted (improved) or the fixed ranges (existing). Under M(., +) with triangular
        membership the score is exactly u @ weights (docs/fce.md decisions 7-8): what calibration fits."""
        s = self.settings
        prepared = prepare_values(self.check_frame(values), self.leaves, s.pose_difference, s.pose_leaves)
        if s.method == "improved_fce":
            relative, _ = relative_factor_set(prepared, self.model.effects, s.degenerate_value, self.resolution)
            return desirability(relative, self.model.effects)
        return baseline_desirability(prepared, self.baseline.range_low, self.baseline.range_high, self.model.effects)

    def evaluate(self, values: np.ndarray) -> EvaluationResult:
        """Rank the b clusters of one frame (rows of `values`, columns in model leaf order)."""
        s = self.settings
        values = self.check_frame(values)
        b = values.shape[0]
        if b == 0:
            raise FrameError("frame has no clusters")
        prepared = prepare_values(values, self.leaves, s.pose_difference, s.pose_leaves)
        relative, degenerate = relative_factor_set(prepared, self.model.effects, s.degenerate_value, self.resolution)
        n_grades = grade_count(s.grades, b)
        if s.method == "improved_fce":
            u = desirability(relative, self.model.effects)
            rows = membership_rows(u, n_grades, s.membership, s.gaussian_spread)
            j_all = evaluate_tree(self.model, self.local_weights, rows, s.operator, ~degenerate)
            j = j_all[self.model.root]
            weights = self.leaf_weights
            parts = {c: weights * m for c, m in self.category_masks.items()}
            factor_weights = self.factor_weights
        else:
            u = baseline_desirability(prepared, self.baseline.range_low, self.baseline.range_high,
                                      self.model.effects)
            rows = membership_rows(u, n_grades, s.membership, s.gaussian_spread)
            weights = self.baseline_leaf_weights
            j = np.einsum("l,bln->bn", weights, rows)  # Eq 3: S = w . R
            parts = self.baseline_parts
            w_c = eigenvector_weights(self.baseline.criteria_matrix)
            factor_weights = dict(zip(self.baseline.criteria, map(float, w_c), strict=True))
        if not np.all(np.isfinite(j)):   # never rank (or publish) on a NaN score
            raise FrameError("evaluation gave a non-finite membership (factor values too large to compare?); "
                             "frame refused")
        ordering = s.ordering
        order = total_order(j, ordering)
        scores = expected_scores(j)
        leaf_value = rows @ grade_centres(n_grades)  # expected desirability of each leaf row
        leaf_contrib = weights[None, :] * leaf_value
        category_contrib = np.stack([(leaf_contrib * (p / np.where(weights > 0, weights, 1.0))[None, :]).sum(axis=1)
                                     for p in parts.values()], axis=1)
        names = list(parts) + list(self.leaves)
        contributions = np.concatenate([category_contrib, leaf_contrib], axis=1)
        result = EvaluationResult(
            method=s.method,
            ordering=ordering,
            leaves=self.leaves,
            relative=relative,
            degenerate=degenerate,
            weights={leaf: float(w) for leaf, w in zip(self.leaves, weights, strict=True)},
            factor_weights=factor_weights,
            consistency=self.all_consistency,
            membership=j,
            grades=max_membership_grades(j),
            scores=scores,
            order=order,
            contribution_names=names,
            contributions=contributions,
        )
        result.explanations = explain(result, leaf_contrib, s.explanation_leaves)
        return result


def explain(result: EvaluationResult, leaf_contrib: np.ndarray, top: int = 3) -> list[str]:
    """One line per cluster: score, grade, and the leaves that lifted or lowered it most
    relative to the frame's average cluster (that difference is why it ranks where it does)."""
    b = leaf_contrib.shape[0]
    priorities = result.priorities
    deviation = leaf_contrib - leaf_contrib.mean(axis=0, keepdims=True)
    lines = []
    for c in range(b):
        head = f"#{priorities[c]} score {result.scores[c]:.3f} grade d{result.grades[c]}"
        if b == 1:
            lines.append(head + ": only cluster in the frame")
            continue
        ranked = np.argsort(-deviation[c])
        pro = [f"{result.leaves[i]} {deviation[c, i]:+.3f}" for i in ranked[:top] if deviation[c, i] > 1e-9]
        con = [f"{result.leaves[i]} {deviation[c, i]:+.3f}" for i in ranked[::-1][:top] if deviation[c, i] < -1e-9]
        lines.append(f"{head}; for: {', '.join(pro) or 'none'}; against: {', '.join(con) or 'none'}")
    return lines

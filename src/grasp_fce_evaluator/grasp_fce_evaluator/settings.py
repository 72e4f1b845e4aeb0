"""The evaluator's tunable options: one table shared by the node (parameter
declarations with descriptions and ranges) and the CLI (YAML keys, options),
so the node's parameter names and the configuration file's keys are identical.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from grasp_fce_common.param_spec import ParamError, ParamSpec
from grasp_fce_evaluator.ahp import WEIGHT_METHODS
from grasp_fce_evaluator.composition import OPERATORS
from grasp_fce_evaluator.consistency import CONSISTENCY_RULES, RANDOM_INDEX_TABLES
from grasp_fce_evaluator.membership import MEMBERSHIP_FUNCTIONS
from grasp_fce_evaluator.ordering import ORDERING_RULES
from grasp_fce_evaluator.relative_factors import POSE_DIFFERENCE_MODES

METHODS = ("improved_fce", "existing_fce")


class SettingsError(ValueError):
    """An option has a value outside its choices or range."""


def _option(name: str, default: Any, description: str, choices: tuple[str, ...] | None = None,
            low: float | None = None, high: float | None = None) -> ParamSpec:
    """One evaluator option as the shared ParamSpec (choices before the range, as the table reads)."""
    return ParamSpec(name, default, description, low, high, tuple(choices) if choices else None)


def check_option(spec: ParamSpec, value: Any) -> Any:
    """The option's value in its type, or SettingsError with the reason."""
    try:
        return spec.coerce(value)
    except ParamError as error:
        raise SettingsError(str(error)) from None


OPTION_SPECS: tuple[ParamSpec, ...] = (
    _option("method", "improved_fce", "improved_fce (relative hierarchy factor set, article 2.2) or "
               "existing_fce (flat AHP on absolute values, article 2.1)", METHODS),
    _option("sigma", 0.5, "spread of the comparison perturbations of Eq 7, used by the article's "
               "and the calibrated consistency thresholds", low=0.01, high=2.0),
    _option("operator", "weighted_average", "fuzzy composition operator of Eq 15-17: weighted_average "
               "M(.,+), min_max M(and,or), product_max M(.,or), min_bounded_sum M(and,bounded sum)", OPERATORS),
    _option("membership", "triangular", "leaf membership function over the grades", MEMBERSHIP_FUNCTIONS),
    _option("gaussian_spread", 0.5, "width of the gaussian membership in grade steps", low=0.1, high=2.0),
    _option("grades", 0, "number of priority grades N; 0 = the number of clusters in the frame",
               low=0, high=100),
    _option("ordering", "expected_grade", "total-order rule: expected_grade, max_membership (Eq 18 with "
               "tie-break) or assignment (needs grades = 0)", ORDERING_RULES),
    _option("weight_method", "geometric_mean", "local AHP weights: geometric_mean (Eq 9-10) or eigenvector",
               WEIGHT_METHODS),
    _option("consistency_rule", "all", "which consistency check refuses a matrix: all, saaty, article, "
               "calibrated (all three are always reported)", CONSISTENCY_RULES),
    _option("ri_table", "saaty1980", "random index table for Saaty's CR", tuple(RANDOM_INDEX_TABLES)),
    _option("calibration_quantile", 0.9, "quantile of the real CI distribution used as the calibrated "
               "critical value", low=0.5, high=0.999),
    # high bound: the Monte Carlo runs in the parameter callback (the executor thread); 50000 samples
    # take about 1 s for the four matrix orders, 200000 took 4 s with the node deaf (issue 12)
    _option("calibration_samples", 20000, "Monte-Carlo matrices for the calibrated critical value "
               "(at most 50000: computed in the parameter callback, about 1 s at the maximum)",
               low=1000, high=50000),
    _option("calibration_seed", 20220311, "seed of the calibration Monte Carlo", low=0, high=2**31 - 1),
    _option("reciprocal_tolerance", 0.001, "tolerance of |a_ij a_ji - 1| for configured matrices",
               low=1e-9, high=0.1),
    _option("degenerate_value", 0.5, "normalised value e' given to a factor with max == min in a frame",
               low=0.0, high=1.0),
    _option("pose_difference", "signed", "pose-change leaves as signed differences (article) or magnitudes",
               POSE_DIFFERENCE_MODES),
    _option("pose_leaves", ["x211", "y211", "z211", "theta211"], "leaves that are pose differences"),
    _option("explanation_leaves", 3, "how many deciding leaves the explanation text names", low=1, high=16),
    _option("model_file", "", "YAML file with model.* and baseline.* keys replacing those of the "
               "parameters; empty = use the parameters"),
)
OPTION_BY_NAME = {spec.name: spec for spec in OPTION_SPECS}


@dataclass(frozen=True)
class EvaluatorSettings:
    """Validated option values (see OPTION_SPECS for meaning and ranges)."""

    method: str = "improved_fce"
    sigma: float = 0.5
    operator: str = "weighted_average"
    membership: str = "triangular"
    gaussian_spread: float = 0.5
    grades: int = 0
    ordering: str = "expected_grade"
    weight_method: str = "geometric_mean"
    consistency_rule: str = "all"
    ri_table: str = "saaty1980"
    calibration_quantile: float = 0.9
    calibration_samples: int = 20000
    calibration_seed: int = 20220311
    reciprocal_tolerance: float = 0.001
    degenerate_value: float = 0.5
    pose_difference: str = "signed"
    pose_leaves: tuple[str, ...] = ("x211", "y211", "z211", "theta211")
    explanation_leaves: int = 3
    model_file: str = ""

    def replace(self, **changes: Any) -> EvaluatorSettings:
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return settings_from_mapping(values)


def settings_from_mapping(values: Mapping[str, Any]) -> EvaluatorSettings:
    """Validate options from a flat mapping (unknown keys ignored; missing ones default)."""
    checked = {}
    for spec in OPTION_SPECS:
        if spec.name in values:
            checked[spec.name] = check_option(spec, values[spec.name])
    settings = EvaluatorSettings(**checked)
    if settings.ordering == "assignment" and settings.grades != 0:
        raise SettingsError("ordering = assignment needs grades = 0 (one grade per cluster)")
    return settings

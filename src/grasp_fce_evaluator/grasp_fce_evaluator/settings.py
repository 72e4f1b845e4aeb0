"""The evaluator's tunable options: one table shared by the node (parameter
declarations with descriptions and ranges) and the CLI (YAML keys, options),
so the node's parameter names and the configuration file's keys are identical.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from grasp_fce_evaluator.ahp import WEIGHT_METHODS
from grasp_fce_evaluator.composition import OPERATORS
from grasp_fce_evaluator.consistency import CONSISTENCY_RULES, RANDOM_INDEX_TABLES
from grasp_fce_evaluator.membership import MEMBERSHIP_FUNCTIONS
from grasp_fce_evaluator.ordering import ORDERING_RULES
from grasp_fce_evaluator.relative_factors import POSE_DIFFERENCE_MODES

METHODS = ("improved_fce", "existing_fce")


class SettingsError(ValueError):
    """An option has a value outside its choices or range."""


@dataclass(frozen=True)
class OptionSpec:
    """One option: name, default, description and its admissible values."""

    name: str
    default: Any
    description: str
    choices: tuple[str, ...] | None = None
    low: float | None = None
    high: float | None = None

    def check(self, value: Any) -> Any:
        """Return the value converted to the option's type, or raise SettingsError with the reason."""
        default = self.default
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise SettingsError(f"{self.name} must be true or false, not {value!r}")
            return value
        if isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise SettingsError(f"{self.name} must be an integer, not {value!r}")
        elif isinstance(default, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise SettingsError(f"{self.name} must be a number, not {value!r}")
            value = float(value)
            if value != value:
                raise SettingsError(f"{self.name} must not be NaN")
        elif isinstance(default, str):
            if not isinstance(value, str):
                raise SettingsError(f"{self.name} must be a string, not {value!r}")
        elif isinstance(default, (list, tuple)):
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                raise SettingsError(f"{self.name} must be a list of strings, not {value!r}")
            value = tuple(value)
        if self.choices is not None and value not in self.choices:
            raise SettingsError(f"{self.name} = {value!r} is not one of {list(self.choices)}")
        if self.low is not None and value < self.low:
            raise SettingsError(f"{self.name} = {value!r} is below its minimum {self.low}")
        if self.high is not None and value > self.high:
            raise SettingsError(f"{self.name} = {value!r} is above its maximum {self.high}")
        return value


OPTION_SPECS: tuple[OptionSpec, ...] = (
    OptionSpec("method", "improved_fce", "improved_fce (relative hierarchy factor set, article 2.2) or "
               "existing_fce (flat AHP on absolute values, article 2.1)", METHODS),
    OptionSpec("sigma", 0.5, "spread of the comparison perturbations of Eq 7, used by the article's "
               "and the calibrated consistency thresholds", low=0.01, high=2.0),
    OptionSpec("operator", "weighted_average", "fuzzy composition operator of Eq 15-17: weighted_average "
               "M(.,+), min_max M(and,or), product_max M(.,or), min_bounded_sum M(and,bounded sum)", OPERATORS),
    OptionSpec("membership", "triangular", "leaf membership function over the grades", MEMBERSHIP_FUNCTIONS),
    OptionSpec("gaussian_spread", 0.5, "width of the gaussian membership in grade steps", low=0.1, high=2.0),
    OptionSpec("grades", 0, "number of priority grades N; 0 = the number of clusters in the frame",
               low=0, high=100),
    OptionSpec("ordering", "expected_grade", "total-order rule: expected_grade, max_membership (Eq 18 with "
               "tie-break) or assignment (needs grades = 0)", ORDERING_RULES),
    OptionSpec("weight_method", "geometric_mean", "local AHP weights: geometric_mean (Eq 9-10) or eigenvector",
               WEIGHT_METHODS),
    OptionSpec("consistency_rule", "all", "which consistency check refuses a matrix: all, saaty, article, "
               "calibrated (all three are always reported)", CONSISTENCY_RULES),
    OptionSpec("ri_table", "saaty1980", "random index table for Saaty's CR", tuple(RANDOM_INDEX_TABLES)),
    OptionSpec("calibration_quantile", 0.9, "quantile of the real CI distribution used as the calibrated "
               "critical value", low=0.5, high=0.999),
    OptionSpec("calibration_samples", 20000, "Monte-Carlo matrices for the calibrated critical value",
               low=1000, high=200000),
    OptionSpec("calibration_seed", 20220311, "seed of the calibration Monte Carlo", low=0, high=2**31 - 1),
    OptionSpec("reciprocal_tolerance", 0.001, "tolerance of |a_ij a_ji - 1| for configured matrices",
               low=1e-9, high=0.1),
    OptionSpec("degenerate_value", 0.5, "normalised value e' given to a factor with max == min in a frame",
               low=0.0, high=1.0),
    OptionSpec("pose_difference", "signed", "pose-change leaves as signed differences (article) or magnitudes",
               POSE_DIFFERENCE_MODES),
    OptionSpec("pose_leaves", ["x211", "y211", "z211", "theta211"], "leaves that are pose differences"),
    OptionSpec("explanation_leaves", 3, "how many deciding leaves the explanation text names", low=1, high=16),
    OptionSpec("model_file", "", "YAML file with model.* and baseline.* keys replacing those of the "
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
            checked[spec.name] = spec.check(values[spec.name])
    settings = EvaluatorSettings(**checked)
    if settings.ordering == "assignment" and settings.grades != 0:
        raise SettingsError("ordering = assignment needs grades = 0 (one grade per cluster)")
    return settings

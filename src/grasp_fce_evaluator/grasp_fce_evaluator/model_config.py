"""Model definition from configuration: flat parameter names shared by the ROS
parameter file, the node's declared parameters and the CLI.

Keys (all under the node's ros__parameters):
  model.root                     string        root factor name
  model.leaves                   string[]      leaf order (the factor order of the messages)
  model.effects                  integer[]     +1 / -1 per leaf (Eq 5's PN)
  model.resolution               double[]      optional: per leaf, a span over the frame at or below it is
                                               "equal" in Eq 4 (default relative_factors.DEFAULT_RESOLUTION)
  model.subtrees                 string[]      internal factors, each with:
  model.<name>.children          string[]      children in matrix order
  model.<name>.matrix            double[]      comparison matrix, row-major
  model.<name>.rationale         string        why these judgements
  baseline.criteria              string[]      criteria layer of the existing FCE
  baseline.criteria_matrix       double[]      row-major
  baseline.criteria_rationale    string
  baseline.<criterion>.leaves    string[]      scheme factors compared under that criterion
  baseline.<criterion>.matrix    double[]
  baseline.<criterion>.rationale string
  baseline.range_low / range_high double[]     fixed "experience" range per leaf (leaf order)
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from grasp_fce_common.parameter_file import ParameterFileError, find_config, load_yaml, node_parameters
from grasp_fce_evaluator.ahp import ComparisonMatrixError, validate_comparison_matrix
from grasp_fce_evaluator.hierarchy import HierarchyModel, ModelError, build_hierarchy

NODE_NAME = "evaluator_node"
LEAF_ALIASES = {"t211": "theta211"}


@dataclass(frozen=True)
class BaselineModel:
    """The existing FCE's flat target-criteria-scheme AHP and absolute-value ranges."""

    criteria: tuple[str, ...]
    criteria_matrix: np.ndarray
    criteria_rationale: str
    schemes: dict[str, tuple[tuple[str, ...], np.ndarray, str]]
    range_low: np.ndarray
    range_high: np.ndarray


def _require(flat: Mapping[str, Any], key: str, kind: type, what: str) -> Any:
    if key not in flat:
        raise ModelError(f"missing key {key!r} ({what})")
    value = flat[key]
    if kind is list:
        if not isinstance(value, (list, tuple)) or len(value) == 0:
            raise ModelError(f"key {key!r} must be a non-empty list ({what}), got {value!r}")
        return list(value)
    if not isinstance(value, kind):
        raise ModelError(f"key {key!r} must be a {kind.__name__} ({what}), got {value!r}")
    return value


def _strings(flat: Mapping[str, Any], key: str, what: str) -> list[str]:
    values = _require(flat, key, list, what)
    if not all(isinstance(v, str) and v for v in values):
        raise ModelError(f"key {key!r} must list names (strings), got {values!r}")
    return [str(v) for v in values]


def _numbers(flat: Mapping[str, Any], key: str, what: str) -> list[float]:
    values = _require(flat, key, list, what)
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise ModelError(f"key {key!r} must hold numbers, got {values!r}")
    return [float(v) for v in values]


def hierarchy_from_parameters(flat: Mapping[str, Any], reciprocal_tolerance: float = 1e-3) -> HierarchyModel:
    """Build and validate the improved FCE's tree from model.* keys."""
    root = _require(flat, "model.root", str, "root factor name")
    leaves = _strings(flat, "model.leaves", "leaf order")
    effects = _numbers(flat, "model.effects", "+1/-1 per leaf")
    names = _strings(flat, "model.subtrees", "internal factors")
    subtrees = {}
    for name in names:
        children = _strings(flat, f"model.{name}.children", f"children of {name}")
        matrix = _numbers(flat, f"model.{name}.matrix", f"comparison matrix of {name}")
        rationale = flat.get(f"model.{name}.rationale", "")
        if name in subtrees:
            raise ModelError(f"subtree {name!r} is listed twice in model.subtrees")
        subtrees[name] = (children, matrix, str(rationale))
    resolution = _numbers(flat, "model.resolution", "Eq 4 resolution per leaf") if "model.resolution" in flat \
        else None
    try:
        return build_hierarchy(root, leaves, effects, subtrees, reciprocal_tolerance, resolution)
    except ComparisonMatrixError as error:
        raise ModelError(str(error)) from error


def baseline_from_parameters(
    flat: Mapping[str, Any], leaves: tuple[str, ...], reciprocal_tolerance: float = 1e-3
) -> BaselineModel:
    """Build and validate the existing FCE's flat AHP and ranges from baseline.* keys."""
    criteria = _strings(flat, "baseline.criteria", "criteria layer")
    try:
        criteria_matrix = validate_comparison_matrix(
            _numbers(flat, "baseline.criteria_matrix", "criteria comparison matrix"),
            subtree="baseline criteria", children=criteria, reciprocal_tolerance=reciprocal_tolerance,
        )
        schemes = {}
        covered: set[str] = set()
        for criterion in criteria:
            members = _strings(flat, f"baseline.{criterion}.leaves", f"scheme factors of {criterion}")
            unknown = [m for m in members if m not in leaves]
            if unknown:
                raise ModelError(f"baseline.{criterion}.leaves names {unknown[0]!r}, which is not a model leaf")
            matrix = validate_comparison_matrix(
                _numbers(flat, f"baseline.{criterion}.matrix", f"scheme matrix of {criterion}"),
                subtree=f"baseline {criterion}", children=members, reciprocal_tolerance=reciprocal_tolerance,
            )
            schemes[criterion] = (tuple(members), matrix, str(flat.get(f"baseline.{criterion}.rationale", "")))
            covered.update(members)
    except ComparisonMatrixError as error:
        raise ModelError(str(error)) from error
    missing = [leaf for leaf in leaves if leaf not in covered]
    if missing:
        raise ModelError(f"leaf {missing[0]!r} is under no baseline criterion (baseline.<criterion>.leaves)")
    low = np.asarray(_numbers(flat, "baseline.range_low", "lower range per leaf"))
    high = np.asarray(_numbers(flat, "baseline.range_high", "upper range per leaf"))
    for key, arr in (("baseline.range_low", low), ("baseline.range_high", high)):
        if arr.size != len(leaves):
            raise ModelError(f"key {key!r} has {arr.size} values for {len(leaves)} leaves")
    bad = np.flatnonzero(~(high > low))
    if bad.size:
        leaf = leaves[bad[0]]
        raise ModelError(f"baseline range of leaf {leaf!r} is empty: low {low[bad[0]]:g} >= high {high[bad[0]]:g}")
    return BaselineModel(
        tuple(criteria), criteria_matrix, str(flat.get("baseline.criteria_rationale", "")), schemes, low, high
    )


def model_parameter_names(flat: Mapping[str, Any]) -> list[str]:
    """Every model.* / baseline.* key present, for declaring them on a node."""
    return sorted(k for k in flat if k.startswith(("model.", "baseline.")))


def node_parameters_from_yaml(document: Any, node_name: str = NODE_NAME, where: str = "<document>") -> dict[str, Any]:
    """Flat ros__parameters of `node_name` from a parsed parameter file, or a bare model file.

    The section rule is grasp_fce_common.parameter_file's (rcl's): `/**`, `/evaluator_node`,
    `/**/evaluator_node`, ... in file order, later overriding earlier.
    """
    try:
        found = node_parameters(document, node_name, where=where, allow_bare=True)
    except ParameterFileError as error:
        raise ModelError(str(error)) from None
    if not found.sections:
        raise ModelError(f"{where}: no section for {node_name} ('/{node_name}: ros__parameters:' or '/**:')")
    return found.values


def load_parameter_file(path: str | os.PathLike[str], node_name: str = NODE_NAME) -> dict[str, Any]:
    """Read a ROS parameter file (or a bare model file), bounded and without aliases; ModelError on any problem."""
    try:
        document = load_yaml(path)
    except ParameterFileError as error:
        raise ModelError(f"configuration {error}") from None
    return node_parameters_from_yaml(document or {}, node_name, where=str(path))


def default_config_path() -> Path:
    """config/evaluator.yaml of this checkout ($GRASP_FCE_ROOT) or of the installed package (find_config)."""
    found = find_config("evaluator.yaml", "grasp_fce_evaluator")
    if found is None:
        raise ModelError("no configuration found: set GRASP_FCE_ROOT or pass --config")
    return found


def canonical_leaf_name(name: str) -> str:
    """Accept the spelling of paper_table1.json (t211) for theta211."""
    return LEAF_ALIASES.get(name, name)

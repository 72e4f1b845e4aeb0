"""Shared fixtures of the evaluator's pure tests: the shipped configuration and the article's Table 1."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from grasp_fce_common.parameter_file import find_config
from grasp_fce_evaluator.evaluator import FceEvaluator
from grasp_fce_evaluator.model_config import load_parameter_file
from grasp_fce_evaluator.settings import settings_from_mapping

CONFIG = find_config("evaluator.yaml", "grasp_fce_evaluator")
PAPER_TABLE1 = Path(__file__).resolve().parent / "data" / "paper_table1.json"  # the article's Table 1
TABLE1 = PAPER_TABLE1


@pytest.fixture(scope="session")
def flat_config() -> dict:
    return load_parameter_file(CONFIG)


@pytest.fixture(scope="session")
def evaluator(flat_config) -> FceEvaluator:
    return FceEvaluator.from_parameters(flat_config, settings_from_mapping(flat_config))


@pytest.fixture(scope="session")
def table1() -> dict:
    if not TABLE1.is_file():
        pytest.skip("paper_table1.json not available")
    document = json.loads(TABLE1.read_text())
    order = [("theta211" if k == "t211" else k) for k in document["factor_order"]]
    absolute = np.array([[c["absolute"][k] for k in document["factor_order"]] for c in document["clusters"]])
    relative = np.array([[c["relative"][k] for k in document["factor_order"]] for c in document["clusters"]])
    return {"leaves": order, "absolute": absolute, "relative": relative, "path": TABLE1}

"""AHP weights and Saaty's CR against AHPy (independent implementation); matrix validation."""

from __future__ import annotations

import itertools

import ahpy
import numpy as np
import pytest

from grasp_fce_evaluator.ahp import (
    ComparisonMatrixError,
    eigenvector_weights,
    geometric_mean_weights,
    saaty_consistency_index,
    validate_comparison_matrix,
)
from grasp_fce_evaluator.consistency import random_index

AHPY_TABLE = {"saaty": "saaty2005", "dd": "donegan_dodd"}


def random_reciprocal(n: int, rng: np.random.Generator) -> np.ndarray:
    scale = np.array([1, 2, 3, 4, 5, 6, 7, 8, 9, 1 / 2, 1 / 3, 1 / 4, 1 / 5, 1 / 6, 1 / 7, 1 / 8, 1 / 9])
    a = np.ones((n, n))
    for i, j in itertools.combinations(range(n), 2):
        a[i, j] = rng.choice(scale)
        a[j, i] = 1 / a[i, j]
    return a


def ahpy_compare(a: np.ndarray, table: str) -> ahpy.Compare:
    names = [f"f{i}" for i in range(len(a))]
    comparisons = {(names[i], names[j]): a[i, j] for i, j in itertools.combinations(range(len(a)), 2)}
    return ahpy.Compare("m", comparisons, precision=10, random_index=table, iterations=1000, tolerance=1e-12)


def configured_matrices(flat_config) -> list[np.ndarray]:
    out = []
    for name in flat_config["model.subtrees"]:
        n = len(flat_config[f"model.{name}.children"])
        out.append(np.array(flat_config[f"model.{name}.matrix"]).reshape(n, n))
    return out


@pytest.mark.parametrize("table", ["saaty", "dd"])
def test_weights_and_cr_agree_with_ahpy(flat_config, table):
    rng = np.random.default_rng(42)
    randoms = [random_reciprocal(n, rng) for n in (3, 4, 5, 6, 7, 9) for _ in range(3)]
    matrices = configured_matrices(flat_config) + randoms
    for a in matrices:
        if len(a) < 2:
            continue
        reference = ahpy_compare(a, table)
        ours = eigenvector_weights(a)
        theirs = np.array([reference.local_weights[f"f{i}"] for i in range(len(a))])
        assert np.allclose(ours, theirs, atol=1e-6)
        if len(a) >= 3:
            cr = saaty_consistency_index(a) / random_index(len(a), AHPY_TABLE[table])
            assert cr == pytest.approx(reference.consistency_ratio, abs=1e-6)


def test_geometric_mean_equals_eigenvector_on_consistent_matrices():
    w = np.array([0.5, 0.3, 0.15, 0.05])
    a = w[:, None] / w[None, :]
    assert np.allclose(geometric_mean_weights(a), w)
    assert np.allclose(eigenvector_weights(a), w)
    assert saaty_consistency_index(a) == pytest.approx(0.0, abs=1e-12)


def test_geometric_mean_is_eq_9_10():
    a = np.array([[1, 3, 5], [1 / 3, 1, 2], [1 / 5, 1 / 2, 1]])
    raw = np.prod(a, axis=1) ** (1 / 3)
    assert np.allclose(geometric_mean_weights(a), raw / raw.sum())


@pytest.mark.parametrize(
    ("matrix", "match"),
    [
        ([1.0, 2.0, 0.5], "3 entries but its 2 children"),
        ([1.0, -2.0, -0.5, 1.0], "not positive"),
        ([1.0, 2.0, 0.4, 1.0], "not reciprocal"),
        ([2.0, 2.0, 0.5, 1.0], "diagonal"),
        ([1.0, float("nan"), 1.0, 1.0], "non-finite"),
    ],
)
def test_validation_names_the_problem(matrix, match):
    with pytest.raises(ComparisonMatrixError, match=match) as error:
        validate_comparison_matrix(matrix, subtree="e11", children=("a", "b"))
    assert "'e11'" in str(error.value)

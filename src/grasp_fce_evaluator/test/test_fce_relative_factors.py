"""Eq 4-5 against the article's Table 1, the degenerate rule, unit invariance and permutation equivariance."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_fce_evaluator.relative_factors import desirability, prepare_values, relative_factor_set

ROUNDED_DIRECTION = ("x210", "y210", "z210")


def test_published_relative_values_reproduced(evaluator, table1):
    assert table1["leaves"] == list(evaluator.leaves)
    relative, degenerate = relative_factor_set(table1["absolute"], evaluator.model.effects)
    assert not degenerate.any()
    for j, leaf in enumerate(table1["leaves"]):
        tolerance = 0.04 if leaf in ROUNDED_DIRECTION else 0.0015
        error = np.abs(relative[:, j] - table1["relative"][:, j]).max()
        assert error <= tolerance, f"{leaf}: {error}"


def test_effect_vector_matches_article(flat_config):
    effects = flat_config["model.effects"]
    assert effects == [1, 1, 1, 1, -1, -1, -1, -1, 1, -1, -1, -1, -1, -1, -1, -1]


def test_relative_values_bounded_and_signed(evaluator, table1):
    relative, _ = relative_factor_set(table1["absolute"], evaluator.model.effects)
    positive = evaluator.model.effects > 0
    assert np.all(relative[:, positive] >= 0) and np.all(relative[:, positive] <= 1)
    assert np.all(relative[:, ~positive] <= 0) and np.all(relative[:, ~positive] >= -1)
    u = desirability(relative, evaluator.model.effects)
    assert np.all((u >= 0) & (u <= 1))


def test_degenerate_factor_gets_neutral_value_and_cannot_change_order(evaluator, table1):
    values = table1["absolute"].copy()
    values[:, 3] = 61.0  # all clusters equally occluded
    rel, degenerate = relative_factor_set(values, evaluator.model.effects, degenerate_value=0.5)
    assert degenerate[3] and degenerate.sum() == 1
    assert np.allclose(rel[:, 3], 0.5)
    for operator in ("weighted_average", "min_max", "product_max", "min_bounded_sum"):
        orders = []
        for neutral in (0.0, 0.5, 1.0):
            ev = evaluator.with_settings(evaluator.settings.replace(operator=operator, degenerate_value=neutral))
            orders.append(ev.evaluate(values).order.tolist())
        assert orders[0] == orders[1] == orders[2], operator


def test_single_cluster_is_all_degenerate(evaluator, table1):
    result = evaluator.evaluate(table1["absolute"][:1])
    assert result.degenerate.all()
    assert result.order.tolist() == [0]
    assert result.membership.shape == (1, 1)


@pytest.mark.parametrize("column", [0, 5, 12, 15])
@pytest.mark.parametrize(("scale", "offset"), [(0.001, 0.0), (1.0, 250.0), (3.7, -12.0)])
def test_relative_method_invariant_to_unit_change_baseline_not(evaluator, table1, column, scale, offset):
    values = table1["absolute"]
    changed = values.copy()
    changed[:, column] = scale * changed[:, column] + offset
    before, after = evaluator.evaluate(values), evaluator.evaluate(changed)
    assert np.allclose(before.relative, after.relative, atol=1e-12)
    assert np.allclose(before.membership, after.membership, atol=1e-12)
    assert before.order.tolist() == after.order.tolist()
    existing = evaluator.with_settings(evaluator.settings.replace(method="existing_fce"))
    base_before, base_after = existing.evaluate(values), existing.evaluate(changed)
    assert not np.allclose(base_before.membership, base_after.membership, atol=1e-6)


def test_permutation_permutes_output_only(evaluator, table1):
    rng = np.random.default_rng(3)
    values = table1["absolute"]
    for method in ("improved_fce", "existing_fce"):
        ev = evaluator.with_settings(evaluator.settings.replace(method=method))
        base = ev.evaluate(values)
        for _ in range(5):
            perm = rng.permutation(len(values))
            out = ev.evaluate(values[perm])
            assert np.allclose(out.relative, base.relative[perm])
            assert np.allclose(out.membership, base.membership[perm])
            assert np.allclose(out.scores, base.scores[perm])
            assert np.array_equal(out.priorities, base.priorities[perm])
            assert out.explanations == [base.explanations[i] for i in perm]


def test_magnitude_option_for_pose_differences(evaluator, table1):
    values = prepare_values(table1["absolute"], evaluator.leaves, "magnitude", evaluator.settings.pose_leaves)
    j = evaluator.leaves.index("x211")
    assert np.allclose(values[:, j], np.abs(table1["absolute"][:, j]))
    assert np.allclose(values[:, 0], table1["absolute"][:, 0])
    ev = evaluator.with_settings(evaluator.settings.replace(pose_difference="magnitude"))
    rel = ev.evaluate(table1["absolute"]).relative
    # |x211| = 65.73 is the smallest magnitude (cluster 4): least pose change -> 0 with the negative effect
    assert rel[3, j] == pytest.approx(0.0)

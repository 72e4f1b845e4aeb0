"""Whole-frame evaluation: operators, ordering rules, explanations, baseline, bad frames."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_fce_evaluator.composition import compose
from grasp_fce_evaluator.evaluator import FrameError
from grasp_fce_evaluator.membership import grade_centres, membership_rows
from grasp_fce_evaluator.ordering import total_order


def test_triangular_membership_is_partition_reproducing_u():
    u = np.linspace(0, 1, 23)[None, :]
    for n in (2, 3, 5, 8):
        rows = membership_rows(u, n, "triangular")
        assert np.allclose(rows.sum(-1), 1.0)
        assert np.allclose(rows @ grade_centres(n), u)
    g = membership_rows(u, 5, "gaussian")
    assert np.allclose(g.sum(-1), 1.0)
    assert np.all(np.diff(g @ grade_centres(5)) > 0)  # monotone in u


def test_classic_operators_by_hand():
    w = np.array([0.6, 0.4])
    rows = np.array([[[0.2, 0.8], [0.7, 0.3]]])
    assert np.allclose(compose(w, rows, "weighted_average"), [[0.4, 0.6]])
    mm = np.array([max(min(0.6, 0.2), min(0.4, 0.7)), max(min(0.6, 0.8), min(0.4, 0.3))])
    assert np.allclose(compose(w, rows, "min_max"), [mm / mm.sum()])
    pm = np.array([max(0.12, 0.28), max(0.48, 0.12)])
    assert np.allclose(compose(w, rows, "product_max"), [pm / pm.sum()])
    bs = np.array([min(1, 0.2 + 0.4), min(1, 0.6 + 0.3)])
    assert np.allclose(compose(w, rows, "min_bounded_sum"), [bs / bs.sum()])


@pytest.mark.parametrize("operator", ["weighted_average", "min_max", "product_max", "min_bounded_sum"])
@pytest.mark.parametrize("ordering", ["expected_grade", "max_membership", "assignment"])
def test_every_combination_gives_a_total_order(evaluator, table1, operator, ordering):
    ev = evaluator.with_settings(evaluator.settings.replace(operator=operator, ordering=ordering))
    result = ev.evaluate(table1["absolute"])
    assert sorted(result.order.tolist()) == [0, 1, 2, 3, 4]
    assert sorted(result.priorities.tolist()) == [1, 2, 3, 4, 5]
    assert np.allclose(result.membership.sum(axis=1), 1.0)


def test_max_membership_rule_can_conflict_and_total_order_resolves_it(evaluator, table1):
    result = evaluator.evaluate(table1["absolute"])
    # with the shipped model two clusters of Table 1 share grade d1 (Eq 18 alone is not an order)
    assert len(set(result.grades.tolist())) < len(result.grades)
    ev = evaluator.with_settings(evaluator.settings.replace(ordering="max_membership"))
    r = ev.evaluate(table1["absolute"])
    grades_in_order = r.grades[r.order]
    assert np.all(np.diff(grades_in_order) >= 0)


def test_assignment_maximises_total_membership():
    rng = np.random.default_rng(0)
    j = rng.dirichlet(np.ones(4), size=4)
    order = total_order(j, "assignment")
    best = max(
        sum(j[c, k] for k, c in enumerate(p)) for p in __import__("itertools").permutations(range(4))
    )
    assert sum(j[c, k] for k, c in enumerate(order)) == pytest.approx(best)


def test_expected_grade_order_follows_scores(evaluator, table1):
    result = evaluator.evaluate(table1["absolute"])
    assert np.all(np.diff(result.scores[result.order]) <= 0)
    identical = np.vstack([table1["absolute"][0], table1["absolute"][0], table1["absolute"][1]])
    r = evaluator.evaluate(identical)
    assert r.order.tolist()[:2] == [0, 1]  # equal clusters: input order, still unique priorities


def test_contributions_sum_to_score_for_weighted_average(evaluator, table1):
    result = evaluator.evaluate(table1["absolute"])
    names = result.contribution_names
    cats = [names.index(c) for c in ("e11", "e12", "e13", "e14")]
    leaves = [names.index(leaf) for leaf in result.leaves]
    assert np.allclose(result.contributions[:, cats].sum(1), result.scores)
    assert np.allclose(result.contributions[:, leaves].sum(1), result.scores)
    # triangular membership: leaf contribution = global weight x desirability
    u = np.where(evaluator.model.effects > 0, result.relative, 1 + result.relative)
    assert np.allclose(result.contributions[:, leaves], u * evaluator.leaf_weights)
    assert all(line.startswith(f"#{p} ") for line, p in zip(result.explanations, result.priorities, strict=True))


def test_existing_fce_uses_absolute_ranges_and_eq2_weights(evaluator, table1):
    ev = evaluator.with_settings(evaluator.settings.replace(method="existing_fce"))
    result = ev.evaluate(table1["absolute"])
    weights = np.array(list(result.weights.values()))
    assert weights.sum() == pytest.approx(1.0)
    # the flattened baseline shares the improved model's judgements -> the same leaf weights (eigenvector)
    improved_eig = evaluator.with_settings(evaluator.settings.replace(weight_method="eigenvector"))
    assert np.allclose(weights, improved_eig.leaf_weights, atol=2e-3)
    base = ev.baseline
    mapped = np.clip((table1["absolute"] - base.range_low) / (base.range_high - base.range_low), 0, 1)
    u = np.where(ev.model.effects > 0, mapped, 1 - mapped)
    assert np.allclose(result.scores, u @ weights)
    assert result.consistency[0].subtree == "baseline criteria"
    assert all(r.rule == "saaty" for r in result.consistency)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda v: v.__setitem__((1, 4), np.nan), "cluster row 1: factor e25 is nan"),
        (lambda v: v.__setitem__((0, 0), np.inf), "cluster row 0: factor e21 is inf"),
    ],
)
def test_non_finite_frames_refused(evaluator, table1, mutate, match):
    values = table1["absolute"].copy()
    mutate(values)
    with pytest.raises(FrameError, match=match):
        evaluator.evaluate(values)


def test_wrong_shapes_refused(evaluator, table1):
    with pytest.raises(FrameError, match="expected"):
        evaluator.evaluate(table1["absolute"][:, :15])
    with pytest.raises(FrameError, match="no clusters"):
        evaluator.evaluate(np.zeros((0, 16)))


@pytest.mark.parametrize("grades", [2, 3, 7])
def test_fixed_number_of_grades(evaluator, table1, grades):
    """grades = N gives J over N grades; the triangular partition reproduces u exactly, so under
    M(., +) the score (and with it the expected-grade order) does not depend on N."""
    default = evaluator.evaluate(table1["absolute"])
    ev = evaluator.with_settings(evaluator.settings.replace(grades=grades))
    result = ev.evaluate(table1["absolute"])
    assert result.membership.shape == (5, grades)
    assert np.allclose(result.membership.sum(axis=1), 1.0)
    assert np.allclose(result.scores, default.scores)
    assert result.order.tolist() == default.order.tolist()
    assert np.all((result.grades >= 1) & (result.grades <= grades))


def test_gaussian_membership_through_the_evaluator(evaluator, table1):
    ev = evaluator.with_settings(evaluator.settings.replace(membership="gaussian", gaussian_spread=0.5))
    result = ev.evaluate(table1["absolute"])
    assert np.allclose(result.membership.sum(axis=1), 1.0)
    assert not np.allclose(result.membership, evaluator.evaluate(table1["absolute"]).membership)
    assert sorted(result.priorities.tolist()) == [1, 2, 3, 4, 5]


def test_assignment_needs_one_grade_per_cluster(evaluator):
    from grasp_fce_evaluator.settings import SettingsError

    with pytest.raises(SettingsError, match="assignment needs grades = 0"):
        evaluator.settings.replace(ordering="assignment", grades=3)

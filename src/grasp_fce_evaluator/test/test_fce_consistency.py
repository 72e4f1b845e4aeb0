"""The three consistency checks: METHOD.md's reference table, quadrature vs Monte Carlo, calibration."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_fce_evaluator.ahp import article_consistency_index, local_weights
from grasp_fce_evaluator.consistency import (
    article_threshold,
    calibrated_threshold,
    check_consistency,
    expected_mu,
    monte_carlo_expected_mu,
    perturbation_density,
    random_index,
    sample_perturbation_matrices,
    variance_mu,
)
from grasp_fce_evaluator.evaluator import FceEvaluator
from grasp_fce_evaluator.hierarchy import ModelError
from grasp_fce_evaluator.settings import settings_from_mapping

# METHOD.md 2.3: sigma -> (E(mu), threshold n=3, n=5, n=9)
REFERENCE = {
    0.1: (0.00433, 0.00859, 0.00666, 0.00556),
    0.2: (0.01532, 0.02969, 0.02319, 0.01946),
    0.3: (0.03099, 0.05898, 0.04632, 0.03907),
    0.5: (0.07198, 0.13335, 0.10559, 0.08969),
    1.0: (0.20638, 0.36747, 0.29461, 0.25288),
}


@pytest.mark.parametrize("sigma", sorted(REFERENCE))
def test_reference_table(sigma):
    e, t3, t5, t9 = REFERENCE[sigma]
    assert expected_mu(sigma) == pytest.approx(e, abs=6e-6)
    assert article_threshold(3, sigma) == pytest.approx(t3, abs=6e-6)
    assert article_threshold(5, sigma) == pytest.approx(t5, abs=6e-6)
    assert article_threshold(9, sigma) == pytest.approx(t9, abs=6e-6)


@pytest.mark.parametrize("sigma", [0.1, 0.25, 0.5, 1.0])
def test_quadrature_agrees_with_monte_carlo(sigma):
    assert monte_carlo_expected_mu(sigma, samples=400000, seed=11) == pytest.approx(expected_mu(sigma), rel=0.01)


def test_density_integrates_to_one_and_is_mirrored():
    from scipy import integrate

    sigma = 0.4
    lower, _ = integrate.quad(perturbation_density, 0.0, 1.0, args=(sigma,))
    upper, _ = integrate.quad(perturbation_density, 1.0, np.inf, args=(sigma,))
    assert lower == pytest.approx(0.5, abs=1e-6) and upper == pytest.approx(0.5, abs=1e-6)
    assert perturbation_density(-1.0, sigma) == 0.0


def test_variance_of_free_mu_matches_simulation():
    """D(mu) is the variance of mu computed with the TRUE weights (all n(n-1)/2 terms free)."""
    n, sigma = 5, 0.5
    rng = np.random.default_rng(5)
    f = sample_perturbation_matrices(n, sigma, 40000, rng)
    true_w = np.full((len(f), n), 1.0 / n)
    mu = article_consistency_index(f, true_w)
    assert mu.mean() == pytest.approx(expected_mu(sigma), rel=0.02)
    assert mu.var() == pytest.approx(variance_mu(n, sigma), rel=0.05)


@pytest.mark.parametrize("n", [3, 4, 5, 7])
def test_calibrated_threshold_is_the_real_quantile_and_article_is_lenient(n):
    sigma = 0.5
    cal = calibrated_threshold(n, sigma, "geometric_mean", 0.9, 20000, 1)
    rng = np.random.default_rng(99)  # fresh sample, not the calibration's
    f = sample_perturbation_matrices(n, sigma, 20000, rng)
    mu = article_consistency_index(f, local_weights(f, "geometric_mean"))
    assert np.mean(mu <= cal) == pytest.approx(0.9, abs=0.01)
    # the article's bound accepts far more than the intended 90 %
    assert np.mean(mu <= article_threshold(n, sigma)) > 0.96
    assert cal < article_threshold(n, sigma)


def test_calibration_is_seeded_and_cached():
    a = calibrated_threshold(4, 0.3, "eigenvector", 0.9, 5000, 3)
    b = calibrated_threshold(4, 0.3, "eigenvector", 0.9, 5000, 3)
    assert a == b
    assert calibrated_threshold.cache_info().hits >= 1


def test_saaty_cr_of_known_matrix():
    # lambda_max of this matrix is 3.0536 -> CI 0.0268, CR = 0.0268 / 0.58 (Saaty 1980) = 0.0462
    a = np.array([[1, 3, 5], [1 / 3, 1, 2], [1 / 5, 1 / 2, 1]], dtype=float)
    report = check_consistency(a, "x", sigma=0.5)
    assert report.saaty_ci == pytest.approx((np.linalg.eigvals(a).real.max() - 3) / 2)
    assert report.saaty_cr == pytest.approx(report.saaty_ci / random_index(3))
    assert report.saaty_ok


INCONSISTENT = [1.0, 9.0, 0.2, 0.111111, 1.0, 7.0, 5.0, 0.142857, 1.0]


def test_inconsistent_matrix_rejected_with_subtree_order_index_threshold(flat_config):
    flat = dict(flat_config)
    flat["model.e11.matrix"] = INCONSISTENT
    with pytest.raises(ModelError) as error:
        FceEvaluator.from_parameters(flat, settings_from_mapping(flat))
    message = str(error.value)
    assert "'e11'" in message and "order 3" in message
    assert "CR =" in message and ">= 0.1" in message
    assert "E(mu)+1.29 sqrt(D(mu))" in message and "calibrated critical value" in message


@pytest.mark.parametrize("rule", ["saaty", "article", "calibrated"])
def test_each_rule_alone_can_reject(flat_config, rule):
    flat = dict(flat_config)
    flat["model.e11.matrix"] = INCONSISTENT
    flat["consistency_rule"] = rule
    with pytest.raises(ModelError, match="e11"):
        FceEvaluator.from_parameters(flat, settings_from_mapping(flat))


def test_small_sigma_makes_defaults_inconsistent(flat_config):
    """The article's and the calibrated thresholds shrink with sigma; e12's mild inconsistency fails at 0.05."""
    flat = dict(flat_config)
    flat["sigma"] = 0.05
    with pytest.raises(ModelError, match="e12"):
        FceEvaluator.from_parameters(flat, settings_from_mapping(flat))


def test_default_matrices_pass_all_three_checks(evaluator):
    assert evaluator.settings.consistency_rule == "all"
    for report in evaluator.consistency + evaluator.baseline_consistency:
        assert report.saaty_ok and report.article_ok and report.calibrated_ok, report.subtree

"""Consistency of a comparison matrix, three ways (article section 2.2.3 (2); METHOD.md 2.3).

1. Saaty: CR = CI / RI(n) < 0.1 with a published random-index table.
2. The article: mu <= E(mu) + 1.29 sqrt(D(mu)) (Eq 7-8), E(mu) by quadrature of the
   perturbation density of Eq 7, D(mu) = Var(eps + 1/eps - 2) / (2 n (n - 1)).
   The text prints "1.29 D(mu)"; 1.29 is the one-sided 90 % normal quantile, so it
   multiplies the standard deviation: we use sqrt(D(mu)).
3. Calibrated: the article's threshold assumes mu is the mean of n(n-1)/2 free
   perturbation terms, but mu measured against the FITTED weights absorbs n-1 of
   them, so its real distribution sits lower (mean about (n-2)/n E(mu)) and the
   article's bound accepts ~99 % instead of 90 % of matrices perturbed at sigma.
   The calibrated critical value is the Monte-Carlo quantile of the real statistic
   (the same mu, the same weight method) for A = W o F with F drawn from Eq 7; W
   cancels (A is similar to F), so only n, sigma, the weight method and the quantile
   matter. Seeded and cached.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import integrate, stats

from grasp_fce_evaluator.ahp import article_consistency_index, local_weights, saaty_consistency_index

# Random index tables RI(n), n = 1.. (index 0 = n 1).
RANDOM_INDEX_TABLES: dict[str, tuple[float, ...]] = {
    # Saaty, The Analytic Hierarchy Process (1980), the classic table.
    "saaty1980": (0.0, 0.0, 0.58, 0.90, 1.12, 1.24, 1.32, 1.41, 1.45, 1.49, 1.51, 1.48, 1.56, 1.57, 1.59),
    # Saaty, Theory and Applications of the ANP (2005), p. 31 (AHPy's "saaty").
    "saaty2005": (0.0, 0.0, 0.52, 0.89, 1.11, 1.25, 1.35, 1.40, 1.45, 1.49, 1.52, 1.54, 1.56, 1.58, 1.59),
    # Donegan & Dodd, Math. Comput. Modelling 15(10), 1991 (AHPy's default "dd"), n <= 15.
    "donegan_dodd": (
        0.0, 0.0, 0.4914, 0.8286, 1.0591, 1.1797, 1.2519, 1.3171, 1.3733, 1.4055,
        1.4213, 1.4497, 1.4643, 1.4822, 1.4969,
    ),
}
SAATY_CR_LIMIT = 0.1
ARTICLE_QUANTILE_FACTOR = 1.29  # one-sided 90 % quantile of the standard normal
CONSISTENCY_RULES = ("all", "saaty", "article", "calibrated")


def random_index(n: int, table: str = "saaty1980") -> float:
    """RI(n) from a published table; raises for an order beyond the table."""
    values = RANDOM_INDEX_TABLES[table]
    if n < 1 or n > len(values):
        raise ValueError(f"random index table {table!r} covers n = 1..{len(values)}, not {n}")
    return values[n - 1]


def _perturbation_density_upper(x: float, sigma: float) -> float:
    """Eq 7 for x >= 1: 1/(sqrt(2 pi) sigma) exp(-(x-1)^2 / (2 sigma^2)) (mass 1/2)."""
    return float(np.exp(-((x - 1.0) ** 2) / (2.0 * sigma * sigma)) / (np.sqrt(2.0 * np.pi) * sigma))


def perturbation_density(x: float, sigma: float) -> float:
    """Eq 7, the density of one perturbation eps_ij: half-normal above 1, mirrored through 1/x."""
    if x <= 0.0:
        return 0.0
    if x <= 1.0:
        return _perturbation_density_upper(1.0 / x, sigma) / (x * x)
    return _perturbation_density_upper(x, sigma)


@lru_cache(maxsize=256)
def expected_mu(sigma: float) -> float:
    """Eq 8: E(mu) = int_1^inf (x + 1/x - 2) f(x) dx, independent of the order n."""
    value, _ = integrate.quad(
        lambda x: (x + 1.0 / x - 2.0) * _perturbation_density_upper(x, sigma), 1.0, np.inf, limit=200
    )
    return float(value)


@lru_cache(maxsize=256)
def term_variance(sigma: float) -> float:
    """Var(t) of one pair term t = eps + 1/eps - 2 (t is the same for eps and 1/eps).

    E[t^k] = 2 int_1^inf (x + 1/x - 2)^k f(x) dx because f puts mass 1/2 above 1.
    """
    m1 = 2.0 * expected_mu(sigma)
    m2, _ = integrate.quad(
        lambda x: 2.0 * (x + 1.0 / x - 2.0) ** 2 * _perturbation_density_upper(x, sigma), 1.0, np.inf, limit=200
    )
    return float(m2 - m1 * m1)


def variance_mu(n: int, sigma: float) -> float:
    """D(mu) = Var(t) / (2 n (n - 1)): mu is the mean of n(n-1)/2 independent t/2."""
    if n < 2:
        return 0.0
    return term_variance(sigma) / (2.0 * n * (n - 1))


def article_threshold(n: int, sigma: float) -> float:
    """The article's consistency satisfaction value E(mu) + 1.29 sqrt(D(mu))."""
    return expected_mu(sigma) + ARTICLE_QUANTILE_FACTOR * float(np.sqrt(variance_mu(n, sigma)))


def sample_perturbations(sigma: float, size: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Draw eps from Eq 7: 1 + |N(0, sigma)| or its reciprocal, each with probability 1/2."""
    upper = 1.0 + np.abs(rng.normal(0.0, sigma, size))
    return np.where(rng.random(size) < 0.5, upper, 1.0 / upper)


def sample_perturbation_matrices(n: int, sigma: float, samples: int, rng: np.random.Generator) -> np.ndarray:
    """Random reciprocal matrices F (samples, n, n) with i.i.d. upper entries from Eq 7."""
    f = np.ones((samples, n, n))
    iu = np.triu_indices(n, 1)
    eps = sample_perturbations(sigma, (samples, len(iu[0])), rng)
    f[:, iu[0], iu[1]] = eps
    f[:, iu[1], iu[0]] = 1.0 / eps
    return f


@lru_cache(maxsize=256)
def calibrated_threshold(
    n: int,
    sigma: float,
    weight_method: str = "geometric_mean",
    quantile: float = 0.9,
    samples: int = 20000,
    seed: int = 20220311,
) -> float:
    """Monte-Carlo `quantile` of the real consistency index of A = W o F (cached, seeded).

    The statistic is the article's mu measured against the weights of `weight_method`,
    i.e. exactly what `check_consistency` compares with the threshold.
    """
    if n < 3:
        return 0.0  # n <= 2: every reciprocal matrix is consistent, mu == 0
    rng = np.random.default_rng(seed + 1009 * n)
    f = sample_perturbation_matrices(n, sigma, samples, rng)
    mu = article_consistency_index(f, local_weights(f, weight_method))
    return float(np.quantile(mu, quantile))


def monte_carlo_expected_mu(sigma: float, samples: int = 200000, seed: int = 7) -> float:
    """Monte-Carlo E(mu) straight from Eq 7 samples: mean of (eps - 1) over eps and 1/eps pairs."""
    rng = np.random.default_rng(seed)
    eps = sample_perturbations(sigma, (samples,), rng)
    return float(np.mean(eps + 1.0 / eps - 2.0) / 2.0)


@dataclass(frozen=True)
class ConsistencyReport:
    """Every index and threshold of one comparison matrix, and which rule decided."""

    subtree: str
    order: int
    lambda_max: float
    saaty_ci: float
    random_index: float
    saaty_cr: float
    saaty_limit: float
    mu: float
    expected_mu: float
    article_threshold: float
    calibrated_threshold: float
    sigma: float
    rule: str
    saaty_ok: bool
    article_ok: bool
    calibrated_ok: bool

    @property
    def accepted(self) -> bool:
        if self.rule == "all":
            return self.saaty_ok and self.article_ok and self.calibrated_ok
        return {"saaty": self.saaty_ok, "article": self.article_ok, "calibrated": self.calibrated_ok}[self.rule]

    def failure_reason(self) -> str:
        """Human-readable reason naming subtree, order, index and threshold; '' when accepted."""
        parts = []
        if not self.saaty_ok and self.rule in ("all", "saaty") and self.random_index != self.random_index:
            parts.append(f"Saaty CR needs RI({self.order}), beyond the random index table (n <= 15); split the "
                         "subtree or use consistency_rule article / calibrated")
        elif not self.saaty_ok and self.rule in ("all", "saaty"):
            parts.append(
                f"Saaty CR = {self.saaty_cr:.4f} >= {self.saaty_limit:g} "
                f"(CI {self.saaty_ci:.4f}, RI {self.random_index:g})"
            )
        if not self.article_ok and self.rule in ("all", "article"):
            parts.append(
                f"article mu = {self.mu:.4f} > E(mu)+1.29 sqrt(D(mu)) = {self.article_threshold:.4f} "
                f"(sigma {self.sigma:g})"
            )
        if not self.calibrated_ok and self.rule in ("all", "calibrated"):
            parts.append(
                f"mu = {self.mu:.4f} > calibrated critical value {self.calibrated_threshold:.4f} "
                f"(sigma {self.sigma:g})"
            )
        if not parts:
            return ""
        return f"subtree {self.subtree!r} (order {self.order}) is inconsistent: " + "; ".join(parts)

    def as_dict(self) -> dict[str, float | int | str | bool]:
        return {
            "order": self.order,
            "lambda_max": self.lambda_max,
            "saaty_ci": self.saaty_ci,
            "random_index": self.random_index,
            "saaty_cr": self.saaty_cr,
            "saaty_limit": self.saaty_limit,
            "saaty_ok": self.saaty_ok,
            "mu": self.mu,
            "expected_mu": self.expected_mu,
            "article_threshold": self.article_threshold,
            "article_ok": self.article_ok,
            "calibrated_threshold": self.calibrated_threshold,
            "calibrated_ok": self.calibrated_ok,
            "sigma": self.sigma,
            "rule": self.rule,
            "accepted": self.accepted,
        }


def check_consistency(
    matrix: np.ndarray,
    subtree: str,
    sigma: float,
    weight_method: str = "geometric_mean",
    rule: str = "all",
    ri_table: str = "saaty1980",
    calibration_quantile: float = 0.9,
    calibration_samples: int = 20000,
    calibration_seed: int = 20220311,
) -> ConsistencyReport:
    """Compute all three consistency checks of one matrix; `rule` says which decide acceptance."""
    if rule not in CONSISTENCY_RULES:
        raise ValueError(f"unknown consistency rule {rule!r}; expected one of {CONSISTENCY_RULES}")
    n = matrix.shape[0]
    lam = float(np.linalg.eigvals(matrix).real.max()) if n else 0.0
    ci = saaty_consistency_index(matrix)
    beyond_table = n > len(RANDOM_INDEX_TABLES[ri_table])
    # Saaty's CR is undefined beyond the published RI table (n <= 15): that check fails, with the reason
    ri = float("nan") if beyond_table else random_index(n, ri_table)
    cr = float("nan") if beyond_table else (ci / ri if ri > 0 else 0.0)
    mu = float(article_consistency_index(matrix, local_weights(matrix, weight_method)))
    if n < 3:
        mu = 0.0  # exactly consistent; avoid round-off from configured decimals
    art = article_threshold(n, sigma)
    cal = calibrated_threshold(
        n, float(sigma), weight_method, calibration_quantile, calibration_samples, calibration_seed
    )
    return ConsistencyReport(
        subtree=subtree,
        order=n,
        lambda_max=lam,
        saaty_ci=ci,
        random_index=ri,
        saaty_cr=cr,
        saaty_limit=SAATY_CR_LIMIT,
        mu=mu,
        expected_mu=expected_mu(sigma),
        article_threshold=art,
        calibrated_threshold=cal,
        sigma=float(sigma),
        rule=rule,
        saaty_ok=bool(n < 3 or (not beyond_table and cr < SAATY_CR_LIMIT)),
        article_ok=bool(mu <= art),
        calibrated_ok=bool(n < 3 or mu <= cal),
    )


def normal_quantile(p: float) -> float:
    """Standard normal quantile (1.2816 for 0.9; the article rounds to 1.29)."""
    return float(stats.norm.ppf(p))

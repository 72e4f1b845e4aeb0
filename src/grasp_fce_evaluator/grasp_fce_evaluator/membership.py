"""Leaf membership over the priority grades d1..dN (article section 2.2.4; its function is not given).

The article only says each leaf's membership row r (length N, sum 1) comes from
the relative values. We grade the effect-adjusted desirability u in [0, 1]
(1 = grasp first) against N grade centres c_k = 1 - (k-1)/(N-1) (d1 at u = 1):
- "triangular": the standard fuzzy partition of unity; it reproduces u exactly
  as sum_k r_k c_k, so the expected grade of a leaf is its relative value.
- "gaussian": r_k proportional to exp(-(u - c_k)^2 / (2 s^2)), s = spread / (N-1),
  a smoother alternative.
N is either the number of clusters of the frame (grades = 0, the article's D) or fixed.
"""

from __future__ import annotations

import numpy as np

MEMBERSHIP_FUNCTIONS = ("triangular", "gaussian")


def grade_count(configured: int, clusters: int) -> int:
    """N: the configured number of grades, or the number of clusters when configured <= 0."""
    return max(int(configured), 1) if configured > 0 else max(clusters, 1)


def grade_centres(n_grades: int) -> np.ndarray:
    """Desirability of each grade: d1 -> 1, dN -> 0 (a single grade -> 1)."""
    if n_grades == 1:
        return np.ones(1)
    return 1.0 - np.arange(n_grades) / (n_grades - 1)


def membership_rows(
    desirability: np.ndarray, n_grades: int, function: str = "triangular", gaussian_spread: float = 0.5
) -> np.ndarray:
    """Membership of every (cluster, leaf) in every grade: (b, L) -> (b, L, N), rows sum to 1."""
    u = np.clip(np.asarray(desirability, dtype=float), 0.0, 1.0)
    if n_grades == 1:
        return np.ones((*u.shape, 1))
    centres = grade_centres(n_grades)
    step = 1.0 / (n_grades - 1)
    distance = np.abs(u[..., None] - centres)
    if function == "triangular":
        rows = np.clip(1.0 - distance / step, 0.0, 1.0)
    elif function == "gaussian":
        s = gaussian_spread * step
        rows = np.exp(-0.5 * (distance / s) ** 2)
    else:
        raise ValueError(f"unknown membership function {function!r}; expected one of {MEMBERSHIP_FUNCTIONS}")
    return rows / rows.sum(axis=-1, keepdims=True)

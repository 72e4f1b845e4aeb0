"""From evaluation vectors J to grades and a conflict-free grasp order (article Eq 18 and beyond).

Eq 18 gives each cluster the grade of its largest membership; several clusters
may share a grade, which a robot cannot execute. Rules for a total order
(unique priorities, first grasp first):
- "expected_grade" (default): sort by the score s = sum_k J_k c_k (expected
  desirability of the grade), ties by input index. Uses the whole vector J.
- "max_membership": the article's rule, sort by Eq 18 grade, ties within a grade
  by score, then index.
- "assignment": one cluster per grade, maximising total membership (Hungarian
  method); needs N == number of clusters (grades = 0).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from grasp_fce_evaluator.membership import grade_centres

ORDERING_RULES = ("expected_grade", "max_membership", "assignment")


def max_membership_grades(j: np.ndarray) -> np.ndarray:
    """Eq 18: 1-based grade of the largest membership (first one on ties)."""
    return np.argmax(j, axis=1) + 1


def expected_scores(j: np.ndarray) -> np.ndarray:
    """s = sum_k J_k c_k, c_1 = 1 (grasp first) .. c_N = 0."""
    return j @ grade_centres(j.shape[1])


def total_order(j: np.ndarray, rule: str = "expected_grade") -> np.ndarray:
    """Cluster indices, first grasp first; every cluster exactly once."""
    b = j.shape[0]
    scores = expected_scores(j)
    index = np.arange(b)
    if rule == "expected_grade":
        return np.lexsort((index, -scores))
    if rule == "max_membership":
        return np.lexsort((index, -scores, max_membership_grades(j)))
    if rule == "assignment":
        if j.shape[1] < b:
            raise ValueError(f"assignment ordering needs at least as many grades as clusters ({j.shape[1]} < {b})")
        rows, cols = linear_sum_assignment(-j)
        slot = np.empty(b, dtype=int)
        slot[rows] = cols
        return np.lexsort((index, slot))
    raise ValueError(f"unknown ordering rule {rule!r}; expected one of {ORDERING_RULES}")

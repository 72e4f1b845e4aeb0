"""Bottom-up fuzzy composition over the tree (article Eq 15-17) with the classic operators.

For each subtree, J_parent = V_sub o R_sub, where R_sub stacks the children's
evaluation vectors (Eq 16) and V_sub are the children's LOCAL weights. With local
weights each J stays a distribution for M(., +), and the root's J equals the
flat sum over leaves with global weights (Eq 11-13): the identity the tests check.
(The article writes V with the global weights of Eq 13; multiplying by them again
at every layer would count the parent weights twice, so we read V as local.)

Operators (b clusters at once; w local weights, r rows of R):
- weighted_average  M(., +):          J_k = sum_i w_i r_ik            (article, Eq 15)
- min_max           M(and, or):       J_k = max_i min(w_i, r_ik)
- product_max       M(., or):         J_k = max_i w_i r_ik
- min_bounded_sum   M(and, bounded +): J_k = min(1, sum_i min(w_i, r_ik))
The three max/min operators do not keep J normalised; we renormalise J to sum 1
after every subtree so the next layer receives a membership row (documented choice).
Degenerate (uninformative) leaves are constant over the frame; M(., +) adds their
constant to every cluster alike, the max/min operators skip them, so they cannot
change the order either way.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from grasp_fce_evaluator.hierarchy import HierarchyModel

OPERATORS = ("weighted_average", "min_max", "product_max", "min_bounded_sum")


def compose(weights: np.ndarray, rows: np.ndarray, operator: str) -> np.ndarray:
    """One layer: weights (k,), rows (b, k, N) -> J (b, N) by the chosen operator."""
    if operator == "weighted_average":
        return np.einsum("k,bkn->bn", weights, rows)
    w = weights[None, :, None]
    if operator == "min_max":
        j = np.minimum(w, rows).max(axis=1)
    elif operator == "product_max":
        j = (w * rows).max(axis=1)
    elif operator == "min_bounded_sum":
        j = np.minimum(1.0, np.minimum(w, rows).sum(axis=1))
    else:
        raise ValueError(f"unknown operator {operator!r}; expected one of {OPERATORS}")
    total = j.sum(axis=1, keepdims=True)
    n = j.shape[1]
    return np.where(total > 0, j / np.where(total > 0, total, 1.0), 1.0 / n)


def evaluate_tree(
    model: HierarchyModel,
    local_weights: Mapping[str, np.ndarray],
    leaf_membership: np.ndarray,
    operator: str = "weighted_average",
    informative: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Eq 15-17 from the leaves up. leaf_membership (b, L, N) in model leaf order.

    Returns the evaluation vector J (b, N) of every factor (leaves included); the
    root's entry is the comprehensive evaluation vector of Eq 17.
    """
    b, n_leaves, n_grades = leaf_membership.shape
    j: dict[str, np.ndarray] = {}
    useful: dict[str, bool] = {}
    mask = np.ones(n_leaves, dtype=bool) if informative is None else np.asarray(informative, dtype=bool)
    for index, leaf in enumerate(model.leaves):
        j[leaf] = leaf_membership[:, index, :]
        useful[leaf] = bool(mask[index])
    for name in model.bottom_up():
        children = model.subtrees[name].children
        weights = local_weights[name]
        if operator == "weighted_average":
            rows = np.stack([j[c] for c in children], axis=1)
            j[name] = compose(weights, rows, operator)
            useful[name] = any(useful[c] for c in children)
            continue
        keep = [i for i, c in enumerate(children) if useful[c]]
        useful[name] = bool(keep)
        if not keep:
            j[name] = np.full((b, n_grades), 1.0 / n_grades)
            continue
        rows = np.stack([j[children[i]] for i in keep], axis=1)
        j[name] = compose(weights[keep], rows, operator)
    return j

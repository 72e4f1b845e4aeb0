"""Pairwise comparison matrices of the AHP: validation, local weights and consistency index.

Local weights by the row geometric mean (Eq 9-10, the article's "root method")
or by the principal eigenvector (Saaty's original). The consistency index is
the article's mu = 1/(n(n-1)) sum_{i!=j} (eps_ij - 1) with eps_ij = a_ij w_j / w_i;
with eigenvector weights it equals Saaty's CI = (lambda_max - n)/(n - 1).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

WEIGHT_METHODS = ("geometric_mean", "eigenvector")


class ComparisonMatrixError(ValueError):
    """A comparison matrix is malformed (shape, sign, reciprocity, order)."""


def validate_comparison_matrix(
    matrix: Sequence[float] | np.ndarray,
    subtree: str,
    children: Sequence[str],
    reciprocal_tolerance: float = 1e-3,
) -> np.ndarray:
    """Return the square matrix or raise ComparisonMatrixError naming the subtree and the entry.

    A flat sequence is read row-major; its length must be len(children)**2, so the
    matrix order always matches the children. Reciprocity: |a_ij * a_ji - 1| <= tolerance
    (configured values such as 0.333333 are not exact reciprocals).
    """
    n = len(children)
    array = np.asarray(matrix, dtype=float)
    if array.ndim == 1:
        if array.size != n * n:
            raise ComparisonMatrixError(
                f"subtree {subtree!r}: matrix has {array.size} entries but its {n} children "
                f"{list(children)} need {n * n} (row-major {n}x{n})"
            )
        array = array.reshape(n, n)
    if array.shape != (n, n):
        raise ComparisonMatrixError(
            f"subtree {subtree!r}: matrix shape {array.shape} does not match its {n} children"
        )
    if not np.all(np.isfinite(array)):
        raise ComparisonMatrixError(f"subtree {subtree!r}: matrix has a non-finite entry")
    for i in range(n):
        for j in range(n):
            if array[i, j] <= 0.0:
                raise ComparisonMatrixError(
                    f"subtree {subtree!r}: entry ({children[i]}, {children[j]}) = {array[i, j]:g} "
                    "is not positive"
                )
    for i in range(n):
        if abs(array[i, i] - 1.0) > reciprocal_tolerance:
            raise ComparisonMatrixError(
                f"subtree {subtree!r}: diagonal entry ({children[i]}, {children[i]}) = {array[i, i]:g}, must be 1"
            )
        for j in range(i + 1, n):
            if abs(array[i, j] * array[j, i] - 1.0) > reciprocal_tolerance:
                raise ComparisonMatrixError(
                    f"subtree {subtree!r}: entries ({children[i]}, {children[j]}) = {array[i, j]:g} and "
                    f"({children[j]}, {children[i]}) = {array[j, i]:g} are not reciprocal "
                    f"(product {array[i, j] * array[j, i]:.6g}, tolerance {reciprocal_tolerance:g})"
                )
    return array


def geometric_mean_weights(matrix: np.ndarray) -> np.ndarray:
    """Eq 9-10: w_i = (prod_j a_ij)^(1/n), normalised to sum 1. Works on (..., n, n) stacks."""
    logs = np.log(matrix).mean(axis=-1)
    raw = np.exp(logs - logs.max(axis=-1, keepdims=True))
    return raw / raw.sum(axis=-1, keepdims=True)


def eigenvector_weights(matrix: np.ndarray) -> np.ndarray:
    """Principal (Perron) eigenvector, normalised to sum 1. Works on (..., n, n) stacks."""
    values, vectors = np.linalg.eig(matrix)
    index = np.argmax(values.real, axis=-1)
    if matrix.ndim == 2:
        vector = np.abs(vectors[:, index].real)
        return vector / vector.sum()
    picked = np.take_along_axis(vectors.real, index[..., None, None], axis=-1)[..., 0]
    picked = np.abs(picked)
    return picked / picked.sum(axis=-1, keepdims=True)


def local_weights(matrix: np.ndarray, method: str = "geometric_mean") -> np.ndarray:
    """Local weights of a subtree's children by the configured method."""
    if method == "geometric_mean":
        return geometric_mean_weights(matrix)
    if method == "eigenvector":
        return eigenvector_weights(matrix)
    raise ValueError(f"unknown weight method {method!r}; expected one of {WEIGHT_METHODS}")


def lambda_max(matrix: np.ndarray) -> np.ndarray | float:
    """Largest real eigenvalue (Perron root). Works on (..., n, n) stacks."""
    return np.linalg.eigvals(matrix).real.max(axis=-1)


def saaty_consistency_index(matrix: np.ndarray) -> float:
    """Saaty's CI = (lambda_max - n) / (n - 1); 0 for n < 3 (always consistent)."""
    n = matrix.shape[-1]
    if n < 3:
        return 0.0
    return float(max((lambda_max(matrix) - n) / (n - 1), 0.0))


def article_consistency_index(matrix: np.ndarray, weights: np.ndarray) -> np.ndarray | float:
    """The article's mu = 1/(n(n-1)) sum_{i != j} (a_ij w_j / w_i - 1) for the given weights.

    Works on stacks: matrix (..., n, n), weights (..., n). Zero for n < 2.
    """
    n = matrix.shape[-1]
    if n < 2:
        return np.zeros(matrix.shape[:-2]) if matrix.ndim > 2 else 0.0
    eps = matrix * weights[..., None, :] / weights[..., :, None]
    total = eps.sum(axis=(-2, -1)) - np.trace(eps, axis1=-2, axis2=-1)
    mu = (total - n * (n - 1)) / (n * (n - 1))
    return np.maximum(mu, 0.0) if matrix.ndim > 2 else float(max(mu, 0.0))

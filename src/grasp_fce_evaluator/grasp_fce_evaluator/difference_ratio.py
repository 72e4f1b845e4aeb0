"""Difference ratio of a factor over the clusters of one image (article Eq 31-33, Table 5).

RP_i = (e_i,max - e_i,min) / |e_i,max|: how far apart the clusters are on a factor,
relative to its largest value. The article prints e_i,max in the denominator; Table
5 (e.g. RP_z210 = 2.511 with every z210 negative) is only reproduced with its
magnitude, so we divide by |e_i,max| (inf when e_i,max == 0). Eq 32-33 average the
components of the vector factors e210 and e211.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

DEFAULT_GROUPS: dict[str, tuple[str, ...]] = {
    "e210": ("x210", "y210", "z210"),
    "e211": ("x211", "y211", "z211", "theta211"),
}


def difference_ratio(column: np.ndarray) -> float:
    """Eq 31 for one factor."""
    column = np.asarray(column, dtype=float)
    top, bottom = float(column.max()), float(column.min())
    if top == 0.0:
        return float("inf") if top != bottom else 0.0
    return (top - bottom) / abs(top)


def difference_ratios(
    values: np.ndarray, leaves: Sequence[str], groups: Mapping[str, Sequence[str]] = DEFAULT_GROUPS
) -> dict[str, float]:
    """Eq 31 per leaf and Eq 32-33 (mean over the components) per group present in `leaves`."""
    values = np.asarray(values, dtype=float)
    out = {leaf: difference_ratio(values[:, j]) for j, leaf in enumerate(leaves)}
    for name, members in groups.items():
        if all(m in out for m in members):
            out[name] = float(np.mean([out[m] for m in members]))
    return out

"""Relative factor set with positive and negative effects (article section 2.2.2, Eq 4-5).

Absolute factor values of one image are not comparable across images or across
factors (different units, ranges, directions). Eq 4 normalises each factor over
the b clusters of ONE frame, Eq 5 applies the effect sign, so 0 is the least
favourable value for a positive factor and -1 the most unfavourable for a
negative one. The result is invariant to a positive affine change of a factor's
unit (mm -> m, an offset), by construction.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

POSE_DIFFERENCE_MODES = ("signed", "magnitude")


def prepare_values(
    values: np.ndarray,
    leaves: Sequence[str],
    pose_difference: str = "signed",
    pose_leaves: Sequence[str] = (),
) -> np.ndarray:
    """Absolute values as used by Eq 4: pose differences signed (article) or as |delta|."""
    if pose_difference not in POSE_DIFFERENCE_MODES:
        raise ValueError(f"pose_difference must be one of {POSE_DIFFERENCE_MODES}, not {pose_difference!r}")
    out = np.array(values, dtype=float, copy=True)
    if pose_difference == "magnitude":
        for j, leaf in enumerate(leaves):
            if leaf in pose_leaves:
                out[:, j] = np.abs(out[:, j])
    return out


def normalise_over_frame(values: np.ndarray, degenerate_value: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Eq 4: e'_g = (e_g - min_g e_g) / (max_g e_g - min_g e_g) per factor (column).

    A factor with max == min (all clusters equal, or b == 1) carries no
    information in this frame; every cluster gets `degenerate_value` for it, so it
    adds the same amount to every cluster and cannot change the order (the
    composition also skips it for the max-type operators). Returns (e', degenerate mask per factor).
    """
    values = np.asarray(values, dtype=float)
    low = values.min(axis=0)
    span = values.max(axis=0) - low
    degenerate = ~(span > 0.0)
    safe_span = np.where(degenerate, 1.0, span)
    normalised = (values - low) / safe_span
    normalised[:, degenerate] = degenerate_value
    return normalised, degenerate


def relative_factor_set(
    values: np.ndarray,
    effects: np.ndarray,
    degenerate_value: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq 4-5: e''_g = PN o e'_g. Returns (relative values b x L, degenerate mask L)."""
    normalised, degenerate = normalise_over_frame(values, degenerate_value)
    return normalised * np.asarray(effects, dtype=float)[None, :] + 0.0, degenerate


def desirability(relative: np.ndarray, effects: np.ndarray) -> np.ndarray:
    """Map e'' to u in [0, 1], 1 = most favourable for grasping first.

    Positive effect: u = e'' (in [0, 1]); negative effect: u = 1 + e'' (e'' in [-1, 0]).
    This is the effect-adjusted score the membership functions grade.
    """
    effects = np.asarray(effects, dtype=float)[None, :]
    return np.where(effects > 0, relative, 1.0 + relative)

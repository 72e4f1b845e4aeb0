"""Relative factor set with positive and negative effects (article section 2.2.2, Eq 4-5).

Absolute factor values of one image are not comparable across images or across
factors (different units, ranges, directions). Eq 4 normalises each factor over
the b clusters of ONE frame, Eq 5 applies the effect sign, so 0 is the least
favourable value for a positive factor and -1 the most unfavourable for a
negative one. The result is invariant to a positive affine change of a factor's
unit (mm -> m, an offset), by construction.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

POSE_DIFFERENCE_MODES = ("signed", "magnitude")

#: Default resolution per leaf, in the factor's unit (docs/factors.md): a span over the frame at or
#: below it is "equal in every cluster" (Eq 4 would stretch a round-off difference to 0..1). Chosen
#: one to two orders below what perception can resolve: 0.01 mm for lengths, 0.01 % occlusion,
#: 0.01 px compactness, 0.01 g, 0.01 Q grey level, 0.5 stalk category (integers 1..6), 1e-4 for the
#: unit direction components, 0.01 mm / 0.01 deg for the pose differences.
DEFAULT_RESOLUTION: Mapping[str, float] = {
    "e21": 0.01, "e22": 0.01, "e23": 0.01, "e24": 0.01, "e25": 0.01, "e26": 0.01, "e27": 0.01,
    "e28": 0.5, "e29": 0.01, "x210": 1e-4, "y210": 1e-4, "z210": 1e-4,
    "x211": 0.01, "y211": 0.01, "z211": 0.01, "theta211": 0.01,
}
#: Spans within this many ulps of the factor's magnitude are round-off, whatever the resolution.
ULP_SPAN = 16.0


def default_resolution(leaves: Sequence[str]) -> np.ndarray:
    """DEFAULT_RESOLUTION per leaf (0 for a leaf it does not name: only the round-off guard applies)."""
    return np.array([DEFAULT_RESOLUTION.get(leaf, 0.0) for leaf in leaves], dtype=float)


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


def normalise_over_frame(values: np.ndarray, degenerate_value: float = 0.5,
                         resolution: np.ndarray | float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Eq 4: e'_g = (e_g - min_g e_g) / (max_g e_g - min_g e_g) per factor (column).

    A factor whose span is at or below its `resolution` (per column, in its unit; or
    within ULP_SPAN ulps of its magnitude: 0.30000000000000004 against 0.3) is equal
    in every cluster (also max == min, or b == 1): it carries no information in this
    frame; every cluster gets `degenerate_value` for it, so it adds the same amount to
    every cluster and cannot change the order (the composition also skips it for the
    max-type operators). The span is computed on halved values, so finite inputs up
    to 1.8e308 never overflow to inf (halving is exact: the result is unchanged).
    Returns (e', degenerate mask per factor).
    """
    values = np.asarray(values, dtype=float)
    low = values.min(axis=0)
    high = values.max(axis=0)
    half_span = high / 2.0 - low / 2.0
    magnitude = np.maximum(np.abs(low), np.abs(high))
    floor = np.maximum(0.0 if resolution is None else np.asarray(resolution, dtype=float) / 2.0,
                       ULP_SPAN * np.finfo(float).eps * magnitude / 2.0)
    degenerate = ~(half_span > floor)
    safe_span = np.where(degenerate, 1.0, half_span)
    normalised = (values / 2.0 - low / 2.0) / safe_span
    normalised[:, degenerate] = degenerate_value
    return normalised, degenerate


def relative_factor_set(
    values: np.ndarray,
    effects: np.ndarray,
    degenerate_value: float = 0.5,
    resolution: np.ndarray | float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq 4-5: e''_g = PN o e'_g. Returns (relative values b x L, degenerate mask L)."""
    normalised, degenerate = normalise_over_frame(values, degenerate_value, resolution)
    return normalised * np.asarray(effects, dtype=float)[None, :] + 0.0, degenerate


def desirability(relative: np.ndarray, effects: np.ndarray) -> np.ndarray:
    """Map e'' to u in [0, 1], 1 = most favourable for grasping first.

    Positive effect: u = e'' (in [0, 1]); negative effect: u = 1 + e'' (e'' in [-1, 0]).
    This is the effect-adjusted score the membership functions grade.
    """
    effects = np.asarray(effects, dtype=float)[None, :]
    return np.where(effects > 0, relative, 1.0 + relative)

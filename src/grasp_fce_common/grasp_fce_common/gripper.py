"""The clamping mechanism's geometry (config/gripper.yaml), one type for perception, world and robot.

Perception needs g, l, w, h for Eq 18'-22, the world for the true factors, the
robot for the outcome of a grasp: a dimension written in one place cannot
disagree between the three. Millimetres, as in the article's equations.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

from grasp_fce_common.param_spec import ParamSpec

FIELDS = ("finger_width_mm", "finger_length_mm", "opening_width_mm", "finger_height_mm")


@dataclass(frozen=True)
class GripperGeometry:
    """Two-finger stalk gripper, mm: finger width g, finger length l, opening w, finger height h."""

    finger_width_mm: float = 8.0        # g, each finger's thickness across the stalk
    finger_length_mm: float = 40.0      # l, along the stalk
    opening_width_mm: float = 24.0      # w, between the open fingers
    finger_height_mm: float = 30.0      # h

    def __post_init__(self) -> None:
        for name in FIELDS:
            v = getattr(self, name)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise ValueError(f"gripper.{name} must be a positive number of mm, got {v!r}")

    @classmethod
    def from_mapping(cls, m: Mapping[str, float]) -> GripperGeometry:
        """From a `gripper:` block (missing keys keep their defaults; unknown keys are refused)."""
        unknown = sorted(set(m) - set(FIELDS))
        if unknown:
            raise ValueError(f"unknown gripper parameter(s): {', '.join(unknown)}")
        return cls(**{k: m[k] for k in FIELDS if k in m})

    @property
    def g(self) -> float:
        return self.finger_width_mm

    @property
    def l(self) -> float:  # noqa: E743 - the article's symbol
        return self.finger_length_mm

    @property
    def w(self) -> float:
        return self.opening_width_mm

    @property
    def h(self) -> float:
        return self.finger_height_mm


_DEFAULT = GripperGeometry()
_WORDS = {
    "finger_width_mm": "g: finger width across the stalk (mm), Eq 18'-21",
    "finger_length_mm": "l: finger length along the stalk (mm), Eq 19-21, 28",
    "opening_width_mm": "w: opening between the open fingers (mm), Eq 18'-21",
    "finger_height_mm": "h: finger height (mm), Eq 22",
}

GRIPPER_PARAMS: tuple[ParamSpec, ...] = tuple(
    ParamSpec(f"gripper.{f.name}", getattr(_DEFAULT, f.name), _WORDS[f.name], 0.1, 500.0)
    for f in fields(GripperGeometry)
)


def gripper_from_parameters(values: Mapping[str, object]) -> GripperGeometry:
    """From flat parameters (`gripper.finger_width_mm`, ...); missing ones keep their defaults."""
    return GripperGeometry(**{k: float(values[f"gripper.{k}"]) for k in FIELDS if f"gripper.{k}" in values})

"""The tool pose: one type for perception (e211, world frame) and the robot (kinematics, trajectories).

A pose is x, y, z and a yaw about z; which frame it is in is said where it is used (the robot's
inverse kinematics take robot_base poses, trajectories and e211 world poses), not by a second class.
Also the one measure of how far apart two jaw yaws are: the planner's distinct retry poses and the
robot's "repeat of a failed pose" rule must agree on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ToolPose:
    """Tool centre point (m) and tool yaw about z (rad); defaults: above the belt origin at the home height."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.3
    yaw: float = 0.0

    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])


def jaw_yaw_gap(a: float, b: float) -> float:
    """Smallest angle (rad) between two two-finger jaw yaws: a jaw turned by pi is the same grasp."""
    d = (a - b) % math.pi
    return min(d, math.pi - d)

"""The belt plane in the camera frame from views of the plate lying on the belt, and the camera-to-world pose.

Why both cameras: one camera's PnP pose of a flat plate seen straight on
trades distance against focal length; the plate pose that reprojects into
both calibrated cameras at once is pinned by the baseline as well. The pose
is refined by least squares over both images (scipy), started from the left
camera's cv2.solvePnP.

The world frame the project uses (docs/interfaces.md): z up, normal to the
belt, z = 0 on the belt surface. Its x axis and origin are a convention the
plate alone does not fix: `axes="baseline"` (default) puts x along the
baseline projected onto the belt (the rig is mounted with its baseline along
the belt travel, config/camera.yaml) and the origin under the midpoint of the
two cameras, as config/camera.yaml does; `axes="plate"` takes x along the
plate's rows and the origin under the plate's first point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from grasp_fce_perception.stereo_calibration import StereoCalibration


@dataclass
class BeltPlane:
    """Belt plane: unit normal (towards the cameras) and distance from the left optical centre."""

    normal_raw: np.ndarray      # in the raw left optical frame
    height_m: float             # perpendicular distance of the left optical centre from the belt surface
    view_heights_m: list[float]  # the same per belt view (their spread says how flat / repeatable it is)
    plate_origin_raw: np.ndarray  # first plate point of the first belt view, raw left frame (on the plate top)
    plate_x_raw: np.ndarray       # plate's row direction, raw left frame

    @property
    def tilt_raw_deg(self) -> float:
        """Angle between the belt normal and the left camera's (raw) optical axis."""
        return math.degrees(math.acos(min(1.0, max(-1.0, -float(self.normal_raw[2])))))

    def normal_rectified(self, R1: np.ndarray) -> np.ndarray:
        return np.asarray(R1) @ self.normal_raw

    def tilt_rectified_deg(self, R1: np.ndarray) -> float:
        """The tilt against the rectified left optical axis (the frame perception works in)."""
        n = self.normal_rectified(R1)
        return math.degrees(math.acos(min(1.0, max(-1.0, -float(n[2])))))


def plate_pose_stereo(obj: np.ndarray, uv_left: np.ndarray, uv_right: np.ndarray,
                      cal: StereoCalibration) -> tuple[np.ndarray, np.ndarray, float]:
    """Rotation, translation (plate -> raw left frame) and the RMS error (px) over both images."""
    ok, rvec, tvec = cv2.solvePnP(obj, uv_left.reshape(-1, 1, 2), cal.K1, cal.D1, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise ValueError("solvePnP found no plate pose")
    T = cal.T.reshape(3)

    def residual(x: np.ndarray) -> np.ndarray:
        rv, tv = x[:3], x[3:]
        pl, _ = cv2.projectPoints(obj, rv, tv, cal.K1, cal.D1)
        Rm, _ = cv2.Rodrigues(rv)
        rv2, _ = cv2.Rodrigues(cal.R @ Rm)
        pr, _ = cv2.projectPoints(obj, rv2, cal.R @ tv + T, cal.K2, cal.D2)
        return np.concatenate([(pl.reshape(-1, 2) - uv_left).ravel(), (pr.reshape(-1, 2) - uv_right).ravel()])

    sol = least_squares(residual, np.concatenate([rvec.ravel(), tvec.ravel()]), method="lm", xtol=1e-12,
                        ftol=1e-12)
    Rm, _ = cv2.Rodrigues(sol.x[:3])
    rms = float(np.sqrt(np.mean(np.sum(sol.fun.reshape(-1, 2) ** 2, axis=1))))
    return Rm, sol.x[3:].copy(), rms


def belt_plane(poses: Sequence[tuple[np.ndarray, np.ndarray]], plate_thickness_m: float = 0.0) -> BeltPlane:
    """The belt from plate poses (raw left frame): the plate's top is `plate_thickness_m` above the belt."""
    if not poses:
        raise ValueError("no belt view: the belt plane needs at least one view of the plate lying on the belt")
    normals = []
    for Rm, t in poses:
        n = Rm[:, 2].copy()
        if n @ t > 0:       # point the normal from the plate towards the camera (the origin)
            n = -n
        normals.append(n)
    n = np.sum(normals, axis=0)
    n /= np.linalg.norm(n)
    heights = [float(-(n @ t)) + plate_thickness_m for _, t in poses]
    R0, t0 = poses[0]
    return BeltPlane(n, float(np.mean(heights)), heights, t0.copy(), R0[:, 0].copy())


def world_from_left_optical(plane: BeltPlane, cal: StereoCalibration, axes: str = "baseline") -> np.ndarray:
    """4 x 4 pose of the RECTIFIED left optical frame in the world (z up from the belt, z = 0 on it)."""
    R1 = np.asarray(cal.R1)
    ez = R1 @ plane.normal_raw                       # world z, in rectified left coordinates
    if axes == "baseline":
        along = np.array([1.0, 0.0, 0.0])           # the baseline is the rectified x axis
        origin_above = np.array([cal.baseline_m / 2.0, 0.0, 0.0])
    elif axes == "plate":
        along = R1 @ plane.plate_x_raw
        origin_above = R1 @ plane.plate_origin_raw
    else:
        raise ValueError(f"axes {axes!r}: expected baseline or plate")
    ex = along - (along @ ez) * ez
    if np.linalg.norm(ex) < 1e-6:
        raise ValueError("the chosen x direction is normal to the belt")
    ex /= np.linalg.norm(ex)
    ey = np.cross(ez, ex)
    # Foot of the perpendicular from `origin_above` onto the belt: points p with ez . p = -height.
    origin = origin_above - (ez @ origin_above + plane.height_m) * ez
    Rwo = np.vstack([ex, ey, ez])                     # rows: world axes in optical coordinates
    T = np.eye(4)
    T[:3, :3] = Rwo
    T[:3, 3] = -Rwo @ origin
    return T

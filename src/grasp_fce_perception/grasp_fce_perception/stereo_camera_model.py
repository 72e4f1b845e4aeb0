"""Pinhole and stereo camera models (the numpy counterpart of ROS image_geometry).

Why here: the renderer (robot_sim), perception and the tests must agree on one
projection, one disparity-to-depth rule and one CameraInfo layout. The model
works on rectified coordinates through P (as image_geometry does): a point in
the LEFT rectified optical frame projects into the right image with P_right,
whose P[0,3] = -fx * baseline. Distortion (plumb_bob D, rectification R) is
kept and usable through `project_raw` / `rectify_pixels` for real rigs whose
drivers publish unrectified images.

Frames (docs/interfaces.md): world z up on the belt, x downstream; optical
frames z forward, x right, y down.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from grasp_fce_common.parameter_file import ParameterFileError, parameter_block

try:  # cv2 only for distortion; the rectified model is pure numpy.
    import cv2
except ImportError:  # pragma: no cover - opencv is a project requirement
    cv2 = None

__all__ = [
    "PinholeCamera",
    "StereoCameraModel",
    "rotation_from_rpy",
    "rpy_from_rotation",
]


class CameraModelError(ValueError):
    """A camera description is malformed (names the field that is wrong)."""


def _as_matrix(values: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.size != shape[0] * shape[1]:
        raise CameraModelError(f"{name}: expected {shape[0] * shape[1]} numbers, got {arr.size}")
    arr = arr.reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise CameraModelError(f"{name}: contains NaN or infinity")
    return arr


def _points(points: Any, name: str = "points") -> np.ndarray:
    arr = np.asarray(points, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise CameraModelError(f"{name}: expected an N x 3 array, got shape {arr.shape}")
    return arr


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the ROS (tf2) fixed-axis convention."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def rpy_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of `rotation_from_rpy` (pitch in [-pi/2, pi/2])."""
    R = np.asarray(R, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(math.cos(pitch)) < 1e-9:  # gimbal lock: put everything into roll
        roll = math.atan2(-R[1, 2], R[1, 1])
        yaw = 0.0
    else:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


@dataclass
class PinholeCamera:
    """One camera as sensor_msgs/CameraInfo describes it (K, D, R, P, size)."""

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray = field(default_factory=lambda: np.zeros(5))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    P: np.ndarray | None = None
    distortion_model: str = "plumb_bob"
    frame_id: str = "stereo_left_optical"

    def __post_init__(self) -> None:
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise CameraModelError(f"width/height must be positive, got {self.width} x {self.height}")
        self.width, self.height = int(self.width), int(self.height)
        self.K = _as_matrix(self.K, (3, 3), "K")
        if self.K[0, 0] <= 0 or self.K[1, 1] <= 0 or self.K[2, 2] == 0:
            # K drives raw projection and rectification (rays divide by fx, fy): a zero would give inf.
            raise CameraModelError(f"K: focal lengths must be positive and K[2,2] non-zero, got fx={self.K[0, 0]}, "
                                   f"fy={self.K[1, 1]}, K[2,2]={self.K[2, 2]}")
        self.D = np.asarray(self.D, dtype=float).reshape(-1)
        self.R = _as_matrix(self.R, (3, 3), "R")
        if self.P is None:
            self.P = np.hstack([self.K, np.zeros((3, 1))])
        self.P = _as_matrix(self.P, (3, 4), "P")
        if self.P[0, 0] <= 0 or self.P[1, 1] <= 0:
            raise CameraModelError(f"P: focal lengths must be positive, got fx={self.P[0, 0]}, fy={self.P[1, 1]}")

    # ---- construction ------------------------------------------------------
    @classmethod
    def from_intrinsics(
        cls,
        width: int,
        height: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        tx: float = 0.0,
        frame_id: str = "stereo_left_optical",
    ) -> PinholeCamera:
        """Ideal rectified camera; `tx` is P[0,3] (= -fx * baseline for a right camera)."""
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        P = np.array([[fx, 0.0, cx, tx], [0.0, fy, cy, 0.0], [0.0, 0.0, 1.0, 0.0]])
        return cls(width, height, K, np.zeros(5), np.eye(3), P, "plumb_bob", frame_id)

    @classmethod
    def from_camera_info_dict(cls, info: Mapping[str, Any], frame_id: str | None = None) -> PinholeCamera:
        """From a dict shaped like sensor_msgs/CameraInfo (keys width, height, d, k, r, p)."""
        try:
            width, height = info["width"], info["height"]
            k = info["k"]
        except KeyError as exc:
            raise CameraModelError(f"camera info: missing key {exc.args[0]!r}") from exc
        return cls(
            width=width,
            height=height,
            K=k,
            D=info.get("d", [0.0] * 5),
            R=info.get("r", np.eye(3).ravel()),
            P=info.get("p"),
            distortion_model=str(info.get("distortion_model", "plumb_bob")),
            frame_id=frame_id or str(info.get("frame_id", "stereo_left_optical")),
        )

    def to_camera_info_dict(self) -> dict[str, Any]:
        """Plain lists, ready for sensor_msgs/CameraInfo fields or YAML."""
        return {
            "width": self.width,
            "height": self.height,
            "frame_id": self.frame_id,
            "distortion_model": self.distortion_model,
            "d": [float(x) for x in self.D],
            "k": [float(x) for x in self.K.ravel()],
            "r": [float(x) for x in self.R.ravel()],
            "p": [float(x) for x in self.P.ravel()],
        }

    def scaled(self, width: int, height: int) -> PinholeCamera:
        """The same optics at another resolution (binning / resize): K and P scale with the image."""
        sx, sy = width / self.width, height / self.height
        S = np.diag([sx, sy, 1.0])
        K = S @ self.K
        P = S @ self.P
        # Keep the pixel-centre convention: a pixel centre maps to a pixel centre.
        K[0, 2] = (self.K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (self.K[1, 2] + 0.5) * sy - 0.5
        P[0, 2] = (self.P[0, 2] + 0.5) * sx - 0.5
        P[1, 2] = (self.P[1, 2] + 0.5) * sy - 0.5
        return PinholeCamera(width, height, K, self.D.copy(), self.R.copy(), P, self.distortion_model, self.frame_id)

    # ---- properties --------------------------------------------------------
    @property
    def fx(self) -> float:
        return float(self.P[0, 0])

    @property
    def fy(self) -> float:
        return float(self.P[1, 1])

    @property
    def cx(self) -> float:
        return float(self.P[0, 2])

    @property
    def cy(self) -> float:
        return float(self.P[1, 2])

    @property
    def tx(self) -> float:
        return float(self.P[0, 3])

    @property
    def is_distorted(self) -> bool:
        return bool(np.any(self.D != 0.0)) or not np.allclose(self.R, np.eye(3))

    # ---- projection --------------------------------------------------------
    def project(self, points_rect: Any) -> np.ndarray:
        """Rectified pixels (N x 2) of points in the (left) rectified optical frame, through P."""
        pts = _points(points_rect)
        h = pts @ self.P[:, :3].T + self.P[:, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            return h[:, :2] / h[:, 2:3]

    def project_raw(self, points_camera: Any) -> np.ndarray:
        """Raw (distorted) pixels of points in this camera's unrectified optical frame, through K and D."""
        pts = _points(points_camera)
        if not np.any(self.D):
            h = pts @ self.K.T
            return h[:, :2] / h[:, 2:3]
        if cv2 is None:  # pragma: no cover
            raise RuntimeError("project_raw with distortion needs OpenCV")
        uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.D)
        return uv.reshape(-1, 2)

    def rectify_pixels(self, uv_raw: Any) -> np.ndarray:
        """Raw pixels -> rectified pixels (undistort with D, rotate with R, reproject with P)."""
        uv = np.asarray(uv_raw, dtype=float).reshape(-1, 2)
        if not self.is_distorted:
            # K == P[:, :3] up to the principal point / focal change of rectification.
            rays = np.column_stack([(uv[:, 0] - self.K[0, 2]) / self.K[0, 0], (uv[:, 1] - self.K[1, 2]) / self.K[1, 1]])
            return np.column_stack([rays[:, 0] * self.fx + self.cx, rays[:, 1] * self.fy + self.cy])
        if cv2 is None:  # pragma: no cover
            raise RuntimeError("rectify_pixels with distortion needs OpenCV")
        out = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.D, R=self.R, P=self.P[:, :3])
        return out.reshape(-1, 2)

    def rays(self, uv_rect: Any) -> np.ndarray:
        """Unit viewing rays (N x 3, rectified optical frame) through rectified pixels."""
        uv = np.asarray(uv_rect, dtype=float).reshape(-1, 2)
        d = np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy, np.ones(len(uv))])
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def in_image(self, uv: Any, margin: float = 0.0) -> np.ndarray:
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        return (
            (uv[:, 0] >= -0.5 + margin)
            & (uv[:, 0] < self.width - 0.5 - margin)
            & (uv[:, 1] >= -0.5 + margin)
            & (uv[:, 1] < self.height - 0.5 - margin)
        )


class StereoCameraModel:
    """A rectified stereo pair plus where the left optical frame sits in the world.

    Depth (Eq of rectified stereo): Z = fx * B / (d - (cx_l - cx_r)), with the
    baseline B = -P_right[0,3] / P_right[0,0] and d = u_left - u_right.
    """

    def __init__(self, left: PinholeCamera, right: PinholeCamera, world_from_left_optical: Any) -> None:
        if (left.width, left.height) != (right.width, right.height):
            raise CameraModelError(
                f"left and right image sizes differ: {left.width}x{left.height} vs {right.width}x{right.height}"
            )
        T = _as_matrix(world_from_left_optical, (4, 4), "world_from_left_optical")
        if not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
            raise CameraModelError("world_from_left_optical: not a rigid transform (rotation not orthonormal)")
        self.left = left
        self.right = right
        self.world_from_left_optical = T
        self.left_optical_from_world = np.linalg.inv(T)
        if self.baseline <= 0:
            raise CameraModelError(
                f"P_right[0,3] = {right.tx} gives baseline {self.baseline} m; "
                "P_right[0,3] must be negative (right camera to the right of the left one)"
            )

    # ---- geometry ----------------------------------------------------------
    @property
    def baseline(self) -> float:
        """B = -P_right[0,3] / P_right[0,0] (m)."""
        return -self.right.tx / self.right.fx

    @property
    def width(self) -> int:
        return self.left.width

    @property
    def height(self) -> int:
        return self.left.height

    @property
    def left_position_world(self) -> np.ndarray:
        return self.world_from_left_optical[:3, 3].copy()

    @property
    def world_from_right_optical(self) -> np.ndarray:
        T = np.eye(4)
        T[0, 3] = self.baseline
        return self.world_from_left_optical @ T

    def world_to_left_optical(self, points_world: Any) -> np.ndarray:
        pts = _points(points_world, "points_world")
        T = self.left_optical_from_world
        return pts @ T[:3, :3].T + T[:3, 3]

    def left_optical_to_world(self, points_optical: Any) -> np.ndarray:
        pts = _points(points_optical, "points_optical")
        T = self.world_from_left_optical
        return pts @ T[:3, :3].T + T[:3, 3]

    def project_left(self, points_world: Any) -> np.ndarray:
        """World points (N x 3, m) -> left rectified pixels (N x 2)."""
        return self.left.project(self.world_to_left_optical(points_world))

    def project_right(self, points_world: Any) -> np.ndarray:
        """World points (N x 3, m) -> right rectified pixels (N x 2)."""
        return self.right.project(self.world_to_left_optical(points_world))

    def project(self, points_world: Any) -> tuple[np.ndarray, np.ndarray]:
        pc = self.world_to_left_optical(points_world)
        return self.left.project(pc), self.right.project(pc)

    def depth(self, points_world: Any) -> np.ndarray:
        """Z in the left optical frame (m)."""
        return self.world_to_left_optical(points_world)[:, 2]

    def belt_depth(self) -> float:
        """Z (left optical frame, m) of the belt plane where the left optical axis meets it: the far end of
        every stereo search (SGBM, the stalk matches) and the zero of the heights derived from depth."""
        return float(self.depth(self.ray_plane_world(np.array([[self.left.cx, self.left.cy]]), 0.0))[0])

    def search_disparities(self, max_height_mm: float) -> tuple[float, float]:
        """Disparities (px) of the belt and of `max_height_mm` above it (no nearer than 5 cm to the camera):
        the stereo search range, before any margin."""
        z_belt = self.belt_depth()
        return (float(self.disparity_from_depth(z_belt)),
                float(self.disparity_from_depth(max(z_belt - max_height_mm / 1000.0, 0.05))))

    def disparity_from_depth(self, z: Any) -> np.ndarray:
        z = np.asarray(z, dtype=float)
        return self.left.fx * self.baseline / z + (self.left.cx - self.right.cx)

    def depth_from_disparity(self, disparity: Any) -> np.ndarray:
        """Z = fx * B / (d - (cx_l - cx_r)); NaN where the disparity is not positive."""
        d = np.asarray(disparity, dtype=float) - (self.left.cx - self.right.cx)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = self.left.fx * self.baseline / d
        return np.where(d > 0, z, np.nan)

    def pixel_disparity_to_optical(self, uv_left: Any, disparity: Any) -> np.ndarray:
        """Left rectified pixels + disparity -> points (N x 3) in the left optical frame."""
        uv = np.asarray(uv_left, dtype=float).reshape(-1, 2)
        z = self.depth_from_disparity(np.asarray(disparity, dtype=float).reshape(-1))
        x = (uv[:, 0] - self.left.cx) * z / self.left.fx
        y = (uv[:, 1] - self.left.cy) * z / self.left.fy
        return np.column_stack([x, y, z])

    def pixel_disparity_to_world(self, uv_left: Any, disparity: Any) -> np.ndarray:
        """Left rectified pixels + disparity -> world points (N x 3, m)."""
        return self.left_optical_to_world(self.pixel_disparity_to_optical(uv_left, disparity))

    def triangulate(self, uv_left: Any, uv_right: Any) -> np.ndarray:
        """World points from matched rectified pixels (disparity from the u coordinates)."""
        uvl = np.asarray(uv_left, dtype=float).reshape(-1, 2)
        uvr = np.asarray(uv_right, dtype=float).reshape(-1, 2)
        return self.pixel_disparity_to_world(uvl, uvl[:, 0] - uvr[:, 0])

    def ray_plane_world(self, uv_left: Any, z_world: float = 0.0) -> np.ndarray:
        """Where the left viewing rays through pixels hit the horizontal plane z = z_world."""
        rays_o = self.left.rays(uv_left)
        R = self.world_from_left_optical[:3, :3]
        origin = self.world_from_left_optical[:3, 3]
        rays_w = rays_o @ R.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (z_world - origin[2]) / rays_w[:, 2]
        return origin + rays_w * t[:, None]

    def scaled(self, width: int, height: int) -> StereoCameraModel:
        """The same rig at another image resolution."""
        return StereoCameraModel(self.left.scaled(width, height), self.right.scaled(width, height),
                                 self.world_from_left_optical)

    # ---- serialisation -----------------------------------------------------
    def to_camera_info_dicts(self) -> tuple[dict[str, Any], dict[str, Any]]:
        return self.left.to_camera_info_dict(), self.right.to_camera_info_dict()

    def to_params(self) -> dict[str, Any]:
        """The `camera:` block of config/camera.yaml."""
        R = self.world_from_left_optical[:3, :3]
        return {
            "width": self.width,
            "height": self.height,
            "left": self.left.to_camera_info_dict(),
            "right": self.right.to_camera_info_dict(),
            "world_from_left_optical": {
                "translation": [float(x) for x in self.world_from_left_optical[:3, 3]],
                "rotation_rpy": [float(x) for x in rpy_from_rotation(R)],
            },
        }

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> StereoCameraModel:
        """From the `camera:` block (as in config/camera.yaml)."""
        try:
            left_d = dict(params["left"])
            right_d = dict(params["right"])
            pose = params["world_from_left_optical"]
        except KeyError as exc:
            raise CameraModelError(f"camera parameters: missing key {exc.args[0]!r}") from exc
        for side in (left_d, right_d):
            side.setdefault("width", params.get("width"))
            side.setdefault("height", params.get("height"))
            if side["width"] is None or side["height"] is None:
                raise CameraModelError("camera parameters: width/height missing")
        left = PinholeCamera.from_camera_info_dict(left_d, left_d.get("frame_id", "stereo_left_optical"))
        right = PinholeCamera.from_camera_info_dict(right_d, right_d.get("frame_id", "stereo_right_optical"))
        try:
            t = np.asarray(pose["translation"], dtype=float).reshape(3)
            rpy = np.asarray(pose["rotation_rpy"], dtype=float).reshape(3)
        except (KeyError, ValueError) as exc:
            raise CameraModelError(
                f"camera parameters: world_from_left_optical needs translation [x,y,z] and rotation_rpy [r,p,y] ({exc})"
            ) from exc
        T = np.eye(4)
        T[:3, :3] = rotation_from_rpy(*rpy)
        T[:3, 3] = t
        return cls(left, right, T)

    @classmethod
    def load(cls, path: str | Path, node_name: str = "*") -> StereoCameraModel:
        """Read a ROS parameter file (`/**: ros__parameters: camera: ...`) or a bare `camera:` YAML.

        node_name '*' takes the block any section gives; a node name applies that node's sections only
        (grasp_fce_common.parameter_file's rule).
        """
        path = Path(path)
        try:
            block = parameter_block(path, "camera", node_name)
        except ParameterFileError as exc:
            raise CameraModelError(f"cannot read camera YAML: {exc}") from exc
        if not isinstance(block, dict):
            raise CameraModelError(f"{path}: no 'camera' parameter block found")
        return cls.from_params(block)

    def save(self, path: str | Path, node_key: str = "/**") -> None:
        import yaml

        doc = {node_key: {"ros__parameters": {"camera": self.to_params()}}}
        Path(path).write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))

    @classmethod
    def default(cls) -> StereoCameraModel:
        """The project's rig (same numbers as config/camera.yaml), for tests and tools without the file."""
        return cls.from_intrinsics(1280, 960, 1108.52, 1108.52, 642.31, 481.07, 0.0902, height_m=0.80)

    @classmethod
    def from_intrinsics(
        cls,
        width: int,
        height: int,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        baseline: float,
        height_m: float = 0.8,
        centre_xy: tuple[float, float] = (0.0, 0.0),
    ) -> StereoCameraModel:
        """An ideal rectified pair looking straight down, baseline along world x (downstream).

        The left optical frame: x = world x, y = -world y, z = -world z (roll pi).
        The rig's midpoint is above `centre_xy` at `height_m` above the belt.
        """
        left = PinholeCamera.from_intrinsics(width, height, fx, fy, cx, cy, 0.0, "stereo_left_optical")
        right = PinholeCamera.from_intrinsics(width, height, fx, fy, cx, cy, -fx * baseline, "stereo_right_optical")
        T = np.eye(4)
        T[:3, :3] = rotation_from_rpy(math.pi, 0.0, 0.0)
        T[:3, 3] = [centre_xy[0] - baseline / 2.0, centre_xy[1], height_m]
        return cls(left, right, T)

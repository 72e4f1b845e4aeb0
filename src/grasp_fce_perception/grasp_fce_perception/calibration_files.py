"""Camera calibration files: the ROS camera calibration YAML (left.yaml, right.yaml) and atomic writing.

Why: ROS camera drivers (camera_info_manager) and image_pipeline read and
write one YAML layout per camera; writing that layout lets a real driver
publish the calibration, and reading it lets this project's tools take a pair
from elsewhere. All output files of one calibration are first written to
temporary files next to their targets and renamed only when all are written,
so a failure leaves the files of an earlier calibration as they were.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from grasp_fce_common.parameter_file import ParameterFileError, parse_yaml_text
from grasp_fce_perception.stereo_camera_model import CameraModelError, PinholeCamera, StereoCameraModel

ROS_KEYS = ("image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
            "distortion_coefficients", "rectification_matrix", "projection_matrix")


def _matrix(values: np.ndarray, rows: int, cols: int) -> dict[str, Any]:
    return {"rows": rows, "cols": cols, "data": [float(x) for x in np.asarray(values, dtype=float).ravel()]}


def camera_info_yaml(camera: PinholeCamera, camera_name: str) -> str:
    """One camera in the ROS camera calibration YAML (as camera_calibration's ost.yaml)."""
    doc = {
        "image_width": camera.width,
        "image_height": camera.height,
        "camera_name": camera_name,
        "camera_matrix": _matrix(camera.K, 3, 3),
        "distortion_model": camera.distortion_model,
        "distortion_coefficients": _matrix(camera.D, 1, len(camera.D)),
        "rectification_matrix": _matrix(camera.R, 3, 3),
        "projection_matrix": _matrix(camera.P, 3, 4),
    }
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def camera_from_ros_yaml(data: Mapping[str, Any], where: str = "camera YAML",
                         frame_id: str = "stereo_left_optical") -> PinholeCamera:
    """PinholeCamera from a parsed ROS camera calibration YAML; CameraModelError naming the missing key."""
    if not isinstance(data, Mapping):
        raise CameraModelError(f"{where}: not a YAML mapping")
    missing = [k for k in ROS_KEYS if k not in data and k != "camera_name"]
    if missing:
        raise CameraModelError(f"{where}: missing {', '.join(missing)} (not a ROS camera calibration file)")

    def data_of(key: str) -> list[float]:
        block = data[key]
        if not isinstance(block, Mapping) or "data" not in block:
            raise CameraModelError(f"{where}: {key} needs rows, cols and data")
        return list(block["data"])

    return PinholeCamera(int(data["image_width"]), int(data["image_height"]), data_of("camera_matrix"),
                         data_of("distortion_coefficients"), data_of("rectification_matrix"),
                         data_of("projection_matrix"), str(data["distortion_model"]), frame_id)


def read_camera_info_yaml(path: str | Path, frame_id: str = "stereo_left_optical") -> PinholeCamera:
    path = Path(path)
    try:
        data = parse_yaml_text(path.read_text(), str(path))
    except (OSError, UnicodeDecodeError, ParameterFileError) as exc:
        raise CameraModelError(f"{path}: cannot read ({exc})") from exc
    return camera_from_ros_yaml(data, str(path), frame_id)


def load_stereo_pair(left_yaml: str | Path, right_yaml: str | Path,
                     world_from_left_optical: np.ndarray) -> StereoCameraModel:
    """A StereoCameraModel from a left.yaml / right.yaml pair and the pose of the rectified left frame."""
    return StereoCameraModel(read_camera_info_yaml(left_yaml, "stereo_left_optical"),
                             read_camera_info_yaml(right_yaml, "stereo_right_optical"), world_from_left_optical)


def camera_parameter_file(model: StereoCameraModel, header: str) -> str:
    """The `camera:` parameter file (config/camera.yaml layout) every node and tool of the project reads."""
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    body = yaml.safe_dump({"/**": {"ros__parameters": {"camera": model.to_params()}}}, sort_keys=False,
                          default_flow_style=None)
    return comment + body


def rectified_model(model: StereoCameraModel) -> StereoCameraModel:
    """The same rig as a driver publishing rectified images describes it (D = 0, R = I, K = P[:, :3])."""
    cams = []
    for cam in (model.left, model.right):
        cams.append(PinholeCamera(cam.width, cam.height, cam.P[:, :3], np.zeros(5), np.eye(3), cam.P,
                                  "plumb_bob", cam.frame_id))
    return StereoCameraModel(cams[0], cams[1], model.world_from_left_optical)


def write_atomically(files: Mapping[Path, str]) -> None:
    """Write every file, or none: temporaries first (same directory), then one rename each."""
    temps: list[tuple[Path, Path]] = []
    try:
        for target, text in files.items():
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
            temps.append((Path(tmp), target))
            with os.fdopen(fd, "w") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
    except BaseException:
        for tmp, _ in temps:
            tmp.unlink(missing_ok=True)
        raise
    for tmp, target in temps:
        os.replace(tmp, target)

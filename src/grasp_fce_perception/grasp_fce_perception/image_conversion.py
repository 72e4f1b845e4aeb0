"""sensor_msgs/Image and CameraInfo <-> numpy, with the checks cv_bridge would make (no cv_bridge here).

Works on any object with the message's fields, so it is tested without ROS.
Every malformed input raises ImageFormatError with a message saying what is wrong.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from grasp_fce_perception.stereo_camera_model import PinholeCamera

_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}


class ImageFormatError(ValueError):
    """An image or camera-info message that cannot be used (the message says why)."""


def colour_problem(msg: Any) -> str | None:
    """Why an image cannot be segmented by colour (None if it can): mono8 converts to RGB but
    carries no colour, and the S-channel segmentation then finds no cluster at all."""
    if str(getattr(msg, "encoding", "")).lower() == "mono8":
        return ("mono8 image has no colour: cluster segmentation needs a colour camera (rgb8, bgr8, rgba8 "
                "or bgra8)")
    return None


def image_to_rgb(msg: Any) -> np.ndarray:
    """HxWx3 uint8 RGB copy of a sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8 or mono8)."""
    enc = str(getattr(msg, "encoding", "")).lower()
    if enc not in _CHANNELS:
        raise ImageFormatError(f"unsupported encoding {msg.encoding!r} (expected rgb8; bgr8, rgba8, bgra8, mono8 "
                               "are converted)")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise ImageFormatError(f"empty image ({w}x{h})")
    ch = _CHANNELS[enc]
    if step < w * ch:
        raise ImageFormatError(f"step {step} is smaller than width * {ch} = {w * ch} bytes for {enc}")
    data = msg.data
    n = len(data)
    if n == 0:
        raise ImageFormatError("image data is empty")
    if n != step * h:
        raise ImageFormatError(f"data has {n} bytes but step * height = {step} * {h} = {step * h}")
    try:            # bytes, bytearray, array('B') (rclpy), ndarray: no copy
        buf = np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)
    except (TypeError, ValueError):
        buf = np.frombuffer(bytes(data), dtype=np.uint8)
    rows = buf.reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if enc == "rgb8":
        return rows.copy()
    if enc == "bgr8":
        return rows[:, :, ::-1].copy()
    if enc == "rgba8":
        return rows[:, :, :3].copy()
    if enc == "bgra8":
        return rows[:, :, 2::-1].copy()
    return np.repeat(rows, 3, axis=2)


def fill_image(msg: Any, rgb: np.ndarray) -> Any:
    """Write an HxWx3 uint8 array into a sensor_msgs/Image as rgb8 (header left to the caller)."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    msg.height, msg.width = int(rgb.shape[0]), int(rgb.shape[1])
    msg.encoding = "rgb8"
    msg.is_bigendian = 0
    msg.step = int(rgb.shape[1] * 3)
    msg.data = rgb.tobytes()
    return msg


def camera_from_info(msg: Any) -> PinholeCamera:
    """PinholeCamera from a sensor_msgs/CameraInfo; ImageFormatError if it is missing or inconsistent."""
    try:
        k = np.asarray(msg.k, float)
        p = np.asarray(msg.p, float)
        if int(msg.width) <= 0 or int(msg.height) <= 0:
            raise ImageFormatError(f"camera info has no image size ({msg.width}x{msg.height})")
        for name in ("k", "d", "r", "p"):
            values = np.asarray(getattr(msg, name), float).ravel()
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                raise ImageFormatError(f"camera info {name.upper()}[{int(bad[0])}] is {values[bad[0]]} "
                                       f"(every calibration value must be finite)")
        if not np.any(k) or k.size != 9:
            raise ImageFormatError("camera info K is all zero (uncalibrated camera)")
        if p.size != 12 or p[0] <= 0:
            raise ImageFormatError("camera info P is missing or has fx <= 0")
        info = {"width": int(msg.width), "height": int(msg.height), "k": list(k), "d": list(msg.d) or [0.0] * 5,
                "r": list(msg.r) if np.any(np.asarray(msg.r, float)) else list(np.eye(3).ravel()), "p": list(p),
                "distortion_model": msg.distortion_model or "plumb_bob"}
        return PinholeCamera.from_camera_info_dict(info, frame_id=str(msg.header.frame_id) or None)
    except ImageFormatError:
        raise
    except (ValueError, TypeError, AttributeError) as exc:
        raise ImageFormatError(f"camera info unusable: {exc}") from exc

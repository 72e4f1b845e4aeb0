"""Colour channels the article works in (section 2.3.1).

The S channel of HSV separates berries from the background and keeps the
berry edges (over-exposed berry tops are white, i.e. low S, so the berry rim
stands out); the Q channel of YIQ follows the stalk colour from green to brown
and is the freshness measure of Eq 27.
"""

from __future__ import annotations

import cv2
import numpy as np

# NTSC YIQ: Q = 0.211 R - 0.523 G + 0.312 B (R, G, B in 0..255).
_Q_WEIGHTS = np.array([0.211, -0.523, 0.312], dtype=np.float32)
Q_MAX = 0.523 + 0.0  # |Q| <= 0.523 * 255 for any RGB (the G weight dominates)


def check_rgb(rgb: np.ndarray, name: str = "image") -> np.ndarray:
    """Return `rgb` if it is an HxWx3 uint8 array, else raise ValueError naming the problem."""
    if not isinstance(rgb, np.ndarray):
        raise ValueError(f"{name}: expected a numpy array, got {type(rgb).__name__}")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"{name}: expected shape HxWx3, got {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"{name}: expected dtype uint8, got {rgb.dtype}")
    if rgb.shape[0] < 8 or rgb.shape[1] < 8:
        raise ValueError(f"{name}: image of {rgb.shape[1]}x{rgb.shape[0]} px is too small")
    return rgb


def saturation_channel(rgb: np.ndarray) -> np.ndarray:
    """HSV saturation, uint8 0..255 (OpenCV's S = 255 (max - min) / max)."""
    return cv2.cvtColor(check_rgb(rgb), cv2.COLOR_RGB2HSV)[:, :, 1]


def value_channel(rgb: np.ndarray) -> np.ndarray:
    """HSV value (max of R, G, B), uint8."""
    return check_rgb(rgb).max(axis=2)


def grey_channel(rgb: np.ndarray) -> np.ndarray:
    """Luma Y (ITU-R BT.601), uint8."""
    return cv2.cvtColor(check_rgb(rgb), cv2.COLOR_RGB2GRAY)


def q_channel(rgb: np.ndarray) -> np.ndarray:
    """YIQ Q as a grey value on a 0..255 scale, float32.

    Q itself lies in [-0.523, 0.523] * 255; it is mapped linearly so that
    Q = 0 (neutral) is 127.5: grey = 127.5 * (1 + Q / (0.523 * 255)). Green
    stalks sit well below 127.5, brown ones closer to it (Eq 27's freshness).
    """
    q = check_rgb(rgb).astype(np.float32) @ _Q_WEIGHTS
    return 127.5 * (1.0 + q / (Q_MAX * 255.0))


def q_grey_from_rgb_values(rgb_values: np.ndarray) -> np.ndarray:
    """Same mapping as `q_channel` for an (N, 3) array of RGB values (0..255)."""
    q = np.asarray(rgb_values, dtype=np.float32).reshape(-1, 3) @ _Q_WEIGHTS
    return 127.5 * (1.0 + q / (Q_MAX * 255.0))

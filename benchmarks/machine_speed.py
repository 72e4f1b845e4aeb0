"""A fixed workload timed next to a benchmark, so that its timing figures can be compared across days.

Why: this project's machines are shared VMs whose speed for the same code drifts by up to 3.5x
(docs/perception.md, "Speed (item 4)"): a frame time means little without the machine's speed at the
time. Two references are timed, because pure Python and OpenCV's vector code do not drift alike:

- `python_loop_s`: a pure-Python loop of 10^7 integer additions (the figure the docs quote);
- `opencv_blur_ms`: the fastest of 20 Gaussian blurs (sigma 2) of a 1280 x 960 RGB image on the
  current OpenCV thread setting.
"""

from __future__ import annotations

import time

import cv2
import numpy as np


def python_loop_s(n: int = 10_000_000) -> float:
    """Seconds for `n` additions in a pure-Python loop."""
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0


def opencv_blur_ms(repeat: int = 20) -> float:
    """Fastest of `repeat` GaussianBlur(sigma 2) passes over a fixed 1280 x 960 RGB image, ms."""
    img = np.random.default_rng(0).integers(0, 256, (960, 1280, 3), dtype=np.uint8)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        cv2.GaussianBlur(img, (0, 0), 2.0)
        best = min(best, time.perf_counter() - t0)
    return best * 1000.0


def reference() -> dict[str, float]:
    """Both references, timed now."""
    return {"python_loop_s": python_loop_s(), "opencv_blur_ms": opencv_blur_ms()}

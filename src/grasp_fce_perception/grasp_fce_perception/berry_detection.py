"""Berries of one cluster: least-squares ellipse fits -> centroids and count (section 2.3.2, Eq 24-26).

Each berry is a convex, shaded body: brightest near its centre (and at its
specular highlight), darkest at its rim where it meets its neighbours. The
cluster's grey image, smoothed at the berry scale, therefore has one maximum
per visible berry and dark valleys along the berry contours. Flooding that
relief from the maxima gives one cell per berry whose border follows the
berry contour; a least-squares ellipse fit (cv2.fitEllipse, Fitzgibbon) of
each cell's contour gives the berry centroid and size, and cells whose
ellipse is implausible (too small, too large, too elongated) are rejected.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from grasp_fce_perception.cluster_segmentation import flood_from_markers


@dataclass
class BerryConfig:
    min_diameter_px: float = 14.0
    max_diameter_px: float = 45.0
    max_axis_ratio: float = 1.8
    smooth_fraction: float = 0.12      # Gaussian sigma as a fraction of the nominal diameter
    peak_fraction: float = 0.45        # maxima closer than this * nominal diameter merge
    min_prominence: float = 2.0        # grey levels above the local floor

    @property
    def nominal_diameter_px(self) -> float:
        return 0.5 * (self.min_diameter_px + self.max_diameter_px)

    def validate(self) -> None:
        if not 0 < self.min_diameter_px < self.max_diameter_px:
            raise ValueError(f"berry diameters need 0 < min < max, got {self.min_diameter_px}, {self.max_diameter_px}")
        if self.max_axis_ratio < 1:
            raise ValueError(f"max_axis_ratio must be >= 1, got {self.max_axis_ratio}")


@dataclass
class BerryFit:
    centre: np.ndarray      # (u, v) full-image px
    axes: tuple[float, float]   # full axis lengths (major, minor), px
    angle_deg: float


def detect_berries(grey: np.ndarray, body_mask: np.ndarray, offset: tuple[int, int] = (0, 0),
                   cfg: BerryConfig | None = None) -> list[BerryFit]:
    """Fitted berry ellipses inside `body_mask` (bool crop, same shape as `grey`, at `offset`)."""
    cfg = cfg or BerryConfig()
    if not body_mask.any():
        return []
    nominal = cfg.nominal_diameter_px
    g = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), max(cfg.smooth_fraction * nominal, 0.8))
    k = max(int(cfg.peak_fraction * nominal) | 1, 3)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    local_max = g >= cv2.dilate(g, kernel) - 1e-4
    floor = cv2.erode(g, kernel)
    peaks = local_max & body_mask & ((g - floor) >= cfg.min_prominence)
    n, lab = cv2.connectedComponents(peaks.astype(np.uint8), connectivity=8)
    if n <= 1:
        return []
    markers = np.zeros(lab.shape, np.int32)
    markers[peaks] = lab[peaks]
    relief = g - float(g[body_mask].min())
    # full resolution up to 40,000 px: berry cells are small and their outlines give the ellipses
    cells = flood_from_markers(relief, markers, body_mask.astype(bool), levels=32, coarse_above_px=40000)
    fits: list[BerryFit] = []
    off = np.asarray(offset, float)
    from scipy import ndimage

    h, w = cells.shape
    # each cell inside its own box (1 px margin: the same outline as in the whole crop)
    for i, box in enumerate(ndimage.find_objects(cells, max_label=n - 1), start=1):
        if box is None:
            continue
        y0, x0 = max(box[0].start - 1, 0), max(box[1].start - 1, 0)
        cell = (cells[y0:min(box[0].stop + 1, h), x0:min(box[1].stop + 1, w)] == i).astype(np.uint8)
        if cell.sum() < 0.25 * np.pi * (cfg.min_diameter_px / 2) ** 2:
            continue
        cnts, _ = cv2.findContours(cell, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = max(cnts, key=len) + np.array([x0, y0], np.int32)
        if len(c) < 6:
            continue
        (cu, cv_), (a1, a2), ang = cv2.fitEllipse(c)
        major, minor = max(a1, a2), min(a1, a2)
        if minor <= 0 or major > cfg.max_diameter_px or minor < cfg.min_diameter_px * 0.6:
            continue
        if major / minor > cfg.max_axis_ratio:
            continue
        iu, iv = round(cu), round(cv_)
        if not (0 <= iv < body_mask.shape[0] and 0 <= iu < body_mask.shape[1]) or not body_mask[iv, iu]:
            continue
        fits.append(BerryFit(centre=np.array([cu, cv_]) + off, axes=(float(major), float(minor)), angle_deg=float(ang)))
    return fits

"""Depth of stalk points from the rectified stereo pair (section 2.3.2: "depth of the stalk").

Matching is done along the epipolar line (same row in a rectified pair): a
patch around a left-image stalk point is compared with the right image by
masked sum of squared differences, the mask keeping only stalk pixels, so the
belt seen beside a thin stalk (at another depth) does not pull the match. The
minimum is refined to sub-pixel by a parabola. Samples along the stalk are
combined by a robust straight-line fit of disparity against arc length: for a
straight 3D segment, disparity (proportional to inverse depth) is exactly
affine in the image coordinate along it, so the fit is the right model and
gives the disparities of the end points A and B even where B is partly hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class StereoMatchConfig:
    patch_radius_px: int = 7
    samples: int = 9                 # stalk samples between A and B
    sample_margin: float = 0.1       # keep samples away from the ends (fraction of the length)
    min_valid_samples: int = 3
    max_residual_px: float = 1.5     # robust fit: samples further than this from the line are dropped

    def validate(self) -> None:
        if self.patch_radius_px < 2:
            raise ValueError(f"patch_radius_px must be >= 2, got {self.patch_radius_px}")
        if self.samples < 2:
            raise ValueError(f"samples must be >= 2, got {self.samples}")
        if not 0.0 <= self.sample_margin < 0.5:
            raise ValueError(f"sample_margin must be in [0, 0.5), got {self.sample_margin}")


def match_disparity(left: np.ndarray, right: np.ndarray, uv: np.ndarray, d_min: float, d_max: float,
                    radius: int, mask: np.ndarray | None = None) -> tuple[float, float]:
    """Sub-pixel disparity of left pixel `uv` by masked SSD along its row; (nan, inf) when out of range.

    `left`/`right`: images (HxW or HxWxC, uint8 or float32; the patches are matched in float32)
    of a rectified pair; `mask`: bool
    image of the pixels that belong to the matched object (None = whole patch).
    Returns (disparity, normalised SSD at the minimum).
    """
    h, w = left.shape[:2]
    u, v = round(float(uv[0])), round(float(uv[1]))
    dmin, dmax = int(np.floor(d_min)), int(np.ceil(d_max))
    if v - radius < 0 or v + radius >= h or u - radius < 0 or u + radius >= w:
        return float("nan"), float("inf")
    c0 = u - dmax - radius
    c1 = u - dmin + radius + 1
    if c0 < 0:
        dmax = u - radius
        c0 = 0
    if c1 > w or dmax - dmin < 2:
        return float("nan"), float("inf")
    templ = left[v - radius:v + radius + 1, u - radius:u + radius + 1].astype(np.float32)
    strip = right[v - radius:v + radius + 1, c0:c1].astype(np.float32)
    if mask is not None:
        m = mask[v - radius:v + radius + 1, u - radius:u + radius + 1].astype(np.float32)
        if m.sum() < 4:
            m = np.ones_like(m)
        if templ.ndim == 3:
            m = np.repeat(m[:, :, None], templ.shape[2], axis=2)
        res = cv2.matchTemplate(strip, templ, cv2.TM_SQDIFF, mask=m).ravel()
        norm = float(m.sum())
    else:
        res = cv2.matchTemplate(strip, templ, cv2.TM_SQDIFF).ravel()
        norm = float(templ.size)
    res = np.where(np.isfinite(res), res, np.inf)
    k = int(np.argmin(res))
    sub = 0.0
    if 0 < k < len(res) - 1 and np.isfinite(res[k - 1]) and np.isfinite(res[k + 1]):
        den = res[k - 1] - 2 * res[k] + res[k + 1]
        if den > 0:
            sub = 0.5 * (res[k - 1] - res[k + 1]) / den
    # result index k: template centre at column c0 + k + radius -> disparity u - that
    disp = u - (c0 + k + sub + radius)
    return float(disp), float(res[k] / max(norm, 1.0))


def stalk_disparities(left: np.ndarray, right: np.ndarray, p_a: np.ndarray, p_b: np.ndarray,
                      stalk_mask: np.ndarray, d_range: tuple[float, float],
                      cfg: StereoMatchConfig | None = None) -> tuple[float, float, int]:
    """Disparities at A and B from samples along the stalk; (nan, nan, 0) when too few matches.

    Returns (d_a, d_b, number of samples used).
    """
    cfg = cfg or StereoMatchConfig()
    ts = np.linspace(cfg.sample_margin, 1.0 - cfg.sample_margin, cfg.samples)
    pts = p_b[None, :] + ts[:, None] * (p_a - p_b)[None, :]
    disp = np.full(len(ts), np.nan)
    for i, p in enumerate(pts):
        disp[i], _ = match_disparity(left, right, p, d_range[0], d_range[1], cfg.patch_radius_px, stalk_mask)
    ok = np.isfinite(disp)
    if ok.sum() < cfg.min_valid_samples:
        return float("nan"), float("nan"), int(ok.sum())
    for _ in range(3):           # iterate a least-squares line, dropping outliers
        A = np.column_stack([ts[ok], np.ones(ok.sum())])
        coef, *_ = np.linalg.lstsq(A, disp[ok], rcond=None)
        resid = np.abs(disp - (coef[0] * ts + coef[1]))
        new_ok = np.isfinite(disp) & (resid <= max(cfg.max_residual_px, 2.5 * np.nanmedian(resid[ok])))
        if new_ok.sum() < cfg.min_valid_samples or (new_ok == ok).all():
            break
        ok = new_ok
    d_b = float(coef[1])
    d_a = float(coef[0] + coef[1])
    return d_a, d_b, int(ok.sum())

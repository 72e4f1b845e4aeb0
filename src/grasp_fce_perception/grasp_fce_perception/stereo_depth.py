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

from collections.abc import Callable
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


def stalk_disparity_samples(left: np.ndarray, right: np.ndarray, p_a: np.ndarray, p_b: np.ndarray,
                            stalk_mask: np.ndarray, d_range: tuple[float, float],
                            cfg: StereoMatchConfig | None = None,
                            on_pixels: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(t, disparity) of the samples between B (t = 0) and A (t = 1); NaN where a sample did not match.

    `on_pixels` ((N, 2) u, v of the stalk): each sample moves to the stalk pixel nearest its point on
    the chord B-A, so a bent stalk is matched on itself and not on the belt inside its bend (t stays
    the chord parameter of that pixel)."""
    cfg = cfg or StereoMatchConfig()
    ts = np.linspace(cfg.sample_margin, 1.0 - cfg.sample_margin, cfg.samples)
    pts = p_b[None, :] + ts[:, None] * (p_a - p_b)[None, :]
    if on_pixels is not None and len(on_pixels):
        px = np.asarray(on_pixels, float).reshape(-1, 2)
        near = np.argmin(((pts[:, None, :] - px[None, :, :]) ** 2).sum(axis=2), axis=1)
        if len(np.unique(near)) >= cfg.min_valid_samples:     # else the pixels cover one end only: the chord
            pts = px[near]
            ab = p_a - p_b
            ts = (pts - p_b) @ ab / max(float(ab @ ab), 1e-9)
    disp = np.full(len(ts), np.nan)
    for i, p in enumerate(pts):
        disp[i], _ = match_disparity(left, right, p, d_range[0], d_range[1], cfg.patch_radius_px, stalk_mask)
    return ts, disp


def fit_stalk_disparities(ts: np.ndarray, disp: np.ndarray, cfg: StereoMatchConfig | None = None,
                          accept: Callable[[float, float], bool] | None = None) -> tuple[float, float, int]:
    """Disparities at A (t = 1) and B (t = 0) by a robust straight-line fit of the samples (module
    docstring); (nan, nan, n) when fewer than `min_valid_samples` agree on an accepted line.

    Candidate lines: through every pair of samples, and level through every sample (9 samples: 45
    lines); the one that most samples lie within `max_residual_px` of, among those whose end
    disparities `accept(d_a, d_b)` allows (e.g. a stalk above the belt and within the stereo range),
    is refitted by least squares on its samples. Why: when the samples near B match a higher surface
    behind the stalk (the body it enters), a least-squares start is pulled there and cannot drop
    them, while the candidate search keeps the samples that agree on a possible stalk."""
    cfg = cfg or StereoMatchConfig()
    ok = np.isfinite(disp)
    t, d = ts[ok], disp[ok]
    if len(t) < cfg.min_valid_samples:
        return float("nan"), float("nan"), len(t)
    lines = [(0.0, float(v)) for v in d]                       # (slope, disparity at t = 0)
    for i in range(len(t)):
        for j in range(i + 1, len(t)):
            if abs(t[j] - t[i]) > 1e-6:
                slope = (d[j] - d[i]) / (t[j] - t[i])
                lines.append((float(slope), float(d[i] - slope * t[i])))
    best, best_key = None, None
    for slope, d0 in lines:
        resid = np.abs(d - (d0 + slope * t))
        inl = resid <= cfg.max_residual_px
        key = (int(inl.sum()), -float(resid[inl].sum()))
        if (best_key is None or key > best_key) and (accept is None or accept(d0 + slope, d0)):
            best, best_key = inl, key
    if best is None or best.sum() < cfg.min_valid_samples:
        return float("nan"), float("nan"), 0 if best is None else int(best.sum())
    if np.ptp(t[best]) > 1e-6:
        coef, *_ = np.linalg.lstsq(np.column_stack([t[best], np.ones(best.sum())]), d[best], rcond=None)
        d_a, d_b = float(coef[0] + coef[1]), float(coef[1])
        if accept is None or accept(d_a, d_b):
            return d_a, d_b, int(best.sum())
    v = float(np.median(d[best]))                              # the refit left what is possible: level
    return v, v, int(best.sum())


def stalk_disparities(left: np.ndarray, right: np.ndarray, p_a: np.ndarray, p_b: np.ndarray,
                      stalk_mask: np.ndarray, d_range: tuple[float, float],
                      cfg: StereoMatchConfig | None = None,
                      on_pixels: np.ndarray | None = None,
                      accept: Callable[[float, float], bool] | None = None) -> tuple[float, float, int]:
    """Disparities at A and B from samples along the stalk; (nan, nan, 0) when too few matches.

    Returns (d_a, d_b, number of samples used).
    """
    ts, disp = stalk_disparity_samples(left, right, p_a, p_b, stalk_mask, d_range, cfg, on_pixels)
    return fit_stalk_disparities(ts, disp, cfg, accept)

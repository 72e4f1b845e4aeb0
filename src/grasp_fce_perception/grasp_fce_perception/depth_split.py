"""Splitting stacked clusters by height (a cue the article's monocular contour rules lack).

A cluster resting on another lies a berry layer or more above it, so along the
upper cluster's outline the height seen by the stereo pair jumps by tens of
mm, while inside one cluster it changes smoothly (berries follow the support
with a bounded slope). A dense semi-global disparity map (OpenCV SGBM, at half
resolution for speed) gives the height above the belt; pixels where the height
gradient exceeds `jump_mm_per_px` are cut, the remaining cores of at least
`min_area_px` seed the clusters, and every pixel of the region goes to the
core it reaches first (breadth-first growth inside the region).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from grasp_fce_perception.cluster_segmentation import SegmentationConfig, split_region
from grasp_fce_perception.label_fill import nearest_label_fill
from grasp_fce_perception.stereo_camera_model import StereoCameraModel

_SGBM_MODES = {"3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY, "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
               "hh4": cv2.STEREO_SGBM_MODE_HH4}
RANGE_MODES = ("full", "adaptive")     # DepthSplitConfig.range_mode (stereo.height_map_range)


@dataclass
class DepthSplitConfig:
    enabled: bool = True
    scale: float = 0.5                 # disparity map resolution relative to the image
    block_size: int = 5
    sgbm_mode: str = "sgbm"            # OpenCV SGBM paths: "sgbm" (5 paths) | "3way" (MODE_SGBM_3WAY) | "hh4".
    #                                    3way: same height error (median 4.1 vs 4.2 mm) in 0.72 the time, but the
    #                                    split then keeps fewer clusters apart (cluster_features own stalk 75 -> 56 %)
    jump_mm_per_px: float = 2.5        # height gradient (mm per full-res px) that marks an occlusion edge
    edge_dilate_px: int = 3
    merge_height_mm: float = 12.0      # adjacent pieces closer than this in height across their border merge
    merge_colour: float = 4.0          # ... and closer than this in mean Lab (a*, b*)
    border_band_px: int = 6
    stalk_anchors: bool = True         # one stalk per cluster: pieces holding different stalks never merge
    min_border_px: int = 20
    pad_left_edge: bool = True         # pad the crops so SGBM's unmatched left band misses the piles (height_map)
    range_mode: str = "full"           # SGBM search range: full (belt to max_height_mm) | adaptive (to the pile's top
    #                                    + margin: ~15 % off the map, the line sorts about as many, docs/perception.md)
    range_margin_mm: float = 40.0      # adaptive: searched this far above the pile's top (pile_top_mm)
    top_percentile: float = 99.9       # adaptive: the pile's top is this percentile of a coarse pass's heights

    def validate(self) -> None:
        if not 0.1 <= self.scale <= 1.0:
            raise ValueError(f"depth split scale must be in [0.1, 1], got {self.scale}")
        if self.block_size < 3 or self.block_size % 2 == 0:
            raise ValueError(f"depth split block_size must be odd and >= 3, got {self.block_size}")
        if self.sgbm_mode not in _SGBM_MODES:
            raise ValueError(f"depth split sgbm_mode must be one of {sorted(_SGBM_MODES)}, got {self.sgbm_mode!r}")
        if self.jump_mm_per_px <= 0:
            raise ValueError(f"jump_mm_per_px must be > 0, got {self.jump_mm_per_px}")
        if self.range_mode not in RANGE_MODES:
            raise ValueError(f"height map range_mode must be one of {list(RANGE_MODES)}, got {self.range_mode!r}")
        if not 0.0 < self.range_margin_mm <= 1000.0:
            raise ValueError(f"height map range_margin_mm must be in (0, 1000], got {self.range_margin_mm}")
        if not 50.0 <= self.top_percentile <= 100.0:
            raise ValueError(f"height map top_percentile must be in [50, 100], got {self.top_percentile}")


def height_map(left_rgb: np.ndarray, right_rgb: np.ndarray, stereo: StereoCameraModel, max_height_mm: float,
               cfg: DepthSplitConfig, roi: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """Height above the belt (mm, float32, NaN where unmatched) of every left pixel, from SGBM.

    `roi` (x, y, w, h, left image px): only this box is matched (the clusters' bounding box;
    the right image is taken wide enough for the whole search range) and the rest is NaN.
    Disparity and height are computed at `cfg.scale` and brought to full size at the end.

    With `cfg.range_mode` "adaptive" the search runs from the belt up to the pile's own top
    (pile_top_mm, a pass at half that scale) plus `cfg.range_margin_mm`, never above
    `max_height_mm`: SGBM's time grows with the number of disparities searched, and the
    range up to 450 mm is twice what a pile of 200 mm needs. The crop stays the whole range's,
    so "full" gives the heights of the code before the option to the bit, and "adaptive" the
    same heights within 2 mm at 99.6 % or more of a frame's cluster pixels (docs/perception.md,
    "Thirty-first round")."""
    search = None
    if cfg.range_mode == "adaptive":
        top = pile_top_mm(left_rgb, right_rgb, stereo, max_height_mm, cfg, roi)
        if np.isfinite(top):
            search = max(top, 0.0) + cfg.range_margin_mm
    heights, (y0, y1, x0, x1, ox) = _sgbm_heights(left_rgb, right_rgb, stereo, max_height_mm, cfg, roi, cfg.scale,
                                                  search)
    H, W = left_rgb.shape[:2]
    out = np.full((H, W), np.nan, np.float32)
    out[y0:y1, x0:x1] = cv2.resize(heights, (x1 - ox, y1 - y0), interpolation=cv2.INTER_NEAREST)[:, x0 - ox:]
    return out


def pile_top_mm(left_rgb: np.ndarray, right_rgb: np.ndarray, stereo: StereoCameraModel, max_height_mm: float,
                cfg: DepthSplitConfig, roi: tuple[int, int, int, int] | None = None) -> float:
    """The pile's top (mm above the belt; NaN when nothing matched): the `cfg.top_percentile`
    of the matched heights of a pass at half of `cfg.scale` over the whole range.

    That pass costs about an eighth of the full one (a quarter of the pixels, half the
    disparities). The percentile, not the maximum, so that a few wrong matches above the pile
    do not widen the range; SGBM's speckle filter has removed most of them already."""
    heights, _ = _sgbm_heights(left_rgb, right_rgb, stereo, max_height_mm, cfg, roi, 0.5 * cfg.scale)
    valid = heights[np.isfinite(heights)]
    return float(np.percentile(valid, cfg.top_percentile)) if valid.size else float("nan")


def _sgbm_heights(left_rgb: np.ndarray, right_rgb: np.ndarray, stereo: StereoCameraModel, max_height_mm: float,
                  cfg: DepthSplitConfig, roi: tuple[int, int, int, int] | None, s: float,
                  search_height_mm: float | None = None) -> tuple[np.ndarray, tuple[int, int, int, int, int]]:
    """SGBM heights (mm, NaN unmatched) at scale `s` of the (padded) crop round `roi`, and the
    crop in image px: (y0, y1, x0, x1, ox), ox = x0 minus the left padding.

    SGBM leaves the first minDisparity + numDisparities columns of its input unmatched (~310 px
    at the full range). Where the image has fewer columns left of the box than that, both crops are
    padded on the left (edge pixels repeated) so that the band falls on the padding: a pile near the
    image's left edge gets its heights wherever its right-image match lies inside the right image
    (it was NaN there, and the planner, the height split and the pile order saw no berries:
    docs/perception.md, "Fourteenth round").

    `search_height_mm` (below `max_height_mm`) narrows the disparities searched, not the crop: the
    image is resampled exactly as for the whole range (a crop of another width is resampled at a
    slightly other scale, and its heights differed by more than 2 mm at 10-25 % of the pixels of
    some frames), so the heights inside the narrower range are nearly those of the whole one."""
    H, W = left_rgb.shape[:2]
    d_lo_full, d_hi_full = stereo.search_disparities(max_height_mm)
    pad = 48              # SGBM's path costs need context beyond the clusters
    rx, ry, rw, rh = (0, 0, W, H) if roi is None else (int(roi[0]), int(roi[1]), int(roi[2]), int(roi[3]))
    want_x0 = rx - pad - int(np.ceil(d_hi_full)) - 16
    x0 = max(want_x0, 0)
    lpad = max(-want_x0, 0) if cfg.pad_left_edge else 0
    step = round(1.0 / s)
    if lpad and abs(1.0 / s - step) < 1e-6:
        lpad = -(-lpad // step) * step               # whole SGBM pixels: the image keeps its sampling phase
    y0, x1, y1 = (0, W, H) if roi is None else (max(ry - pad, 0), min(rx + rw + pad, W), min(ry + rh + pad, H))
    ox = x0 - lpad                                   # the (padded) crop's first column in image px
    if search_height_mm is not None and search_height_mm < max_height_mm:
        # the crop stays the whole range's (see above); SGBM then also matches the columns left of the box
        # that the narrower range's band no longer covers, which costs part of the saving
        d_hi_full = stereo.search_disparities(search_height_mm)[1]
    lg = cv2.cvtColor(left_rgb[y0:y1, x0:x1], cv2.COLOR_RGB2GRAY)
    rg = cv2.cvtColor(right_rgb[y0:y1, x0:x1], cv2.COLOR_RGB2GRAY)
    if lpad:
        lg = cv2.copyMakeBorder(lg, 0, 0, lpad, 0, cv2.BORDER_REPLICATE)
        rg = cv2.copyMakeBorder(rg, 0, 0, lpad, 0, cv2.BORDER_REPLICATE)
    cw = x1 - ox                                     # crop width incl. the padding
    if s != 1.0:
        lg = cv2.resize(lg, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        rg = cv2.resize(rg, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    sy = (y1 - y0) / lg.shape[0]
    sx = cw / lg.shape[1]
    d_lo = d_lo_full / sx - 3
    d_hi = d_hi_full / sx + 3
    min_d = int(np.floor(d_lo))
    num = int(np.ceil((d_hi - min_d) / 16.0)) * 16
    b = cfg.block_size
    sgbm = cv2.StereoSGBM_create(minDisparity=min_d, numDisparities=max(num, 16), blockSize=b, P1=8 * b * b,
                                 P2=32 * b * b, uniquenessRatio=5, speckleWindowSize=50, speckleRange=2,
                                 mode=_SGBM_MODES[cfg.sgbm_mode])
    disp = sgbm.compute(lg, rg).astype(np.float32) / 16.0 * sx
    disp[disp < min_d * sx] = np.nan
    if lpad:
        # a match on the padding is none: the point's right-image view lies off the image
        u_full = ox + (np.arange(disp.shape[1], dtype=np.float32) + 0.5) * sx - 0.5
        disp[(u_full[None, :] - disp) < 0.5 * b * sx] = np.nan
    z = stereo.depth_from_disparity(disp).astype(np.float32)
    # world z of the back-projected pixel (at the pixel's full-resolution position):
    # row 2 of world_from_left_optical applied to (x, y, z)
    h, w = disp.shape
    T = stereo.world_from_left_optical
    us = ((ox + (np.arange(w, dtype=np.float32) + 0.5) * sx - 0.5 - stereo.left.cx) / stereo.left.fx)[None, :]
    vs = ((y0 + (np.arange(h, dtype=np.float32) + 0.5) * sy - 0.5 - stereo.left.cy) / stereo.left.fy)[:, None]
    height = (T[2, 0] * us * z + T[2, 1] * vs * z + T[2, 2] * z + T[2, 3]) * 1000.0
    height = np.where(np.isfinite(z), height, np.nan).astype(np.float32)
    return height, (y0, y1, x0, x1, ox)


def _smoothed_height(height: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised Gaussian smoothing of the valid heights inside `mask` (NaNs and the belt do not pull)."""
    hm = np.where(np.isfinite(height) & mask, height, 0.0).astype(np.float32)
    valid = (np.isfinite(height) & mask).astype(np.float32)
    num = cv2.GaussianBlur(hm, (0, 0), 2.0)
    den = cv2.GaussianBlur(valid, (0, 0), 2.0)
    return np.where(den > 0.2, num / np.maximum(den, 1e-6), np.nan).astype(np.float32), den


def split_by_height(mask: np.ndarray, height: np.ndarray, colour_ab: np.ndarray | None, cfg: DepthSplitConfig,
                    seg_cfg: SegmentationConfig,
                    anchors: list[np.ndarray] | Callable[[], list[np.ndarray]] | None = None) -> np.ndarray:
    """Label image (0 = outside, 1..k) of one region (bool crop) split at occlusion edges.

    1. over-segment: cut the region where the height gradient exceeds `jump_mm_per_px` and
       split the rest at its necks (distance-map cores), so that each piece is one cluster;
    2. merge adjacent pieces whose heights on either side of their common border differ by
       less than `merge_height_mm` and whose mean colours (Lab a*, b*) differ by less than
       `merge_colour`: only a real occlusion edge (a cluster lying on another) separates;
    3. `anchors` (crop (u, v) of stalk feet, one per visible stalk) forbid merges: one
       cluster has one stalk, so two pieces holding two different stalks stay apart. A callable
       is called only when the region has pieces to merge (finding the feet costs a stalk search).

    `colour_ab` may be uint8 (it is averaged per piece in float).
    """
    hs, den = _smoothed_height(height, mask)
    hz = np.nan_to_num(hs, nan=0.0)
    g = np.hypot(cv2.Sobel(hz, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(hz, cv2.CV_32F, 0, 1, ksize=3)) / 8.0
    edges = (g > cfg.jump_mm_per_px) & (den > 0.5) & mask
    if cfg.edge_dilate_px > 0:
        k = 2 * cfg.edge_dilate_px + 1
        edges = cv2.dilate(edges.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    if not edges.any():
        return mask.astype(np.int32)      # no occlusion edge: segmentation's neck split stands
    pieces = split_region(mask & ~edges, seg_cfg)
    pieces = nearest_label_fill(pieces, mask.astype(bool))
    k = int(pieces.max())
    if k <= 1:
        return mask.astype(np.int32)
    from scipy import ndimage

    band = np.ones((2 * cfg.border_band_px + 1,) * 2, np.uint8)
    grown = [cv2.dilate((pieces == i).astype(np.uint8), band).astype(bool) for i in range(1, k + 1)]
    ab = [None] * k
    if colour_ab is not None:
        # every piece's mean colour from one bincount per channel (was a mask and a mean per piece);
        # the float32 quotient of the exact sums, as numpy's float32 mean of uint8 values gives
        flat = pieces.ravel()
        n = np.bincount(flat, minlength=k + 1)[1:].astype(np.float32)
        sums = np.stack([np.bincount(flat, weights=colour_ab[:, :, c].ravel(), minlength=k + 1)[1:]
                         for c in range(colour_ab.shape[2])], axis=1).astype(np.float32)
        with np.errstate(invalid="ignore", divide="ignore"):
            ab = list(sums / n[:, None])
    # a pair's border sides lie where one piece's box meets the other's grown by the band
    boxes = ndimage.find_objects(pieces, max_label=k)
    bb = cfg.border_band_px
    pairs = []
    for i in range(k):
        for j in range(i + 1, k):
            win = (slice(None), slice(None))
            if cfg.min_border_px > 0:      # else even pieces apart are compared
                if boxes[i] is None or boxes[j] is None:
                    continue
                y0 = max(boxes[i][0].start, boxes[j][0].start) - bb
                y1 = min(boxes[i][0].stop, boxes[j][0].stop) + bb
                x0 = max(boxes[i][1].start, boxes[j][1].start) - bb
                x1 = min(boxes[i][1].stop, boxes[j][1].stop) + bb
                if y0 >= y1 or x0 >= x1:
                    continue
                win = (slice(max(y0, 0), y1), slice(max(x0, 0), x1))
            side_i = (pieces[win] == i + 1) & grown[j][win]
            side_j = (pieces[win] == j + 1) & grown[i][win]
            if side_i.sum() < cfg.min_border_px or side_j.sum() < cfg.min_border_px:
                continue
            hi, hj = hs[win][side_i], hs[win][side_j]
            hi, hj = hi[np.isfinite(hi)], hj[np.isfinite(hj)]
            dh = abs(float(np.median(hi)) - float(np.median(hj))) if hi.size and hj.size else 0.0
            dc = float(np.linalg.norm(ab[i] - ab[j])) if ab[i] is not None else 0.0
            if dh < cfg.merge_height_mm and dc < cfg.merge_colour:
                pairs.append((dh, i, j))
    parent = list(range(k))
    owned: dict[int, set[int]] = {i: set() for i in range(k)}
    if callable(anchors):
        # the anchors only forbid merges: with no pair to merge the stalk search is not needed
        anchors = anchors() if pairs else []
    for n_anchor, (u, v) in enumerate(anchors or []):
        iu = int(np.clip(round(float(u)), 0, mask.shape[1] - 1))
        iv = int(np.clip(round(float(v)), 0, mask.shape[0] - 1))
        if pieces[iv, iu] > 0:
            owned[int(pieces[iv, iu]) - 1].add(n_anchor)

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for _, i, j in sorted(pairs):
        ri, rj = find(i), find(j)
        if ri == rj or (owned[ri] and owned[rj] and owned[ri] != owned[rj]):
            continue
        parent[rj] = ri
        owned[ri] |= owned[rj]
    roots = sorted({find(i) for i in range(k)})
    remap = np.zeros(k + 1, np.int32)
    for i in range(k):
        remap[i + 1] = roots.index(find(i)) + 1
    out = remap[pieces]
    # pieces too small to be a cluster (a raised stalk cut off at its height jump, a loose
    # berry) belong to the neighbour they touch, not to nothing
    sizes = np.bincount(out.ravel(), minlength=len(roots) + 1)
    small = [i for i in range(1, len(roots) + 1) if sizes[i] < seg_cfg.min_cluster_area_px]
    if small and len(small) < len(roots):
        keep = out.copy()
        keep[np.isin(out, small)] = 0
        out = nearest_label_fill(keep, mask.astype(bool))
        used = np.unique(out[out > 0])
        relabel = np.zeros(int(out.max()) + 1, np.int32)
        relabel[used] = np.arange(1, len(used) + 1)
        out = relabel[out]
    return out

"""Stalks lying over other clusters' berries: found by colour and stereo height, given to the
stalk-less region at their foot.

Why: a cluster lying on top of others carries its stalk over their berries (a stiff rod held
at its foot, kept above what is under it), so the stalk is inside the foreground and is no thin
appendage of any region: the per-region detector (stalk_detection) cannot see it. That top
cluster is the one the closed loop must pick first, and the one it pins cannot be picked before
it (docs/perception.md, "Stalks over berries").

Three tests tell such a stalk from the rachis and the dark gaps between berries (measured on
rendered piles, docs/perception.md): its colour (r, g chromaticity away from the berries' and
darker than them), a straight run of at least `min_length_px` (Hough segments of that mask), and
its height: it lies ON the berries, so its own stereo height (masked SSD along it) is above the
median height of the berries beside it, while a rachis seen between berries is below them.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from grasp_fce_perception.stalk_detection import StalkConfig, StalkObservation, detect_stalk
from grasp_fce_perception.stereo_depth import match_disparity


@dataclass(frozen=True)
class OverlyingConfig:
    """Pixel-scale settings (the pipeline converts the mm values of PerceptionConfig)."""

    chroma: float = 0.02          # min (r, g) chromaticity distance from the region's bright berries
    darkening: float = 20.0       # Lab L at least this far below the region's median
    min_length_px: float = 50.0   # straight run of the stalk over the berries
    max_gap_px: int = 4           # gaps bridged along a run (highlights on the stalk)
    min_rise_mm: float = 4.5      # the run's stereo height above the median of the berries beside it
    inner_share: float = 0.5      # share of the run inside the foreground (not over the belt)
    band_px: int = 9              # band round the run that holds its pixels
    foot_reach_px: float = 10.0   # the foot end lies this close to its region
    ring_px: int = 7              # berries beside the run: a ring this far out from the band
    patch_radius_px: int = 7      # stereo patch of the height samples


@dataclass
class OverlyingStalk:
    """A run of stalk over berries (full-image pixels)."""

    p0: np.ndarray                 # (u, v) one end
    p1: np.ndarray                 # (u, v) the other end
    pixels: np.ndarray             # (N, 2) int u, v of its stalk-coloured pixels in the band
    height_mm: float               # its stereo height above the belt
    rise_mm: float                 # above the median height of the berries beside it
    ends_height_mm: tuple[float, float]   # stereo height near p0, near p1
    polyline: np.ndarray | None = None    # (K, 2) the tracked centre line, p0 ... p1


def stalk_colour_mask(rgb: np.ndarray, labels: np.ndarray, light: np.ndarray,
                      cfg: OverlyingConfig, chroma: np.ndarray | None = None) -> np.ndarray:
    """Pixels of each region whose chromaticity is away from its bright berries' and that are darker.

    Each region is measured against its own berries, so per-cluster colour differences and a
    coloured belt do not matter; the regions' boxes bound the work."""
    from scipy import ndimage

    out = np.zeros(labels.shape, bool)
    if not labels.any():
        return out
    if chroma is None:
        px = rgb.astype(np.float32) + 1.0
        chroma = px[:, :, :2] / px.sum(axis=2, keepdims=True)
    chrom = chroma
    li = light.astype(np.float32)
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None:
            continue
        m = labels[sl] == k
        lr = li[sl]
        l_med = float(np.median(lr[m]))
        bright = m & (lr > l_med)
        if bright.sum() < 20:
            continue
        cr = chrom[sl]
        c0 = np.median(cr[bright], axis=0)
        dist2 = (cr[:, :, 0] - c0[0]) ** 2 + (cr[:, :, 1] - c0[1]) ** 2
        out[sl] |= m & (dist2 > cfg.chroma ** 2) & (lr < l_med - cfg.darkening)
    return out


def _follow(mask: np.ndarray, end: np.ndarray, direction: np.ndarray, max_gap_px: int,
            max_len_px: float, step: float = 2.0) -> np.ndarray:
    """Points tracked from `end` along the mask in about `direction` (a stalk bends; a Hough run
    covers its straight part only): each step tries five headings within +-24 degrees and takes
    the one landing on most mask pixels; stops after `max_gap_px` without mask."""
    h, w = mask.shape
    d = direction / max(float(np.linalg.norm(direction)), 1e-9)
    p = end.astype(float).copy()
    path: list[np.ndarray] = []
    gap = 0.0
    while len(path) * step < max_len_px:
        best, best_score, best_d = None, -1, d
        for a in (-0.42, -0.21, 0.0, 0.21, 0.42):
            c, s_ = np.cos(a), np.sin(a)
            nd = np.array([c * d[0] - s_ * d[1], s_ * d[0] + c * d[1]])
            q = p + step * nd
            u, v = round(float(q[0])), round(float(q[1]))
            if not (1 <= u < w - 1 and 1 <= v < h - 1):
                continue
            score = int(mask[v - 1:v + 2, u - 1:u + 2].sum())
            if score > best_score or (score == best_score and a == 0.0):
                best, best_score, best_d = q, score, nd
        if best is None:
            break
        gap = 0.0 if best_score >= 3 else gap + step
        if gap > max_gap_px:
            break
        # heading: a slow average, so one noisy step does not turn the track
        d = 0.7 * d + 0.3 * best_d
        d /= max(float(np.linalg.norm(d)), 1e-9)
        p = best
        path.append(p.copy())
    # drop the trailing gap
    while path and gap > 0:
        path.pop()
        gap -= step
    return np.asarray(path, float).reshape(-1, 2)


def _line_pixels(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    n = int(np.ceil(np.linalg.norm(p1 - p0))) + 1
    return np.rint(p0[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (p1 - p0)[None, :]).astype(int)


def find_overlying_stalks(left: np.ndarray, right: np.ndarray, labels: np.ndarray, light: np.ndarray,
                          heights: np.ndarray, height_of_disparity: Callable[[float], float],
                          d_range: tuple[float, float], cfg: OverlyingConfig | None = None,
                          exclude: np.ndarray | None = None,
                          chroma: np.ndarray | None = None) -> list[OverlyingStalk]:
    """Runs of stalk lying over berries in a rectified pair.

    `labels`: the region labels; `light`: Lab L of the left image; `heights`: SGBM height above
    the belt (mm, NaN unmatched); `height_of_disparity`: disparity -> height above the belt (mm);
    `exclude`: bool image of stalks already found (their runs are not reported again); `chroma`:
    the left image's (r, g) chromaticity if already computed."""
    cfg = cfg or OverlyingConfig()
    if not labels.any():
        return []
    # everything inside the clusters' box (+ a margin for the rings): full-frame passes cost
    bx, by, bw, bh = cv2.boundingRect((labels > 0).astype(np.uint8))
    m = cfg.band_px + 2 * cfg.ring_px + 4
    x0, y0 = max(bx - m, 0), max(by - m, 0)
    x1, y1 = min(bx + bw + m, labels.shape[1]), min(by + bh + m, labels.shape[0])
    box = (slice(y0, y1), slice(x0, x1))
    runs = _find_in_box(left, right, labels[box], light[box], heights[box], height_of_disparity, d_range, cfg,
                        None if exclude is None else exclude[box], (x0, y0),
                        None if chroma is None else chroma[box])
    return runs


def _find_in_box(left: np.ndarray, right: np.ndarray, labels: np.ndarray, light: np.ndarray,
                 heights: np.ndarray, height_of_disparity: Callable[[float], float],
                 d_range: tuple[float, float], cfg: OverlyingConfig, exclude: np.ndarray | None,
                 origin: tuple[int, int], chroma: np.ndarray | None = None) -> list[OverlyingStalk]:
    """find_overlying_stalks on a crop whose top-left pixel is `origin` in the full images."""
    ox, oy = origin
    fg = labels > 0
    mask = stalk_colour_mask(left[oy:oy + labels.shape[0], ox:ox + labels.shape[1]], labels, light, cfg, chroma)
    if exclude is not None:
        mask &= ~cv2.dilate(exclude.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    if mask.sum() < cfg.min_length_px:
        return []
    segs = cv2.HoughLinesP(mask.astype(np.uint8) * 255, 1, np.pi / 180, int(0.8 * cfg.min_length_px),
                           minLineLength=cfg.min_length_px, maxLineGap=cfg.max_gap_px)
    if segs is None:
        return []
    segs = sorted(segs.reshape(-1, 4).astype(float), key=lambda s: -np.hypot(s[2] - s[0], s[3] - s[1]))
    inner = cv2.erode(fg.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    mask_grown = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    used = np.zeros(labels.shape, np.uint8)
    match_mask = np.zeros(left.shape[:2], bool)     # full-image mask for match_disparity, one window at a time
    out: list[OverlyingStalk] = []
    for s in segs:
        p0, p1 = s[:2], s[2:]
        line = _line_pixels(p0, p1)
        if used[line[:, 1], line[:, 0]].mean() > 0.5:       # a duplicate of a longer run
            continue
        if inner[line[:, 1], line[:, 0]].mean() < cfg.inner_share:
            continue                                        # over the belt: the region detector's case
        cv2.line(used, tuple(int(v) for v in p0), tuple(int(v) for v in p1), 1, cfg.band_px)
        # a local window round the run holds its band, core and ring
        r = cfg.band_px + cfg.ring_px + cfg.patch_radius_px + 2
        wx0, wy0 = max(int(min(p0[0], p1[0])) - r, 0), max(int(min(p0[1], p1[1])) - r, 0)
        wx1 = min(int(max(p0[0], p1[0])) + r + 1, labels.shape[1])
        wy1 = min(int(max(p0[1], p1[1])) + r + 1, labels.shape[0])
        win = (slice(wy0, wy1), slice(wx0, wx1))
        q0, q1 = (int(p0[0]) - wx0, int(p0[1]) - wy0), (int(p1[0]) - wx0, int(p1[1]) - wy0)
        band = np.zeros((wy1 - wy0, wx1 - wx0), np.uint8)
        cv2.line(band, q0, q1, 1, cfg.band_px)
        core = np.zeros_like(band)
        cv2.line(core, q0, q1, 1, 5)
        full_win = (slice(oy + wy0, oy + wy1), slice(ox + wx0, ox + wx1))
        match_mask[full_win] = core.astype(bool) & mask_grown[win]
        samples = [line[int(q * (len(line) - 1))] for q in np.linspace(0.1, 0.9, 7)]
        hs = []
        for p in samples:
            d, _ = match_disparity(left, right, p.astype(float) + np.array([ox, oy], float), d_range[0], d_range[1],
                                   cfg.patch_radius_px, match_mask)
            hs.append(height_of_disparity(d) if np.isfinite(d) else np.nan)
        match_mask[full_win] = False
        hs = np.asarray(hs, float)
        if np.isfinite(hs).sum() < 4:
            continue
        h = float(np.nanmedian(hs))
        grown = cv2.dilate(band, np.ones((2 * cfg.ring_px + 1,) * 2, np.uint8)).astype(bool)
        ring = grown & ~band.astype(bool) & fg[win]
        rh = heights[win][ring]
        rh = rh[np.isfinite(rh)]
        if len(rh) < 20:
            continue
        rise = h - float(np.median(rh))
        if rise < cfg.min_rise_mm:
            continue                                        # below the berries beside it: rachis, a gap
        ends = (float(np.nanmedian(hs[:3])), float(np.nanmedian(hs[-3:])))
        # the whole stalk: follow the colour mask on from both ends of the straight run
        axis = (p1 - p0) / max(float(np.linalg.norm(p1 - p0)), 1e-9)
        ext0 = _follow(mask, p0, -axis, cfg.max_gap_px, 2.0 * cfg.min_length_px)
        ext1 = _follow(mask, p1, axis, cfg.max_gap_px, 2.0 * cfg.min_length_px)
        poly = np.vstack([ext0[::-1], p0[None, :], p1[None, :], ext1])
        path = np.zeros(labels.shape, np.uint8)
        cv2.polylines(path, [np.rint(poly).astype(np.int32).reshape(-1, 1, 2)], False, 1, cfg.band_px)
        used |= path
        vs, us = np.nonzero(path.astype(bool) & mask)
        pix = np.column_stack([us + ox, vs + oy]).astype(np.int32)
        poly = poly + np.array([ox, oy], float)
        out.append(OverlyingStalk(p0=poly[0].copy(), p1=poly[-1].copy(), pixels=pix, height_mm=h, rise_mm=rise,
                                  ends_height_mm=ends, polyline=poly))
    return out


def foot_region(stalk: OverlyingStalk, labels: np.ndarray, candidates: set[int], heights: np.ndarray,
                reach_px: float, own_region_min_rise_mm: float = 0.0) -> tuple[int, int] | None:
    """(region label, end index 0/1) of the stalk-less region its foot enters, or None.

    The foot end lies within `reach_px` of a candidate region that the rest of the run does not
    belong to; when both ends qualify, the end where the run's height is closest to the region's
    height next to it (the stalk is held at its foot, and floats over what lies under its tip).

    A run that lies over the candidate region itself is the top cluster's stalk when the two were
    merged into one region (docs/perception.md, "Eighth round"); it is taken only when it rises at
    least `own_region_min_rise_mm` (> 0) above the berries beside it: far more than a stalk or
    rachis lying on its own cluster. Its foot is then the end whose continuation, just past it
    along the run, lies at the run's height (the top cluster's body): past the tip the height
    drops to the berries under it."""
    h_img, w_img = labels.shape
    r = int(np.ceil(reach_px))
    poly = stalk.polyline if stalk.polyline is not None else np.vstack([stalk.p0, stalk.p1])
    line = np.vstack([_line_pixels(a, b) for a, b in itertools.pairwise(poly)])
    line = line[(line[:, 0] >= 0) & (line[:, 0] < w_img) & (line[:, 1] >= 0) & (line[:, 1] < h_img)]
    on_line = labels[line[:, 1], line[:, 0]]
    options = []
    for end, p in enumerate((stalk.p0, stalk.p1)):
        u, v = round(float(p[0])), round(float(p[1]))
        y0, y1, x0, x1 = max(v - r, 0), min(v + r + 1, h_img), max(u - r, 0), min(u + r + 1, w_img)
        win = labels[y0:y1, x0:x1]
        for lab in set(np.unique(win).tolist()) & candidates:
            if float((on_line == lab).mean()) > 0.5:       # the run lies over this region itself
                if rises_over_own_region(stalk, own_region_min_rise_mm):
                    step = poly[0] - poly[1] if end == 0 else poly[-1] - poly[-2]
                    step = step / max(float(np.linalg.norm(step)), 1e-9)
                    past = np.asarray(p, float) + 2.0 * r * step     # just past the end, along the run
                    options.append((_height_gap(labels, lab, heights, past, r, stalk.ends_height_mm[end]),
                                    lab, end))
                continue
            options.append((_height_gap(labels, lab, heights, p, r, stalk.ends_height_mm[end]), lab, end))
    if not options:
        return None
    _, lab, end = min(options)
    return lab, end


def rises_over_own_region(stalk: OverlyingStalk, min_rise_mm: float) -> bool:
    """The run may be the top cluster's stalk over its own (merged) region: the rule is on
    (min_rise_mm > 0) and the run rises at least that far above the berries beside it."""
    return min_rise_mm > 0.0 and float(stalk.rise_mm) >= min_rise_mm


def _height_gap(labels: np.ndarray, lab: int, heights: np.ndarray, centre: np.ndarray, r: int,
                end_height_mm: float) -> float:
    """|median height of region `lab`'s pixels in the (2 r + 1)^2 window round `centre` - end_height_mm|
    (mm; 1e3 when none of them is matched, or the window lies outside the image)."""
    h_img, w_img = labels.shape
    u, v = round(float(centre[0])), round(float(centre[1]))
    y0, y1, x0, x1 = max(v - r, 0), min(v + r + 1, h_img), max(u - r, 0), min(u + r + 1, w_img)
    if y0 >= y1 or x0 >= x1:
        return 1e3
    hv = heights[y0:y1, x0:x1][labels[y0:y1, x0:x1] == lab]
    hv = hv[np.isfinite(hv)]
    return abs(float(np.median(hv)) - end_height_mm) if len(hv) else 1e3


def stalk_from_run(region_mask: np.ndarray, box: tuple[int, int, int, int], stalk: OverlyingStalk,
                   foot_end: int, max_width_px: float) -> StalkObservation:
    """The region's stalk observation made from a run that lies over the region itself.

    Such a run is no appendage of its region (the region holds the top cluster merged with what it
    lies on), so the outline detector cannot measure it: B is the run's foot end, A its far end,
    the stalk pixels the run's own, and the width their count over the run's length (at most
    `max_width_px`)."""
    x, y, w, h = box
    poly = stalk.polyline if stalk.polyline is not None else np.vstack([stalk.p0, stalk.p1])
    if foot_end == 1:
        poly = poly[::-1]
    p_b, p_a = np.asarray(poly[0], float), np.asarray(poly[-1], float)
    length = float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)))
    t = (p_a - p_b) / max(float(np.linalg.norm(p_a - p_b)), 1e-9)
    nrm = np.array([-t[1], t[0]])
    width = float(np.clip(len(stalk.pixels) / max(length, 1.0), 1.5, max(max_width_px, 1.5)))
    body = region_mask.astype(bool).copy()
    px = np.asarray(stalk.pixels, np.int32)
    inside = (px[:, 0] >= x) & (px[:, 0] < x + w) & (px[:, 1] >= y) & (px[:, 1] < y + h)
    body[px[inside, 1] - y, px[inside, 0] - x] = False
    return StalkObservation(p_a=p_a, p_b=p_b, p_b1=p_b - 0.5 * width * nrm, p_b2=p_b + 0.5 * width * nrm,
                            direction=t, width_px=width, has_node=False, branch_ends=[], pixels=px,
                            body_mask=body)


def stalk_for_region(region_mask: np.ndarray, box: tuple[int, int, int, int], stalk: OverlyingStalk,
                     foot_end: int, image_shape: tuple[int, int], stalk_cfg: StalkConfig,
                     light: np.ndarray | None, width_px: int = 5,
                     own_region_min_rise_mm: float = 0.0) -> StalkObservation | None:
    """The region's stalk observation with the run over the berries as its stalk, or None.

    The run (its pixels and a `width_px` line along it, so that highlights do not cut it) is
    added to the region's mask as an appendage from the foot end, and the ordinary detector
    measures it (A, B, node, width, pixels), so everything after it sees a normal stalk. None
    when the detector's free end is not the run's far end, unless the run may lie over the region
    itself (`rises_over_own_region`): it is no appendage then, and stalk_from_run measures it."""
    st = _detected_stalk_for_region(region_mask, box, stalk, foot_end, image_shape, stalk_cfg, light, width_px)
    if st is None and rises_over_own_region(stalk, own_region_min_rise_mm):
        st = stalk_from_run(region_mask, box, stalk, foot_end, stalk_cfg.max_width_px)
    return st


def _detected_stalk_for_region(region_mask: np.ndarray, box: tuple[int, int, int, int], stalk: OverlyingStalk,
                               foot_end: int, image_shape: tuple[int, int], stalk_cfg: StalkConfig,
                               light: np.ndarray | None, width_px: int) -> StalkObservation | None:
    """stalk_for_region by the outline detector alone."""
    x, y, w, h = box
    foot = stalk.p0 if foot_end == 0 else stalk.p1
    tip = stalk.p1 if foot_end == 0 else stalk.p0
    pad = int(stalk_cfg.max_width_px) + 4
    pts = np.vstack([stalk.pixels.astype(float), foot[None, :], tip[None, :]])
    x0 = max(min(x, int(pts[:, 0].min()) - pad), 0)
    y0 = max(min(y, int(pts[:, 1].min()) - pad), 0)
    x1 = min(max(x + w, int(pts[:, 0].max()) + pad + 1), image_shape[1])
    y1 = min(max(y + h, int(pts[:, 1].max()) + pad + 1), image_shape[0])
    aug = np.zeros((y1 - y0, x1 - x0), np.uint8)
    aug[y - y0:y - y0 + h, x - x0:x - x0 + w] = region_mask
    px = stalk.pixels
    aug[px[:, 1] - y0, px[:, 0] - x0] = 1
    # bridge the foot to the region's nearest pixel, and the run itself
    vs, us = np.nonzero(region_mask)
    if not len(vs):
        return None
    k = int(np.argmin((us + x - foot[0]) ** 2 + (vs + y - foot[1]) ** 2))
    near = (int(us[k] + x - x0), int(vs[k] + y - y0))
    f = (round(float(foot[0])) - x0, round(float(foot[1])) - y0)
    cv2.line(aug, near, f, 1, width_px)
    poly = stalk.polyline if stalk.polyline is not None else np.vstack([stalk.p0, stalk.p1])
    cv2.polylines(aug, [(np.rint(poly) - [x0, y0]).astype(np.int32).reshape(-1, 1, 2)], False, 1, width_px)
    st = detect_stalk(aug.astype(bool), (x0, y0), stalk_cfg, None if light is None else light[y0:y1, x0:x1])
    if st is None or float(np.linalg.norm(st.p_a - tip)) > max(0.25 * float(np.linalg.norm(tip - foot)), 8.0):
        return None
    st.body_mask = st.body_mask[y - y0:y - y0 + h, x - x0:x - x0 + w] & region_mask.astype(bool)
    return st

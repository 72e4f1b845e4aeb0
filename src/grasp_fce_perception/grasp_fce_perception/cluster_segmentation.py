"""Cluster regions from the S channel (article section 2.3.1-2.3.2).

Pipeline: S channel -> median filter (+ optional coherence-enhancing shock
filter, a cheap stand-in for Weickert's coherence-enhancing diffusion) ->
threshold (Otsu, or a local mean threshold) -> hole filling (berry highlights
have low S) -> small morphological clean-up -> connected regions -> split of
touching / stacked clusters.

Splitting: the article matches segmentation points taken from extrema of the
contour's direction-change curve. Here the documented alternative is used:
peaks of the smoothed distance transform, merged when no neck separates them
(the distance along the joining segment never drops below `split_saddle_ratio`
of the smaller peak), then a marker-based watershed on the distance map.
Necks between overlapping oval clusters are exactly the concave contour points
the article looks for, so both find the same cuts on convex-ish clusters.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from grasp_fce_perception.belt_model import BeltModel, foreground_saturation
from grasp_fce_perception.contour_split import ContourSplitConfig, split_at_segmentation_points
from grasp_fce_perception.image_channels import check_rgb
from grasp_fce_perception.label_fill import grow_labels_into, grow_wide_labels_into, nearest_label_fill, pieces_to_keep


@dataclass
class SegmentationConfig:
    pre_blur_sigma: float = 1.0           # Gaussian on RGB before S: S of dark noisy pixels is noise
    min_value: int = 40                   # V below this (shadows, dark gaps) cannot be cluster: S is undefined there
    shadow_ratio: float = 0.35            # coloured belt: V below this share of the belt's V is shadow (0.45 until
    #                                       the sixteenth round: it cut stalks in the shade of berries on blue)
    shadow_belt_saturation: float = 0.2   # ... on a belt whose colour has at least this HSV S (0-1): blue 0.57 and
    #                                       green 0.40; a paler one that is not neutral (the grey belt 0.08, white
    #                                       0.05) keeps the earlier share, shadow_ratio_pale
    shadow_ratio_pale: float = 0.45       # the grey belt: max(min_value, 0.45 x V 93) = 42 as before
    median_ksize: int = 5                 # odd, px
    smoothing: str = "none"               # "none" | "coherence" (shock filter) | "bilateral"
    coherence_iterations: int = 2
    threshold: str = "otsu"               # "otsu" | "local" | "fixed"
    s_threshold: int = 40                 # "fixed": S > this; "otsu": lower bound of the Otsu value
    hysteresis_ratio: float = 0.5         # coloured belt: pixels above this share of the threshold join the
    #                                       foreground where they connect to pixels above it (thin stalks); 1 = off
    hysteresis_belt_saturation: float = 0.5   # ... on a belt whose colour has at least this HSV S (0-1): blue 0.57
    #                                           (on), green 0.40 (off: measured worse), the grey belt 0.08
    hysteresis_unfiltered: bool = True    # ... the weak level also read on the score before the median filter (a
    #                                       stalk 2-3 px wide that the 5 px median erases on a coloured belt)
    hysteresis_unblurred: bool = False    # ... with hysteresis_unfiltered: that score also without the pre-blur
    #                                       (a second score pass on a coloured belt)
    local_block_px: int = 101             # "local": odd block size of the mean threshold
    local_offset: int = -10               # "local": S > mean + (-offset)
    close_px: int = 5                     # closing kernel (joins berry gaps), 0 = off
    open_px: int = 3                      # opening kernel (drops speckle), 0 = off
    max_hole_area_px: int = 600           # enclosed background pockets up to this are filled
    min_cluster_area_px: int = 1500
    split: str = "watershed"              # "watershed" | "contour" (article) | "both" (contour, then necks) | "none"
    split_min_distance_px: int = 25       # min spacing of two cluster cores
    split_saddle_ratio: float = 0.75      # neck depth that separates two cores
    split_min_peak_px: float = 12.0       # cores thinner than this are not clusters
    contour_window_px: int = 9            # "contour"/"both": tangent window of the direction-change curve
    contour_arc_px: int = 25              # half length of the arc fitted by an ellipse around a candidate
    contour_max_cut_px: float = 110.0     # longest segment joining two segmentation points
    contour_min_turn_deg: float = 35.0    # a segmentation point turns inwards by at least this
    merge_split_leftovers: bool = True    # split parts too small for a cluster join their neighbour (else: belt)

    def contour_config(self) -> ContourSplitConfig:
        return ContourSplitConfig(window_px=self.contour_window_px, arc_px=self.contour_arc_px,
                                  max_cut_px=self.contour_max_cut_px, min_turn_deg=self.contour_min_turn_deg,
                                  min_piece_px=self.min_cluster_area_px)

    def validate(self) -> None:
        """Raise ValueError naming the first invalid field."""
        if self.median_ksize < 1 or self.median_ksize % 2 == 0:
            raise ValueError(f"median_ksize must be odd and >= 1, got {self.median_ksize}")
        if self.smoothing not in ("none", "coherence", "bilateral"):
            raise ValueError(f"smoothing must be none|coherence|bilateral, got {self.smoothing!r}")
        if self.threshold not in ("otsu", "local", "fixed"):
            raise ValueError(f"threshold must be otsu|local|fixed, got {self.threshold!r}")
        if self.local_block_px < 3 or self.local_block_px % 2 == 0:
            raise ValueError(f"local_block_px must be odd and >= 3, got {self.local_block_px}")
        if not 0 <= self.s_threshold <= 255:
            raise ValueError(f"s_threshold must be in 0..255, got {self.s_threshold}")
        if self.split not in ("watershed", "contour", "both", "none"):
            raise ValueError(f"split must be watershed|contour|both|none, got {self.split!r}")
        self.contour_config().validate()
        if not 0.0 < self.split_saddle_ratio < 1.0:
            raise ValueError(f"split_saddle_ratio must be in (0, 1), got {self.split_saddle_ratio}")
        if not 0.0 < self.hysteresis_ratio <= 1.0:
            raise ValueError(f"hysteresis_ratio must be in (0, 1], got {self.hysteresis_ratio}")
        if not 0.0 <= self.shadow_belt_saturation <= 1.0:
            raise ValueError(f"shadow_belt_saturation must be in [0, 1], got {self.shadow_belt_saturation}")
        if not 0.0 <= self.hysteresis_belt_saturation <= 1.0:
            raise ValueError(f"hysteresis_belt_saturation must be in [0, 1], got {self.hysteresis_belt_saturation}")
        if not 0.0 <= self.shadow_ratio_pale < 1.0:
            raise ValueError(f"shadow_ratio_pale must be in [0, 1), got {self.shadow_ratio_pale}")
        if not 0.0 <= self.shadow_ratio < 1.0:
            raise ValueError(f"shadow_ratio must be in [0, 1), got {self.shadow_ratio}")
        if self.min_cluster_area_px < 1:
            raise ValueError(f"min_cluster_area_px must be >= 1, got {self.min_cluster_area_px}")


@dataclass
class ClusterRegion:
    """One segmented cluster (with its stalk, if attached) in the left image."""

    label: int
    x: int                     # bbox in full-image px
    y: int
    w: int
    h: int
    mask: np.ndarray           # bool, h x w crop of the bbox
    contour: np.ndarray        # (N, 2) int32 full-image (u, v), outer contour
    area_px: float

    def full_mask(self, shape: tuple[int, int]) -> np.ndarray:
        out = np.zeros(shape, bool)
        out[self.y:self.y + self.h, self.x:self.x + self.w] = self.mask
        return out


def coherence_shock_filter(img: np.ndarray, iterations: int = 2, sigma: int = 9, str_sigma: int = 9,
                           blend: float = 0.5) -> np.ndarray:
    """Coherence-enhancing shock filter (Weickert 2003 style, as in OpenCV's sample).

    Erodes or dilates along the dominant structure direction depending on the sign
    of the second derivative across it: edges sharpen, flow-like texture is kept.
    """
    out = img.copy()
    h, w = out.shape[:2]
    for _ in range(iterations):
        eig = cv2.cornerEigenValsAndVecs(out, str_sigma, 3).reshape(h, w, 3, 2)
        x, y = eig[:, :, 1, 0], eig[:, :, 1, 1]
        gxx = cv2.Sobel(out, cv2.CV_32F, 2, 0, ksize=sigma)
        gxy = cv2.Sobel(out, cv2.CV_32F, 1, 1, ksize=sigma)
        gyy = cv2.Sobel(out, cv2.CV_32F, 0, 2, ksize=sigma)
        gvv = x * x * gxx + 2 * x * y * gxy + y * y * gyy
        shocked = np.where(gvv < 0, cv2.dilate(out, None), cv2.erode(out, None))
        out = (out * (1.0 - blend) + shocked * blend).astype(np.uint8)
    return out


def preprocess_saturation(s: np.ndarray, cfg: SegmentationConfig) -> np.ndarray:
    """Median filter (noise) then the configured edge-preserving smoothing."""
    out = cv2.medianBlur(s, cfg.median_ksize) if cfg.median_ksize > 1 else s.copy()
    if cfg.smoothing == "coherence":
        out = coherence_shock_filter(out, cfg.coherence_iterations)
    elif cfg.smoothing == "bilateral":
        out = cv2.bilateralFilter(out, 7, 40, 7)
    return out


def fill_holes(mask: np.ndarray, max_area_px: float | None = None) -> np.ndarray:
    """Fill the background pockets a region encloses (highlights, gaps between berries).

    Only pockets up to `max_area_px` are filled: the belt seen between the two arms
    of a stalk node and the cluster is a pocket too, and must stay background.
    Each pocket is measured by its own flood fill (4-connected, as a component labelling
    would count it): a frame has tens of pockets, and labelling the whole mask cost 4x more.
    """
    m = mask.astype(np.uint8)
    h, w = m.shape
    flood = np.zeros((h + 2, w + 2), np.uint8)
    flood[1:-1, 1:-1] = m
    cv2.floodFill(flood, None, (0, 0), 1)      # the padded border is background, so (0,0) reaches it
    if max_area_px is None:
        return mask.astype(bool) | (flood[1:-1, 1:-1] == 0)
    vs, us = np.nonzero(flood == 0)
    for v, u in zip(vs.tolist(), us.tolist(), strict=True):
        if flood[v, u] != 0:
            continue
        if cv2.floodFill(flood, None, (u, v), 2)[0] > max_area_px:
            cv2.floodFill(flood, None, (u, v), 3)      # too large: stays background
    return mask.astype(bool) | (flood[1:-1, 1:-1] == 2)


_WEAK_PAD_PX = 16   # _with_hysteresis: how far past the strong pixels' box weak pixels are labelled at first
_WEAK_GROW_PX = 64  # ... and how far the box grows on a side a kept weak component reaches


def _with_hysteresis(s: np.ndarray, threshold: float, ratio: float,
                     unfiltered: np.ndarray | None = None) -> np.ndarray:
    """s > threshold, plus the pixels above ratio * threshold connected (8-neighbours) to one of those.

    Why: a stalk a few pixels wide over a coloured belt mixes with the belt's colour in the blur and
    the median, and its score falls below the threshold in places; a thin branch then breaks into
    dashes and its far part, cut off from the cluster, is dropped as too small (measured on the
    blue belt: docs/perception.md, "Sixteenth round"). The belt itself stays well below the weak
    threshold, so only what touches the clusters is added.

    `unfiltered`: the score before the median filter; a pixel is weak where either score passes the
    weak level. Why: on a coloured belt a stalk 2-3 px wide over the belt is a minority of every 5 x 5
    median window, so the median leaves it at the belt's score along whole lengths, not just in dashes
    (measured on the blue belt's line: a lone cluster's whole stalk lost frame after frame,
    docs/perception.md, "Eighteenth round"); the strong level stays on the filtered score, so the
    belt's noise, which the median removes, still cannot start a region."""
    strong = s > threshold
    if ratio >= 1.0:
        return strong
    # the weak pixels that join strong ones lie near the strong pixels' box: labelling there only skips
    # the belt's noise elsewhere; a kept weak component reaching an inner side of the box (a weak stalk
    # running on) grows the box on that side and the labelling is redone, so the result is the whole
    # image's
    x, y, w, h = cv2.boundingRect(strong.astype(np.uint8))
    if w == 0 or h == 0:
        return strong
    rows, cols = s.shape
    x0, y0 = max(x - _WEAK_PAD_PX, 0), max(y - _WEAK_PAD_PX, 0)
    x1, y1 = min(x + w + _WEAK_PAD_PX, cols), min(y + h + _WEAK_PAD_PX, rows)
    while True:
        box = (slice(y0, y1), slice(x0, x1))
        weak = s[box] > ratio * threshold
        if unfiltered is not None:
            weak |= unfiltered[box] > ratio * threshold
        n, lab = cv2.connectedComponents(weak.astype(np.uint8), connectivity=8)
        keep = np.zeros(n, bool)
        keep[lab[strong[box]]] = True
        keep[0] = False
        kept = keep[lab]
        grown = (max(x0 - _WEAK_GROW_PX, 0) if x0 > 0 and kept[:, 0].any() else x0,
                 max(y0 - _WEAK_GROW_PX, 0) if y0 > 0 and kept[0].any() else y0,
                 min(x1 + _WEAK_GROW_PX, cols) if x1 < cols and kept[:, -1].any() else x1,
                 min(y1 + _WEAK_GROW_PX, rows) if y1 < rows and kept[-1].any() else y1)
        if grown == (x0, y0, x1, y1):
            break
        x0, y0, x1, y1 = grown
    out = np.zeros_like(strong)
    out[box] = kept
    return out


def foreground_mask(s_filtered: np.ndarray, cfg: SegmentationConfig, coloured_belt: bool = False,
                    s_unfiltered: np.ndarray | None = None) -> np.ndarray:
    """Cluster (berries + stalk) pixels as a bool mask.

    `s_unfiltered`: the score before preprocess_saturation, for the weak level of the hysteresis
    (`hysteresis_unfiltered`; _with_hysteresis); ignored where the hysteresis is off.

    `coloured_belt`: the belt's colour is saturated (`hysteresis_belt_saturation`); the threshold then
    has a weak second level (`hysteresis_ratio`, _with_hysteresis). Measured on the first frames of
    4 seeds (docs/perception.md, "Sixteenth round"): the blue belt finds 8 more own stalks (244 ->
    252); the grey belt 3 fewer of 267 and the green 1 more with 7 more false detections, so by
    default it is on for strongly coloured belts only.

    The threshold is taken over the whole image (Otsu needs its histogram); the morphology and
    the hole filling run inside the thresholded pixels' bounding box only (padded by twice the
    largest kernel, so every pixel comes out as on the whole image: the clusters cover ~10 % of
    a frame, and hole filling over the whole frame cost 14 ms)."""
    ratio = cfg.hysteresis_ratio if coloured_belt else 1.0
    weak_too = s_unfiltered if cfg.hysteresis_unfiltered else None
    if cfg.threshold == "fixed":
        m = _with_hysteresis(s_filtered, cfg.s_threshold, ratio, weak_too)
    elif cfg.threshold == "otsu":
        t, _ = cv2.threshold(s_filtered, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        m = _with_hysteresis(s_filtered, max(t, cfg.s_threshold), ratio, weak_too)
    else:
        m = cv2.adaptiveThreshold(s_filtered, 1, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY,
                                  cfg.local_block_px, cfg.local_offset).astype(bool)
        m &= s_filtered > cfg.s_threshold
    m8 = m.astype(np.uint8)
    out = np.zeros(m.shape, bool)
    x, y, w, h = cv2.boundingRect(m8)
    if w == 0 or h == 0:
        return out
    pad = 2 * max(cfg.close_px, cfg.open_px, 1) + 2
    x0, y0 = max(x - pad, 0), max(y - pad, 0)
    x1, y1 = min(x + w + pad, m.shape[1]), min(y + h + pad, m.shape[0])
    out[y0:y1, x0:x1] = _clean_mask(m8[y0:y1, x0:x1], cfg)
    return out


def _clean_mask(m8: np.ndarray, cfg: SegmentationConfig) -> np.ndarray:
    """Closing, hole filling and opening of a thresholded mask (uint8 0/1)."""
    if cfg.close_px > 0:
        m8 = cv2.morphologyEx(m8, cv2.MORPH_CLOSE,
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.close_px, cfg.close_px)))
    m = fill_holes(m8, cfg.max_hole_area_px)
    if cfg.open_px > 0:
        m = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_OPEN,
                             cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.open_px, cfg.open_px))).astype(bool)
    return m


def disc_max_filter(img: np.ndarray, radius: int) -> np.ndarray:
    """Grey dilation by a disc of `radius`, as the max of dilations by five rectangles inscribed
    in it (corners at 12, 28, 45, 62, 78 deg): rectangles dilate in O(1) per pixel, an elliptic
    kernel of 50 px costs tens of times more; the union covers 92 % of the disc (radius 28 px)
    and nothing outside it, so a peak is a maximum over slightly less than the disc.

    The five rectangles share their work (same values as dilating by each, a third less time):
    sorted by half-width w_1 < ... < w_k (half-heights then fall, h_1 > ... > h_k), the row
    dilations are chained (R_i = R_(i-1) widened by w_i - w_(i-1)) and, as a column dilation
    distributes over max and two of them add, max_i C_(h_i)(R_i) = C_(h_k)(max(R_k,
    C_(h_(k-1) - h_k)(max(R_(k-1), ...)))): kernels of total length 2 (w_k + h_1) + 2k, not
    2 (w_1 + ... + h_k) + 2k."""
    if radius < 3:
        k = 2 * radius + 1
        return cv2.dilate(img, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    rects = {(max(round(radius * np.cos(np.radians(deg))), 1), max(round(radius * np.sin(np.radians(deg))), 1))
             for deg in (12.0, 28.0, 45.0, 62.0, 78.0)}
    # a rectangle inside another adds nothing; the rest, by half-width, fall in half-height
    rects = sorted(a for a in rects if not any(b != a and b[0] >= a[0] and b[1] >= a[1] for b in rects))
    rows, w_prev, r = [], 0, img
    for w, _ in rects:
        if w > w_prev:
            r = cv2.dilate(r, cv2.getStructuringElement(cv2.MORPH_RECT, (2 * (w - w_prev) + 1, 1)))
        rows.append(r)
        w_prev = w
    out = None
    for i, (_, h) in enumerate(rects):
        out = rows[i] if out is None else cv2.max(rows[i], out)
        step = h - (rects[i + 1][1] if i + 1 < len(rects) else 0)
        out = cv2.dilate(out, cv2.getStructuringElement(cv2.MORPH_RECT, (1, 2 * step + 1)))
    return out


def _cluster_cores(dist: np.ndarray, cfg: SegmentationConfig) -> list[tuple[int, int, float]]:
    """Distance-map peaks (v, u, value) that are cores of separate clusters."""
    dmax = disc_max_filter(dist, cfg.split_min_distance_px)
    peaks = (dist >= dmax - 1e-6) & (dist >= cfg.split_min_peak_px)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(peaks.astype(np.uint8), connectivity=8)
    cand = []
    for i in range(1, n):
        x, y, w, h = (int(v) for v in stats[i, :4])      # each plateau inside its own box
        vs, us = np.nonzero(lab[y:y + h, x:x + w] == i)
        vs, us = vs + y, us + x
        j = int(np.argmax(dist[vs, us]))
        cand.append((int(vs[j]), int(us[j]), float(dist[vs[j], us[j]])))
    cand.sort(key=lambda c: -c[2])
    # union-find: merge cores joined by a ridge without a neck
    parent = list(range(len(cand)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(len(cand)):
        for j in range(i + 1, len(cand)):
            (v0, u0, d0), (v1, u1, d1) = cand[i], cand[j]
            npts = int(max(abs(v1 - v0), abs(u1 - u0))) + 1
            vs = np.linspace(v0, v1, npts).round().astype(int)
            us = np.linspace(u0, u1, npts).round().astype(int)
            if dist[vs, us].min() >= cfg.split_saddle_ratio * min(d0, d1):
                parent[find(j)] = find(i)
    roots: dict[int, tuple[int, int, float]] = {}
    for i, c in enumerate(cand):
        r = find(i)
        if r not in roots or c[2] > roots[r][2]:
            roots[r] = c
    return list(roots.values())


def split_region(mask: np.ndarray, cfg: SegmentationConfig) -> np.ndarray:
    """Label image (0 = background, 1..k) of one region split by `cfg.split`.

    watershed: at distance-map necks; contour: at the article's matched segmentation
    points (contour_split.py); both: segmentation points first, then necks in each piece.
    """
    if cfg.split == "none":
        return mask.astype(np.int32)
    if cfg.split == "watershed":
        return split_at_necks(mask, cfg)
    pieces = split_at_segmentation_points(mask, cfg.contour_config())
    if cfg.split == "contour":
        return pieces
    out = np.zeros(mask.shape, np.int32)
    nxt = 1
    for k in range(1, int(pieces.max()) + 1):
        sub = split_at_necks(pieces == k, cfg)
        for j in range(1, int(sub.max()) + 1):
            out[sub == j] = nxt
            nxt += 1
    return out


def split_at_necks(mask: np.ndarray, cfg: SegmentationConfig) -> np.ndarray:
    """Label image (0 = background, 1..k) of one connected region split at its necks."""
    m8 = mask.astype(np.uint8)
    dist = cv2.distanceTransform(m8, cv2.DIST_L2, 5)
    dist = cv2.GaussianBlur(dist, (0, 0), 2.0)
    cores = _cluster_cores(dist, cfg)
    if len(cores) <= 1:
        return m8.astype(np.int32)
    markers = np.zeros(mask.shape, np.int32)
    for i, (v, u, d) in enumerate(cores, start=1):
        cv2.circle(markers, (u, v), max(int(d * 0.5), 1), i, -1)
    markers[~mask] = 0
    return flood_from_markers(dist, markers, mask)


def flood_from_markers(dist: np.ndarray, markers: np.ndarray, mask: np.ndarray, levels: int = 24,
                       coarse_above_px: int | None = 10000) -> np.ndarray:
    """Watershed by immersion on -dist: labels grow from the cores, highest distance first.

    cv2.watershed ranks pixels by neighbour colour differences, not by the relief
    itself, so on a smooth distance map it degenerates to a plain BFS; this
    level-by-level conditional dilation floods the distance map as intended.
    Regions over `coarse_above_px` pixels are flooded at half resolution
    (recursively; every marker pixel is kept at its halved position), and the result
    is brought back to full resolution by nearest-label filling: measured on the
    stacked piles' neck splits, 98-99 % of the pixels get the same label as a
    full-resolution flood with 48 levels, at a quarter of the time.
    """
    if coarse_above_px is not None and mask.sum() > coarse_above_px and min(mask.shape) > 16:
        h, w = mask.shape
        small = (w // 2, h // 2)
        d2 = cv2.resize(dist.astype(np.float32), small, interpolation=cv2.INTER_AREA)
        m2 = cv2.resize(mask.astype(np.uint8), small, interpolation=cv2.INTER_NEAREST).astype(bool)
        k2 = np.zeros((small[1], small[0]), np.int32)
        mv, mu = np.nonzero(markers > 0)
        keep = (mv // 2 < small[1]) & (mu // 2 < small[0])
        k2[mv[keep] // 2, mu[keep] // 2] = markers[mv[keep], mu[keep]]
        m2 |= k2 > 0
        lab2 = flood_from_markers(d2, k2, m2, levels, coarse_above_px)
        up = cv2.resize(lab2.astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST).astype(np.int32)
        up = np.where(markers > 0, markers, up) * mask
        return nearest_label_fill(up, mask.astype(bool))
    top = float(dist[mask].max()) if mask.any() else 0.0
    if int(markers.max(initial=0)) <= 255 and levels < 255:
        lab = _immerse_uint8(dist, markers, mask, np.linspace(top, 0.0, levels))
    else:
        lab = markers.astype(np.float32)
        for level in np.linspace(top, 0.0, levels):
            grow_wide_labels_into(lab, mask & (dist >= level))
    out = lab.astype(np.int32)
    out[~mask] = 0
    return out


def _immerse_uint8(dist: np.ndarray, markers: np.ndarray, mask: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """The immersion of flood_from_markers for up to 255 labels, in uint8 OpenCV calls: each pixel's
    first level (the first `levels` entry its distance reaches) is computed once, and each growth
    step is dilate / and / or on uint8 images. Same labels as the float32 loop (same steps, same
    max-label choice where fronts meet), 25-30 % faster on berry cells and necks than that loop."""
    asc = levels[::-1]
    d = dist.astype(np.float64)
    first = len(levels) - np.searchsorted(asc, d.ravel(), side="right").reshape(d.shape)
    first[~(mask & (d >= asc[0]))] = 255          # never reached (outside the mask)
    first = first.astype(np.uint8)
    lab = markers.astype(np.uint8)
    scratch, allowed = (np.empty_like(lab), np.empty_like(lab)), np.empty_like(lab)
    for k in range(len(levels)):
        cv2.compare(first, k, cv2.CMP_LE, dst=allowed)
        grow_labels_into(lab, allowed, scratch)      # buffers reused across the levels
    return lab


@dataclass
class SegmentationResult:
    labels: np.ndarray            # int32, 0 = background, region.label elsewhere
    regions: list[ClusterRegion]
    s_filtered: np.ndarray        # preprocessed S channel (reused for edges)
    foreground: np.ndarray        # bool mask before splitting


def guarded_saturation(rgb: np.ndarray, cfg: SegmentationConfig, belt: BeltModel | None = None) -> np.ndarray:
    """S of the slightly blurred image, zero where V < min_value (shadow: S = (max-min)/max is noise).

    With a belt model, S is the belt-aware foreground score (belt_model.foreground_saturation):
    the belt's own chromaticity counts as background as well as neutral colours."""
    src = check_rgb(cv2.GaussianBlur(rgb, (0, 0), cfg.pre_blur_sigma) if cfg.pre_blur_sigma > 0 else rgb)
    if belt is None or belt.is_neutral:
        _, s, v = cv2.split(cv2.cvtColor(src, cv2.COLOR_RGB2HSV))
    else:
        # the belt score needs R, G, B and the shadow cut HSV V = max(R, G, B): no HSV conversion
        planes = cv2.split(src)
        s = foreground_saturation(src, belt, planes=planes)
        v = cv2.max(cv2.max(planes[0], planes[1]), planes[2])
    v_min = float(cfg.min_value)
    if belt is not None and not belt.is_neutral:
        # a coloured belt's shadows keep little of its chroma: darker than this share of the belt's
        # own V is shadow; a saturated belt's share is lower (a blue belt's 0.45 cut stalks in the
        # shade of berries: docs/perception.md, "Sixteenth round"), a pale one's stays as it was
        ratio = cfg.shadow_ratio if belt.saturation >= cfg.shadow_belt_saturation else cfg.shadow_ratio_pale
        v_min = max(v_min, ratio * float(belt.rgb.max()))
    if v_min > 0:
        # V < v_min <=> V < ceil(v_min) for integer V; one AND with a mask instead of a boolean index
        v_ok = int(np.ceil(v_min))
        s = cv2.bitwise_and(s, cv2.compare(v, v_ok, cv2.CMP_GE)) if v_ok <= 255 else np.zeros_like(s)
    return s


def merge_small_parts(parts: np.ndarray, mask: np.ndarray, min_px: float) -> np.ndarray:
    """`parts` (labels of one region's split) with the parts smaller than `min_px` given to their nearest
    larger part, so long as one part is large enough.

    Why: a neck split can leave a piece too small to be a cluster, e.g. a few berries of a cluster mostly
    hidden under another, with the top cluster's stalk lying over them. Dropped, those pixels become
    belt, and the stalk with them (measured: 5,400 foreground pixels of one frame, and the stalk of the
    pile's top cluster, docs/perception.md); given to the neighbour, the stalk stays an appendage."""
    sizes = np.bincount(parts.ravel())
    small = [k for k in range(1, len(sizes)) if 0 < sizes[k] < min_px]
    if not small or len(small) == int((sizes[1:] > 0).sum()):
        return parts
    return nearest_label_fill(np.where(np.isin(parts, small), 0, parts), mask)


def segment_clusters(rgb: np.ndarray, cfg: SegmentationConfig | None = None,
                     belt: BeltModel | None = None) -> SegmentationResult:
    """Segment the clusters of a top-view RGB image into labelled regions (`belt`: the belt's colour)."""
    cfg = cfg or SegmentationConfig()
    cfg.validate()
    raw = guarded_saturation(rgb, cfg, belt)
    s = preprocess_saturation(raw, cfg)
    coloured = belt is not None and belt.saturation >= cfg.hysteresis_belt_saturation
    weak_score = raw
    if coloured and cfg.hysteresis_unfiltered and cfg.hysteresis_unblurred and cfg.pre_blur_sigma > 0:
        # the pre-blur mixes a 2-3 px stalk's edges with the belt too: the weak level also on the sharp score
        weak_score = cv2.max(raw, guarded_saturation(rgb, replace(cfg, pre_blur_sigma=0.0), belt))
    fg = foreground_mask(s, cfg, coloured_belt=coloured, s_unfiltered=weak_score)
    labels = np.zeros(fg.shape, np.int32)
    # components inside the foreground's bounding box (same order and pixels as over the whole image)
    fg8 = fg.astype(np.uint8)
    bx, by, bw, bh = cv2.boundingRect(fg8)
    if bw == 0 or bh == 0:
        return SegmentationResult(labels=labels, regions=[], s_filtered=s, foreground=fg)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(fg8[by:by + bh, bx:bx + bw], connectivity=8)
    next_label = 1
    for i in range(1, n):
        x, y, w, h, area = (int(v) for v in stats[i])
        if area < cfg.min_cluster_area_px:
            continue
        crop = comp[y:y + h, x:x + w] == i
        sub = split_region(crop, cfg)
        if cfg.merge_split_leftovers:
            sub = merge_small_parts(sub, crop, cfg.min_cluster_area_px)
        view = labels[by + y:by + y + h, bx + x:bx + x + w]
        for part in pieces_to_keep(sub, crop, cfg.min_cluster_area_px):
            view[part] = next_label
            next_label += 1
    # the region list from the final labels (a split's small leftovers: merge_split_leftovers)
    regions = regions_from_labels(labels, (bx, by, bw, bh))
    return SegmentationResult(labels=labels, regions=regions, s_filtered=s, foreground=fg)


def segmentation_from_labels(labels: np.ndarray, min_area_px: float) -> SegmentationResult:
    """A segmentation given as a label image (0 = background, any positive id per region), for
    run_pipeline(regions=...): ids with fewer than `min_area_px` pixels are dropped, the rest are
    renumbered 1..k in the order of their ids.

    Why: the later stages (stalks, stereo, berries, factors, grasp) need not care where the regions
    came from. A benchmark passes the renderer's true regions to measure what a perfect segmentation
    would buy (docs/perception.md, "Twenty-fifth round"); an external segmenter plugs in the same way."""
    lab = np.asarray(labels)
    if lab.ndim != 2 or not np.issubdtype(lab.dtype, np.integer) or (lab < 0).any():
        raise ValueError(f"regions: expected a 2-D image of non-negative integer labels, got {lab.dtype} "
                         f"with shape {lab.shape}")
    lab = lab.astype(np.int64)
    counts = np.bincount(lab.ravel())
    keep = np.flatnonzero(counts >= max(float(min_area_px), 1.0))
    keep = keep[keep > 0]
    remap = np.zeros(len(counts), np.int32)
    remap[keep] = np.arange(1, len(keep) + 1, dtype=np.int32)
    out = remap[lab]
    fg = out > 0
    # the regions' boxes searched inside the labelled pixels' box only, as segment_clusters does
    box = cv2.boundingRect(fg.astype(np.uint8))
    return SegmentationResult(labels=out, regions=regions_from_labels(out, box),
                              s_filtered=np.zeros(out.shape, np.uint8), foreground=fg)


def regions_from_labels(labels: np.ndarray, within: tuple[int, int, int, int] | None = None) -> list[ClusterRegion]:
    """ClusterRegion per positive label (largest outer contour of each label); one pass for the boxes.

    `within` (x, y, w, h): a box holding every labelled pixel (the boxes are searched there only)."""
    from scipy import ndimage

    x0, y0 = (0, 0) if within is None else (int(within[0]), int(within[1]))
    view = labels if within is None else labels[y0:y0 + int(within[3]), x0:x0 + int(within[2])]
    regions = []
    for i, sub in enumerate(ndimage.find_objects(view), start=1):
        if sub is None:
            continue
        box = (slice(sub[0].start + y0, sub[0].stop + y0), slice(sub[1].start + x0, sub[1].stop + x0))
        y, x = box[0].start, box[1].start
        crop = (labels[box] == i).astype(np.uint8)
        cnts, _ = cv2.findContours(crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not cnts:
            continue
        c = max(cnts, key=cv2.contourArea).reshape(-1, 2) + np.array([x, y])
        h, w = crop.shape
        regions.append(ClusterRegion(label=i, x=int(x), y=int(y), w=int(w), h=int(h), mask=crop.astype(bool),
                                     contour=c.astype(np.int32), area_px=float(crop.sum())))
    return regions

"""Touching clusters split at segmentation points of the contour (article section 2.3.2).

The article's rule, step by step:
1. direction-change curve: the turn of the outline's tangent over a short window,
   at every contour point (global direction change, smoothed);
2. candidates: the concave extrema of that curve (the outline turns inwards where
   two clusters meet);
3. purification by ellipse fits of the arcs: the contour arc around a candidate is
   fitted with an ellipse (Fitzgibbon, cv2.fitEllipse); when the fitted centre lies
   inside the region, the arc bulges outwards around a berry: not a junction, drop it;
4. matching: segmentation points are joined in pairs whose segment stays inside the
   region (does not cross the contour), closest pair first, each point used once;
5. the region is cut along the matched segments.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from grasp_fce_perception.label_fill import nearest_label_fill


@dataclass
class ContourSplitConfig:
    """Settings in pixels (the pipeline converts from mm)."""

    window_px: int = 9                 # tangent window of the direction-change curve
    smooth_px: float = 3.0             # Gaussian on the contour coordinates
    min_turn_deg: float = 35.0         # a concave extremum turns inwards by at least this
    arc_px: int = 25                   # half length of the arc fitted around a candidate
    max_cut_px: float = 110.0          # longest segment joining two segmentation points
    min_arc_ratio: float = 2.0         # the outline between two matched points is this much longer than the cut
    cut_width_px: int = 2
    min_piece_px: int = 1500

    def validate(self) -> None:
        if self.window_px < 2 or self.arc_px < 3:
            raise ValueError(f"contour split window_px >= 2 and arc_px >= 3 needed, got {self.window_px}, "
                             f"{self.arc_px}")
        if not 0.0 < self.min_turn_deg < 180.0:
            raise ValueError(f"contour split min_turn_deg must be in (0, 180), got {self.min_turn_deg}")
        if self.max_cut_px <= 0 or self.min_arc_ratio < 1.0:
            raise ValueError("contour split max_cut_px must be > 0 and min_arc_ratio >= 1")


def direction_change(contour: np.ndarray, window: int, smooth: float) -> np.ndarray:
    """Signed turn (rad) of the tangent between points i - window and i + window, per contour point.

    For OpenCV's outer contours (clockwise in image coordinates with v down, i.e.
    counter-clockwise on screen) a convex outline turns one way everywhere; the
    sign is normalised so that convex is positive and concave negative.
    """
    c = contour.astype(np.float64)
    n = len(c)
    if smooth > 0 and n > 6 * smooth:
        k = int(3 * smooth)
        ker = np.exp(-0.5 * (np.arange(-k, k + 1) / smooth) ** 2)
        ker /= ker.sum()
        c = np.column_stack([np.convolve(np.r_[c[-k:, j], c[:, j], c[:k, j]], ker, mode="valid")
                             for j in range(2)])
    fwd = np.roll(c, -window, axis=0) - c
    bwd = c - np.roll(c, window, axis=0)
    cross = bwd[:, 0] * fwd[:, 1] - bwd[:, 1] * fwd[:, 0]
    dot = (bwd * fwd).sum(axis=1)
    turn = np.arctan2(cross, dot)
    # orientation: the total turn of a closed outline is +-2 pi; make convex positive
    area2 = float(np.sum(c[:, 0] * np.roll(c[:, 1], -1) - np.roll(c[:, 0], -1) * c[:, 1]))
    return turn if area2 > 0 else -turn


def concave_points(contour: np.ndarray, cfg: ContourSplitConfig) -> np.ndarray:
    """Indices of the concave extrema of the direction-change curve (turn <= -min_turn_deg)."""
    turn = direction_change(contour, cfg.window_px, cfg.smooth_px)
    n = len(turn)
    thr = -np.deg2rad(cfg.min_turn_deg)
    out = []
    w = cfg.window_px
    for i in np.nonzero(turn <= thr)[0]:
        nb = turn[np.arange(i - w, i + w + 1) % n]
        if turn[i] <= nb.min() + 1e-12 and (not out or (i - out[-1]) % n > w):
            out.append(int(i))
    return np.array(out, int)


def is_junction(contour: np.ndarray, i: int, mask: np.ndarray, arc_px: int) -> bool:
    """Ellipse-fit purification: the arc around point i is a junction unless its ellipse centre is inside."""
    n = len(contour)
    arc = contour[np.arange(i - arc_px, i + arc_px + 1) % n].astype(np.float32)
    if len(arc) < 5:
        return False
    (cx, cy), (a, b), _ = cv2.fitEllipse(arc)
    if not (np.isfinite(cx) and np.isfinite(cy)) or min(a, b) <= 0:
        return False
    u, v = round(cx), round(cy)
    inside = 0 <= v < mask.shape[0] and 0 <= u < mask.shape[1] and bool(mask[v, u])
    return not inside


def _segment_inside(mask: np.ndarray, p: np.ndarray, q: np.ndarray) -> bool:
    n = int(np.ceil(np.linalg.norm(q - p))) + 1
    t = np.linspace(0.0, 1.0, max(n, 2))[1:-1]
    if len(t) == 0:
        return True
    pts = p[None, :] + t[:, None] * (q - p)[None, :]
    u = np.round(pts[:, 0]).astype(int)
    v = np.round(pts[:, 1]).astype(int)
    ok = (u >= 0) & (v >= 0) & (u < mask.shape[1]) & (v < mask.shape[0])
    if not ok.all():
        return False
    return bool(mask[v, u][2:-2].all()) if len(t) > 4 else bool(mask[v, u].all())


def segmentation_cuts(mask: np.ndarray, cfg: ContourSplitConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    """Matched segmentation-point pairs (u, v) of one region (bool crop), closest pair first."""
    m8 = mask.astype(np.uint8)
    cnts, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cnts:
        return []
    contour = max(cnts, key=cv2.contourArea).reshape(-1, 2)
    n = len(contour)
    if n < 4 * cfg.window_px:
        return []
    idx = [i for i in concave_points(contour, cfg) if is_junction(contour, i, mask, cfg.arc_px)]
    pairs = []
    for a in range(len(idx)):
        for b in range(a + 1, len(idx)):
            p, q = contour[idx[a]].astype(float), contour[idx[b]].astype(float)
            d = float(np.linalg.norm(p - q))
            along = abs(idx[a] - idx[b])
            along = min(along, n - along)
            if d > cfg.max_cut_px or along < cfg.min_arc_ratio * max(d, 1.0):
                continue
            if _segment_inside(mask, p, q):
                pairs.append((d, a, b))
    used: set[int] = set()
    cuts = []
    for _, a, b in sorted(pairs):
        if a in used or b in used:
            continue
        used |= {a, b}
        cuts.append((contour[idx[a]].astype(float), contour[idx[b]].astype(float)))
    return cuts


def split_at_segmentation_points(mask: np.ndarray, cfg: ContourSplitConfig) -> np.ndarray:
    """Label image (0 = outside, 1..k) of one region cut along its matched segmentation points."""
    m = mask.astype(bool)
    cuts = segmentation_cuts(m, cfg)
    if not cuts:
        return m.astype(np.int32)
    cut = np.zeros(m.shape, np.uint8)
    for p, q in cuts:
        cv2.line(cut, tuple(round(x) for x in p), tuple(round(x) for x in q), 1, cfg.cut_width_px)
    n, lab = cv2.connectedComponents((m & (cut == 0)).astype(np.uint8), connectivity=4)
    sizes = np.bincount(lab.ravel(), minlength=n)
    big = [i for i in range(1, n) if sizes[i] >= cfg.min_piece_px]
    if len(big) <= 1:
        return m.astype(np.int32)
    remap = np.zeros(n, np.int32)
    remap[big] = np.arange(1, len(big) + 1)
    out = remap[lab]
    # cut lines and small crumbs go to the nearest piece
    return nearest_label_fill(out, m)

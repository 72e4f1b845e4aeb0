"""Which published cluster lies on which: the stereo height on either side of their shared border.

Why: taking first a cluster that another one rests on either fails (pinned) or drops the upper
one (damaged); the closed-loop ceiling avoids that by knowing the world's "rests on", the line
only by what it sees. Where two regions meet, a cluster lying on the other is seen higher along
their border: its berries are on top, the lower cluster's go on beneath it. Measured on rendered
piles with the true regions, the higher side named the upper cluster of 85 of 87 resting pairs it
flagged, at a 5 mm step; with the pipeline's own regions the signal is as good as the region
borders are (docs/accuracy.md, "Eleventh round").
"""

from __future__ import annotations

import cv2
import numpy as np

#: two regions meet where each has at least this many pixels within the band of the other (lying_on)
MIN_BORDER_PX = 20


def border_sides(in_i: np.ndarray, in_j: np.ndarray, band_px: int) -> tuple[np.ndarray, np.ndarray]:
    """The pixels of mask `in_i` within `band_px` of mask `in_j`, and those of `in_j` within `band_px` of
    `in_i`: the two sides of their shared border (lying_on; benchmarks/damage_causes.py asks the same)."""
    kernel = np.ones((2 * band_px + 1,) * 2, np.uint8)
    return (in_i & cv2.dilate(in_j.astype(np.uint8), kernel).astype(bool),
            in_j & cv2.dilate(in_i.astype(np.uint8), kernel).astype(bool))


def lying_on(labels: np.ndarray, heights_mm: np.ndarray, region_labels: list[int], band_px: int,
             min_step_mm: float, min_border_px: int = MIN_BORDER_PX,
             region_step_mm: float = 0.0) -> dict[int, set[int]]:
    """For each label of `region_labels`: the labels of those regions seen lying on it.

    Two regions meet where each has at least `min_border_px` pixels within `band_px` of the other;
    the one whose median height (`heights_mm`, NaN unmatched) on its side of that border is higher
    by more than `min_step_mm` lies on the other. `region_step_mm` > 0: where the border step is
    smaller but on the same side, the one whose whole region's median height is higher by more than
    `region_step_mm` lies on the other too (an upper cluster's edge berries curve down to the lower
    one's surface, so its border step is often small while its body is a berry higher; docs/accuracy.md,
    "Seventeenth round"). Other labels in `labels` are ignored."""
    out: dict[int, set[int]] = {int(lab): set() for lab in region_labels}
    if len(region_labels) < 2 or band_px < 1:
        return out
    from scipy import ndimage

    found = ndimage.find_objects(labels)            # every label's box in one pass (index = label - 1)
    boxes = {}
    for lab in out:
        box = found[lab - 1] if 0 < lab <= len(found) else None
        if box is not None:
            boxes[lab] = (max(box[0].start - band_px, 0), box[0].stop + band_px,
                          max(box[1].start - band_px, 0), box[1].stop + band_px)
    labs = list(boxes)
    body: dict[int, float] = {}                     # whole-region median heights, for region_step_mm
    if region_step_mm > 0:
        for lab, (y0, y1, x0, x1) in boxes.items():
            h = heights_mm[y0:y1, x0:x1][labels[y0:y1, x0:x1] == lab]
            h = h[np.isfinite(h)]
            body[lab] = float(np.median(h)) if len(h) else float("nan")
    for a, i in enumerate(labs):
        for j in labs[a + 1:]:
            (iy0, iy1, ix0, ix1), (jy0, jy1, jx0, jx1) = boxes[i], boxes[j]
            y0, y1, x0, x1 = max(iy0, jy0), min(iy1, jy1), max(ix0, jx0), min(ix1, jx1)
            if y0 >= y1 or x0 >= x1:
                continue                        # the grown boxes do not overlap: the regions lie apart
            # every border pixel and the pixels within band_px of it lie in both grown boxes
            win = labels[y0:y1, x0:x1]
            in_i, in_j = win == i, win == j
            side_i, side_j = border_sides(in_i, in_j, band_px)
            if side_i.sum() < min_border_px or side_j.sum() < min_border_px:
                continue
            h = heights_mm[y0:y1, x0:x1]
            hi, hj = h[side_i], h[side_j]
            hi, hj = hi[np.isfinite(hi)], hj[np.isfinite(hj)]
            if len(hi) < 10 or len(hj) < 10:
                continue
            step = float(np.median(hi)) - float(np.median(hj))
            rise = body[i] - body[j] if body else 0.0   # NaN (a region without heights): no relation
            if step > min_step_mm or (region_step_mm > 0 and step > 0 and rise > region_step_mm):
                out[j].add(i)
            elif step < -min_step_mm or (region_step_mm > 0 and step < 0 and rise < -region_step_mm):
                out[i].add(j)
    return out


def shoulder_rise_mm(heights_mm: np.ndarray, b_px: np.ndarray, a_px: np.ndarray, b_height_mm: float,
                     radius_px: float, min_px: int = 10) -> float:
    """How far the seen surface around a stalk's foot B rises above B: the 90th percentile of the
    stereo heights (`heights_mm`, NaN unmatched) within `radius_px` of B, on the side away from the
    stalk (the pixels not more than 2 px towards A), minus B's own height. -inf with no more than `min_px`
    matched pixels there.

    Why: a cluster that lies on another's shoulder, where the stalk lifts it, pins it. Inside one merged
    region, or through a region that does not touch, no border shows that (docs/accuracy.md,
    "Twenty-third round"), but its berries still stand over the foot. On the line, grasps whose
    surface rose more than 40 mm over B were pinned half the time, against 15 % overall."""
    h, w = heights_mm.shape
    r = float(radius_px)
    u0, u1 = int(max(np.floor(b_px[0] - r), 0)), int(min(np.ceil(b_px[0] + r) + 1, w))
    v0, v1 = int(max(np.floor(b_px[1] - r), 0)), int(min(np.ceil(b_px[1] + r) + 1, h))
    if u0 >= u1 or v0 >= v1:
        return float("-inf")
    win = heights_mm[v0:v1, u0:u1]
    dv, du = np.mgrid[v0:v1, u0:u1].astype(np.float64)
    du -= float(b_px[0])
    dv -= float(b_px[1])
    ab = np.asarray(a_px, float) - np.asarray(b_px, float)
    ab /= max(float(np.linalg.norm(ab)), 1e-6)
    sel = (du * du + dv * dv <= r * r) & (du * ab[0] + dv * ab[1] < 2.0) & np.isfinite(win)
    if int(sel.sum()) <= min_px:
        return float("-inf")
    return float(np.percentile(win[sel], 90)) - float(b_height_mm)


def stalk_over(labels: np.ndarray, own_label: int, a_px: np.ndarray, b_px: np.ndarray, a_height_mm: float,
               b_height_mm: float, side_px: tuple[float, float], foot_px: float, min_height_mm: float,
               min_share: float) -> set[int]:
    """The regions a cluster's stalk lies over: the labels (other than `own_label`) found on both sides
    of the stalk at `min_share` or more of the points along its chord B -> A past the foot, counting only
    points where the stalk stands at least `min_height_mm` above the belt (its height interpolated
    between B's and A's).

    The points start `foot_px` from B (the foot, where other regions may meet the stalk's own cluster)
    and are 1 px apart; at each, the labels between `side_px` (near, far) px from the chord, across it,
    are read on either side. A stalk lying on the belt beside a cluster has that cluster on one side only,
    a stalk between two clusters has a different one on each side, and a stalk on the belt inside a bay
    of one cluster is too low.

    Why: the world drapes a stalk over the clusters it crosses, and taking such a cluster drops the
    stalk with it (the cluster it belongs to is counted damaged) although none of its berries rests on the
    taken one, so neither the border test (lying_on) nor the raised shoulder sees it (docs/accuracy.md,
    "Thirty-second round": a sixth of the line's damaged clusters fell that way)."""
    a, b = np.asarray(a_px, float), np.asarray(b_px, float)
    chord = a - b
    length = float(np.linalg.norm(chord))
    if length <= foot_px + 1.0 or min_share <= 0:
        return set()
    d = chord / length
    n = np.array([-d[1], d[0]])
    t = np.arange(foot_px, length, 1.0)
    total = len(t)                                                      # the share is of the whole chord past the foot
    height = b_height_mm + (a_height_mm - b_height_mm) * t / length
    t = t[height >= min_height_mm]
    if not len(t):
        return set()
    pts = b + t[:, None] * d                                            # (k, 2) u, v along the chord
    offs = np.arange(np.floor(side_px[0]), np.ceil(side_px[1]) + 1.0)   # across the chord, one side
    h, w = labels.shape

    def side(sign: float) -> np.ndarray:
        q = pts[:, None, :] + sign * offs[None, :, None] * n             # (k, m, 2)
        u = np.clip(np.rint(q[..., 0]).astype(int), 0, w - 1)
        v = np.clip(np.rint(q[..., 1]).astype(int), 0, h - 1)
        return labels[v, u]                                              # (k, m)

    left, right = side(1.0), side(-1.0)
    out: set[int] = set()
    for lab in np.unique(np.concatenate([left.ravel(), right.ravel()])):
        if lab == 0 or lab == own_label:
            continue
        both = (left == lab).any(axis=1) & (right == lab).any(axis=1)
        if int(both.sum()) >= min_share * total:
            out.add(int(lab))
    return out

"""Occlusion degree e24 from stereo: how much of a cluster's outline a higher neighbour covers.

Eq 23 estimates e24 from one image: the region is cut in two along a line
through the stalk foot and the smaller half is taken as the occluded
remainder of the larger, e24 = (a1 + a2) / (2 a1). That holds for a
symmetric cluster half hidden along the cut, not for a cluster hidden on any
other side, and not at all in a stacked pile: on rendered piles its Spearman
correlation with the true visible share was 0.14 and -0.13 (seeds 7 and 3,
64-67 clusters, docs/perception.md "Occlusion").

With stereo the occlusion order is seen directly: a neighbour that lies on a
cluster is higher than the cluster where their outlines meet. Along a ring of
`ring_px` just outside the region, a pixel is covered when it belongs to
another region whose height there exceeds the region's own highest height
just inside by more than `min_step_mm`; e24 = 100 (1 - covered / ring) in
percent (100 = nothing lies on it). Same seeds: Spearman 0.68 and 0.61 with
the true visible share. It is also the cue for "pinned": a cluster that
something rests on fails the lift.
"""

from __future__ import annotations

import cv2
import numpy as np


def covered_ring_share(labels: np.ndarray, label: int, heights_mm: np.ndarray, ring_px: int,
                       min_step_mm: float, box: tuple[int, int, int, int] | None = None) -> float:
    """Share (0..1) of the ring just outside region `label` that a higher neighbour covers.

    `labels`: int region labels of the frame (0 = belt); `heights_mm`: height above the belt per
    pixel (NaN = unmatched: never counts as higher); `box` = (x, y, w, h) of the region (for speed)."""
    H, W = labels.shape
    r = max(int(ring_px), 1)
    if box is None:
        vs, us = np.nonzero(labels == label)
        if not len(vs):
            return float("nan")
        box = (int(us.min()), int(vs.min()), int(us.max() - us.min() + 1), int(vs.max() - vs.min() + 1))
    x, y, w, h = box
    x0, y0, x1, y1 = max(x - r - 1, 0), max(y - r - 1, 0), min(x + w + r + 1, W), min(y + h + r + 1, H)
    lab = labels[y0:y1, x0:x1]
    own = (lab == label).astype(np.uint8)
    if not own.any():
        return float("nan")
    ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    ring = (cv2.dilate(own, ker) > 0) & (own == 0)
    n_ring = int(ring.sum())
    others = ring & (lab > 0) & (lab != label)
    if not others.any():
        return 0.0          # no neighbour in the ring: nothing covers it (the height dilation not needed)
    hz = np.nan_to_num(np.asarray(heights_mm[y0:y1, x0:x1], np.float32), nan=-1e6)
    inner = (own > 0) & (cv2.erode(own, ker) == 0)
    own_top = cv2.dilate(np.where(inner, hz, -1e6).astype(np.float32), ker)   # own highest height nearby
    covered = others & (hz > own_top + float(min_step_mm)) & (own_top > -1e5)
    return float(covered.sum()) / n_ring if n_ring else 0.0


def e24_stereo(labels: np.ndarray, label: int, heights_mm: np.ndarray, ring_px: int, min_step_mm: float,
               box: tuple[int, int, int, int] | None = None) -> float:
    """e24 in percent: 100 (1 - covered ring share); 100 = nothing lies on the cluster."""
    share = covered_ring_share(labels, label, heights_mm, ring_px, min_step_mm, box)
    return 100.0 * (1.0 - share) if np.isfinite(share) else float("nan")

"""One cluster per visible stalk: a region holding k stalks is cut into k clusters.

A grape cluster has one stalk, so a region that still shows two stalks after the
neck and height-jump splits is (at least) two clusters of the same colour lying
against or on each other. Each stalk seeds its own cluster: the stalk pixels and
a short segment continuing the stalk's direction past its foot into the body
(the rachis runs on into the cluster, so the seed sits inside the right cluster
and not on the shared border). The seeds then grow together, breadth first,
inside the region minus the height jumps of the stereo map (geodesic Voronoi):
a seed walks around an occlusion edge (an upper cluster's outline on the one
beneath it) and through necks, instead of claiming the straight-line bisector
between the feet, which is what the nearest-foot rule did (docs/perception.md).
Immersion from the seeds does not work here: a stalk seed sits low on the
distance map, and the seed that first reaches a plateau floods all of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from grasp_fce_perception.label_fill import geodesic_voronoi, nearest_label_fill
from grasp_fce_perception.stalk_detection import StalkCandidate, StalkConfig, stalk_candidates


@dataclass
class StalkSplitConfig:
    """Settings of the per-stalk split (pixels; the pipeline converts from mm)."""

    seed_depth_px: float = 40.0       # how far past the foot the seed runs into the body
    seed_width_px: int = 3
    jump_mm_per_px: float = 2.5       # height gradient that is an occlusion edge (as depth_split)
    min_piece_px: int = 1000          # smaller pieces join their neighbour
    same_stalk_px: float = 28.0       # candidates whose feet are closer are one stalk (node arms, a gap)
    same_node_px: float = 0.0         # ... or whose free ends are closer: the two arms of one node (0 = off)

    def validate(self) -> None:
        if not np.isfinite(self.seed_depth_px) or self.seed_depth_px < 0:
            raise ValueError(f"stalk split seed_depth_px must be >= 0, got {self.seed_depth_px}")
        if self.seed_width_px < 1:
            raise ValueError(f"stalk split seed_width_px must be >= 1, got {self.seed_width_px}")
        if self.jump_mm_per_px <= 0:
            raise ValueError(f"stalk split jump_mm_per_px must be > 0, got {self.jump_mm_per_px}")
        if not np.isfinite(self.same_node_px) or self.same_node_px < 0:
            raise ValueError(f"stalk split same_node_px must be >= 0 (0 = off), got {self.same_node_px}")


def _seed_line(mask: np.ndarray, foot: np.ndarray, direction: np.ndarray, depth_px: float) -> np.ndarray:
    """Points (u, v) from the foot along `direction` while inside the mask (stops at the first gap)."""
    n = max(int(depth_px), 1)
    t = np.arange(n + 1, dtype=float)
    pts = foot[None, :] + t[:, None] * direction[None, :]
    iu = np.round(pts[:, 0]).astype(int)
    iv = np.round(pts[:, 1]).astype(int)
    inside = (iu >= 0) & (iv >= 0) & (iu < mask.shape[1]) & (iv < mask.shape[0])
    inside[inside] = mask[iv[inside], iu[inside]]
    if not inside.any():
        return pts[:0]
    first = int(np.argmax(inside))            # the foot may sit a pixel off the mask
    rest = inside[first:]
    stop = first + (int(np.argmin(rest)) if not rest.all() else len(rest))
    return pts[first:stop]


def height_barrier(mask: np.ndarray, height: np.ndarray | None, jump_mm_per_px: float) -> np.ndarray:
    """Pixels of `mask` on a height jump of the stereo map (an occlusion edge); none without heights."""
    if height is None:
        return np.zeros(mask.shape, bool)
    valid = np.isfinite(height) & mask
    hm = np.where(valid, height, 0.0).astype(np.float32)
    num = cv2.GaussianBlur(hm, (0, 0), 2.0)
    den = cv2.GaussianBlur(valid.astype(np.float32), (0, 0), 2.0)
    hs = np.where(den > 0.2, num / np.maximum(den, 1e-6), 0.0).astype(np.float32)
    g = np.hypot(cv2.Sobel(hs, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(hs, cv2.CV_32F, 0, 1, ksize=3)) / 8.0
    return (g > jump_mm_per_px) & (den > 0.5) & mask


def distinct_stalks(cands: list[StalkCandidate], same_px: float, same_node_px: float = 0.0) -> list[StalkCandidate]:
    """Candidates of different stalks: of two whose feet are within `same_px`, or whose free ends are
    within `same_node_px` (> 0), the longer one stays.

    The two arms of a node, or a stalk crossed by a berry, are two thin parts of one stalk;
    seeding both would cut one cluster in two. A node's arms enter the cluster at two shoulder
    berries up to ~50 mm apart, farther than `same_px`, but they leave it towards one point, the
    node, so their far ends meet; two clusters' stalks seldom end that close (docs/perception.md,
    "Twenty-fourth round").
    """
    kept: list[StalkCandidate] = []
    for c in sorted(cands, key=lambda c: -c.reach_px):
        if all(np.linalg.norm(c.foot - k.foot) >= same_px
               and not (same_node_px > 0 and np.linalg.norm(c.tip - k.tip) < same_node_px) for k in kept):
            kept.append(c)
    return kept


def split_by_stalk_seeds(mask: np.ndarray, height: np.ndarray | None, stalk_cfg: StalkConfig,
                         cfg: StalkSplitConfig, light: np.ndarray | None = None) -> np.ndarray:
    """Label image (0 = outside, 1..k) of one region (bool crop), one label per visible stalk.

    Regions with fewer than two stalks come back as one label. `height` (mm, NaN where
    unmatched, same crop) adds the occlusion edges as barriers; None uses necks only.
    `light` (Lab L of the crop) lets the darkness test drop slivers of berries.
    """
    cfg.validate()
    m = mask.astype(bool)
    cands = distinct_stalks(stalk_candidates(m, stalk_cfg, light), cfg.same_stalk_px, cfg.same_node_px)
    if len(cands) < 2:
        return m.astype(np.int32)
    markers = np.zeros(m.shape, np.int32)
    for k, c in enumerate(cands, start=1):
        markers[c.pixels[:, 1], c.pixels[:, 0]] = k
        line = _seed_line(m, c.foot, c.inward, cfg.seed_depth_px)
        if len(line) >= 2:
            pts = np.round(line).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(markers, [pts], False, k, cfg.seed_width_px)
    markers[~m] = 0
    lab = geodesic_voronoi(markers, m & ~height_barrier(m, height, cfg.jump_mm_per_px))
    lab = nearest_label_fill(lab, m)
    sizes = np.bincount(lab.ravel(), minlength=len(cands) + 1)
    small = [i for i in range(1, len(cands) + 1) if 0 < sizes[i] < cfg.min_piece_px]
    if small and len(small) < len(cands):
        keep = np.where(np.isin(lab, small), 0, lab)
        lab = nearest_label_fill(keep, m)
    used = np.unique(lab[lab > 0])
    relabel = np.zeros(len(cands) + 1, np.int32)
    relabel[used] = np.arange(1, len(used) + 1)
    return relabel[lab]

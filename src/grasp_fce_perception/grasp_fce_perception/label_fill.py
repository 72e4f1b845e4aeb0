"""Completing a partial label image inside a mask (every pixel takes its nearest label, or the label
that reaches it first by paths inside the mask), and which pieces of a split to keep.

Shared by the region splitters (necks, segmentation points, height jumps, stalk
seeds): each cuts a region into cores and then gives the cut lines and crumbs
back to the nearest core; and by the learned regions (stalks grown from the body
they leave). It lives on its own so that the splitters do not
import each other (contour_split and cluster_segmentation formed an import
cycle through it).
"""

from __future__ import annotations

import cv2
import numpy as np


def nearest_label_fill(labels: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Give every unlabelled pixel of `mask` the label of the nearest labelled pixel."""
    lab = labels.astype(np.int32).copy()
    todo = mask & (lab == 0)
    if not todo.any() or not (lab > 0).any():
        return np.where(mask, lab, 0)
    unlabelled = lab == 0
    src = unlabelled.astype(np.uint8)          # zeros of src = labelled pixels
    _, idx = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    # DIST_LABEL_PIXEL numbers the zero pixels 1, 2, ... in raster order, the order of a boolean
    # index: no nonzero() and scatter over every labelled pixel (half of this function's time)
    seeds = np.concatenate((np.zeros(1, np.int32), lab[~unlabelled]))
    lab[todo] = seeds[idx[todo]]
    return np.where(mask, lab, 0)


_KERNEL3 = np.ones((3, 3), np.uint8)


def grow_labels_into(lab: np.ndarray, allowed: np.ndarray,
                     scratch: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """Grow the labels of `lab` (uint8, 0 = none) into the pixels of `allowed` (uint8, 255 = may be
    labelled) by 3 x 3 steps until no more is reached; each reached pixel takes its neighbours' largest label.

    A breadth-first growth in four OpenCV calls per step on uint8 images, in place: `lab` gains the
    labels and `allowed` keeps the pixels that were not reached. `scratch`: two uint8 buffers of
    lab's shape, reused by a caller that grows many times (the immersion's levels)."""
    grown, free = scratch if scratch is not None else (np.empty_like(lab), np.empty_like(lab))
    cv2.bitwise_and(allowed, cv2.compare(lab, 0, cv2.CMP_EQ, dst=free), dst=allowed)
    n_allowed = cv2.countNonZero(allowed)
    while n_allowed:
        # allowed pixels take their neighbours' largest label (0 where none is labelled yet),
        # then leave the allowed set
        cv2.copyTo(cv2.dilate(lab, _KERNEL3, dst=grown), allowed, lab)
        cv2.bitwise_and(allowed, cv2.compare(lab, 0, cv2.CMP_EQ, dst=free), dst=allowed)
        n_left = cv2.countNonZero(allowed)
        if n_left == n_allowed:
            break
        n_allowed = n_left


def grow_wide_labels_into(lab: np.ndarray, allowed: np.ndarray) -> None:
    """grow_labels_into for more than 255 labels: `lab` float32 (0 = none, exact up to 2**24),
    `allowed` bool, both changed in place. The same steps (3 x 3, each reached pixel takes its
    neighbours' largest label), in float32 dilations; shared by the immersion
    (cluster_segmentation.flood_from_markers) and the stalk split's geodesic Voronoi."""
    allowed &= lab == 0
    while allowed.any():
        grown = cv2.dilate(lab, _KERNEL3)
        new = allowed & (grown > 0)
        if not new.any():
            break
        np.copyto(lab, grown, where=new)
        allowed &= ~new


def geodesic_voronoi(markers: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """Each pixel of `allowed` takes the label of the seed it reaches first by paths inside `allowed`.

    Breadth-first growth of all seeds at once (3x3 steps; where two meet, the larger label): walls
    (background, height jumps) are walked around, so a seed does not claim pixels behind an
    occlusion edge or a neck. Up to 255 seeds the growth runs on uint8 images (grow_labels_into).
    """
    if int(markers.max(initial=0)) <= 255:
        lab8 = np.where(allowed, markers, 0).astype(np.uint8)
        grow_labels_into(lab8, allowed.astype(np.uint8) * np.uint8(255))
        return lab8.astype(np.int32)
    lab = np.where(allowed, markers, 0).astype(np.float32)
    grow_wide_labels_into(lab, allowed.astype(bool))     # a copy: the caller's mask stays as it was
    return lab.astype(np.int32)


def pieces_to_keep(parts: np.ndarray, mask: np.ndarray, min_px: float) -> list[np.ndarray]:
    """The pieces (bool masks) of a region's split that are large enough for a cluster (>= `min_px`);
    when none is but the region is, the region whole.

    Why: a split may cut one cluster into pieces all smaller than a cluster (a watershed on an elongated
    lone cluster cut 9,495 px into 4,366 / 3,882 / 1,247 with 4,800 px the minimum); dropping every piece
    dropped the cluster, frame after frame, where the region unsplit is a cluster (docs/perception.md,
    "Eighteenth round")."""
    pieces = [parts == k for k in range(1, int(parts.max()) + 1)]
    kept = [p for p in pieces if int(p.sum()) >= min_px]
    if not kept and int(mask.sum()) >= min_px:
        return [mask.astype(bool)]
    return kept

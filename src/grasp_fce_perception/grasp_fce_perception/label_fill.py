"""Completing a partial label image inside a mask: every pixel takes its nearest label.

Shared by the region splitters (necks, segmentation points, height jumps, stalk
seeds): each cuts a region into cores and then gives the cut lines and crumbs
back to the nearest core. It lives on its own so that the splitters do not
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

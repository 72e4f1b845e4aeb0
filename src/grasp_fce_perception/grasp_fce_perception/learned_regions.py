"""Cluster regions from a small convolutional net: cluster centres and each pixel's offset to its own.

Why: twenty-five rounds of hand-made cues (saturation necks, height jumps, stalk seeds, stalks over
berries) left the segmentation of stacked piles the weaker half of perception (docs/perception.md,
"Twenty-fifth round": the true regions would cut the line's damage by a third to a half). Touching
clusters of one variety differ in small things at once (berry arrangement, tint, shadow, height), which
a net learns from rendered piles with their true labels. The formulation is the centre-and-offset one of
Panoptic-DeepLab (Cheng et al., CVPR 2020): a heat map peaks at each cluster's visible centroid, and every
foreground pixel regresses the vector to its own cluster's centroid; a pixel belongs to the detected
centre nearest to where its vector points. Unlike a border map, this needs no closed border between two
clusters, and the two visible pieces of a cluster cut by another one point to the same centre.

Input, at a quarter of the image resolution (320 x 240 for 1280 x 960): the left image's RGB (0-1) times
the foreground (so the belt's colour does not matter), the stereo height above the belt / 100 mm (0 where
unmatched), a matched flag, and the foreground (the belt model's segmentation). Output: the centre heat
map (a logit) and the offset (dx, dy) in quarter-resolution pixels / OFFSET_SCALE.

The net runs with OpenCV's dnn module from an ONNX file, so perception needs nothing beyond OpenCV at run
time. It is trained by scripts/region_net/train.py (PyTorch, a development dependency only) on piles
rendered by scripts/region_net/make_data.py and on the closed-loop line's own frames
(scripts/region_net/line_frames.sh; docs/perception.md, "Twenty-sixth round" and "Twenty-seventh round").
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.ndimage import find_objects

from grasp_fce_perception.label_fill import geodesic_voronoi, nearest_label_fill

INPUT_SIZE = (320, 240)          # (width, height) the shipped net was trained at: a quarter of 1280 x 960
INPUT_CHANNELS = 6               # R, G, B (times foreground), height / 100 mm, matched flag, foreground
OUTPUT_CHANNELS = 3              # centre heat logit, dx, dy
OFFSET_SCALE = 50.0              # the net's offsets are in input pixels / this
HEIGHT_SCALE_MM = 100.0          # the height channel is mm / this, clipped to [0, 3]
UNMATCHED = -100.0               # height stored for unmatched pixels before the flag is taken
DEFAULT_MODEL = Path(__file__).resolve().parent / "models" / "region_net.onnx"
THIN_RULES = ("vote", "grow")


@dataclass
class LearnedRegionsConfig:
    """Settings of the learned segmentation, in input (quarter-resolution) pixels where not said."""

    model: str = ""                  # ONNX file; "" = the net shipped with the package (DEFAULT_MODEL)
    thin_px: int = 0                 # > 0: foreground parts an opening with a disc this wide (full px) removes
    #                                  (stalks) take the label of the body they leave, not the net's
    centre_threshold: float = 0.3    # a heat-map peak above this (0-1) is a cluster centre
    centre_spacing_px: int = 21      # peaks closer than this (a square window) are one centre: 21 px =
    #                                  61 mm at 1280 x 960 (9 split long lone clusters in two on the line)
    foreground_share: float = 0.3    # an input pixel is foreground when this share of its full pixels is
    min_instance_px: int = 30        # centres whose pixels number fewer (input px) are dropped
    thin_rule: str = "vote"          # with thin_px: a thin part touching two bodies goes "vote": whole to the one
    #                                  most of its offsets point to | "grow": is shared by geodesic growth from them

    def validate(self) -> None:
        if not 0.0 < self.centre_threshold < 1.0:
            raise ValueError(f"learned centre_threshold must be in (0, 1), got {self.centre_threshold}")
        if self.centre_spacing_px < 1:
            raise ValueError(f"learned centre_spacing_px must be >= 1, got {self.centre_spacing_px}")
        if not 0.0 < self.foreground_share < 1.0:
            raise ValueError(f"learned foreground_share must be in (0, 1), got {self.foreground_share}")
        if self.min_instance_px < 1:
            raise ValueError(f"learned min_instance_px must be >= 1, got {self.min_instance_px}")
        if self.thin_px < 0:
            raise ValueError(f"learned thin_px must be >= 0 (0 = off), got {self.thin_px}")
        if self.thin_rule not in THIN_RULES:
            raise ValueError(f"learned thin_rule must be one of {THIN_RULES}, got {self.thin_rule!r}")


class RegionNet:
    """The ONNX net, loaded once and checked: one forward pass on a blank input must give the expected shape.

    cv2.dnn.Net is not safe to share between threads that run it at once: a lock serialises forward()."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ValueError(f"learned segmentation model {self.path}: no such file")
        try:
            self._net = cv2.dnn.readNetFromONNX(str(self.path))
        except cv2.error as exc:
            raise ValueError(f"learned segmentation model {self.path}: OpenCV cannot read it as ONNX "
                             f"({str(exc).strip().splitlines()[-1]})") from exc
        self._lock = threading.Lock()
        w, h = INPUT_SIZE
        out = self.predict(np.zeros((INPUT_CHANNELS, h, w), np.float32))
        if out.shape != (OUTPUT_CHANNELS, h, w):
            raise ValueError(f"learned segmentation model {self.path}: output shape {out.shape} for a "
                             f"{INPUT_CHANNELS}x{h}x{w} input, expected {(OUTPUT_CHANNELS, h, w)}")

    def predict(self, x: np.ndarray) -> np.ndarray:
        """(INPUT_CHANNELS, h, w) float32 -> (OUTPUT_CHANNELS, h, w) float32."""
        with self._lock:
            self._net.setInput(np.ascontiguousarray(x[None], np.float32))
            try:
                out = self._net.forward()
            except cv2.error as exc:
                raise ValueError(f"learned segmentation model {self.path}: forward pass failed on a "
                                 f"{x.shape} input ({str(exc).strip().splitlines()[-1]})") from exc
        return np.asarray(out[0], np.float32)


_NETS: dict[str, RegionNet] = {}
_NETS_LOCK = threading.Lock()


def load_region_net(model: str = "") -> RegionNet:
    """The net of `model` ("" = the shipped one), loaded on first use and kept (a node loads it once)."""
    path = str(Path(model).expanduser()) if model else str(DEFAULT_MODEL)
    with _NETS_LOCK:
        net = _NETS.get(path)
        if net is None:
            net = _NETS[path] = RegionNet(path)
    return net


def net_input(left_rgb: np.ndarray, heights_mm: np.ndarray | None,
              foreground: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The net's input (INPUT_CHANNELS, h, w) and the foreground share of each input pixel (h, w).

    `heights_mm`: the stereo height map (NaN unmatched) or None (every pixel unmatched)."""
    size = INPUT_SIZE
    rgb = cv2.resize(left_rgb, size, interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    fg = cv2.resize(foreground.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    if heights_mm is None:
        h = np.full(fg.shape, UNMATCHED, np.float32)
    else:
        h = cv2.resize(np.nan_to_num(heights_mm, nan=UNMATCHED).astype(np.float32), size,
                       interpolation=cv2.INTER_NEAREST)
    # the training data stored the heights as float16: the same rounding here
    h = h.astype(np.float16).astype(np.float32)
    matched = (h > UNMATCHED / 2).astype(np.float32)
    hh = np.clip(np.where(matched > 0, h, 0.0), 0.0, 3.0 * HEIGHT_SCALE_MM) / HEIGHT_SCALE_MM
    x = np.concatenate([rgb * fg[..., None], hh[..., None], matched[..., None], fg[..., None]], axis=-1)
    return np.ascontiguousarray(x.transpose(2, 0, 1)), fg


def centres(heat_logit: np.ndarray, mask: np.ndarray, threshold: float, spacing_px: int) -> np.ndarray:
    """(k, 2) (row, col) of the heat map's peaks: above `threshold` (after the logistic), the largest
    value within a `spacing_px` square, on the input foreground `mask`."""
    heat = 1.0 / (1.0 + np.exp(-heat_logit.astype(np.float32)))
    top = cv2.dilate(heat, np.ones((spacing_px, spacing_px), np.uint8))
    rows, cols = np.nonzero((heat >= top) & (heat > threshold) & mask)
    return np.stack([rows, cols], axis=1)


def regions_from_output(out: np.ndarray, foreground: np.ndarray, fg_share: np.ndarray,
                        cfg: LearnedRegionsConfig) -> np.ndarray:
    """Full-resolution label image (int32, 0 = background) from the net's output.

    Every full-resolution foreground pixel whose input pixel is foreground follows its bilinearly
    interpolated offset to the nearest centre (so region borders are as fine as the image, not the
    input grid); with cfg.thin_px > 0 the parts an opening with that disc removes (stalks) go to the body
    they leave instead (one that touches two bodies: cfg.thin_rule), and the other foreground pixels
    (edges) take the nearest labelled pixel's label. Centres that gather fewer than cfg.min_instance_px
    input pixels are dropped first."""
    H, W = foreground.shape
    labels = np.zeros((H, W), np.int32)
    mask = fg_share > cfg.foreground_share
    peaks = centres(out[0], mask, cfg.centre_threshold, cfg.centre_spacing_px)
    if len(peaks) == 0:
        return labels
    # the instance sizes at input resolution
    ys, xs = np.nonzero(mask)
    py = ys + out[2][ys, xs] * OFFSET_SCALE
    px = xs + out[1][ys, xs] * OFFSET_SCALE
    nearest = ((py[:, None] - peaks[None, :, 0]) ** 2 + (px[:, None] - peaks[None, :, 1]) ** 2).argmin(axis=1)
    peaks = peaks[np.bincount(nearest, minlength=len(peaks)) >= cfg.min_instance_px].astype(np.float32)
    if len(peaks) == 0:
        return labels
    bx, by, bw, bh = cv2.boundingRect(foreground.astype(np.uint8))
    fg = foreground[by:by + bh, bx:bx + bw]
    sx, sy = W / mask.shape[1], H / mask.shape[0]
    inside = cv2.resize(mask.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST)[by:by + bh, bx:bx + bw] > 0
    thin = np.zeros(fg.shape, bool)
    if cfg.thin_px > 0:
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.thin_px, cfg.thin_px))
        thin = fg & (cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_OPEN, disc) == 0)
    vv, uu = np.nonzero(fg & inside & ~thin)
    offx = cv2.resize(out[1], (W, H), interpolation=cv2.INTER_LINEAR)[by:by + bh, bx:bx + bw][vv, uu]
    offy = cv2.resize(out[2], (W, H), interpolation=cv2.INTER_LINEAR)[by:by + bh, bx:bx + bw][vv, uu]
    ux, uy = _input_coords(uu, vv, (bx, by), (sx, sy))
    qx, qy = ux + offx * OFFSET_SCALE, uy + offy * OFFSET_SCALE
    best = np.full(len(vv), np.inf, np.float32)
    lab = np.zeros(len(vv), np.int32)
    for k, (cy, cx) in enumerate(peaks, start=1):
        d = (qx - cx) ** 2 + (qy - cy) ** 2
        closer = d < best
        best[closer] = d[closer]
        lab[closer] = k
    crop = np.zeros(fg.shape, np.int32)
    crop[vv, uu] = lab
    if cfg.thin_px > 0 and cfg.thin_rule == "vote":
        _thin_parts_by_vote(crop, thin, out, peaks, (bx, by), (sx, sy))
    if cfg.thin_px > 0:
        # the thin parts grow from the labelled body (geodesic_voronoi runs on uint8 images up to 255 labels:
        # the learned_regions stage 49 instead of 63 ms median on seed 7, docs/perception.md,
        # "Twenty-seventh round"); the labelled pixels are its seeds and stay as they are
        crop = geodesic_voronoi(crop, thin | (crop > 0))
    labels[by:by + bh, bx:bx + bw] = nearest_label_fill(crop, fg)
    return labels


def _input_coords(u: np.ndarray, v: np.ndarray, origin: tuple[int, int],
                  scale: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Net input coordinates (x, y) of the centres of full-resolution pixels (u, v) of a crop whose top-left
    pixel is `origin` in the image; `scale`: full pixels per input pixel (x, y)."""
    return (u + origin[0] + 0.5) / scale[0] - 0.5, (v + origin[1] + 0.5) / scale[1] - 0.5


def _thin_parts_by_vote(crop: np.ndarray, thin: np.ndarray, out: np.ndarray, peaks: np.ndarray,
                        origin: tuple[int, int], scale: tuple[float, float]) -> None:
    """In `crop` (the body labels, 0 on the thin parts, changed in place), each thin component (8-connected)
    that touches two or more bodies is given whole to the one of them that most of its pixels' offsets point to.

    Why: grown from both bodies, such a stalk is cut where the two growths meet, and each body keeps a piece
    too short for a stalk (with the vote the learned regions alone sorted 500 instead of 488 of the 16 tuning
    runs' clusters and damaged 41 instead of 47: docs/perception.md, "Twenty-eighth round"). A component
    touching one body is left to the growth.
    `origin` is the crop's place in the image, `scale` the full pixels per input pixel (x, y)."""
    n, comp = cv2.connectedComponents(thin.astype(np.uint8), connectivity=8)
    if n <= 1:
        return
    k3 = np.ones((3, 3), np.uint8)
    for i, box in enumerate(find_objects(comp), start=1):
        if box is None:
            continue
        y0, y1 = max(box[0].start - 1, 0), min(box[0].stop + 1, comp.shape[0])
        x0, x1 = max(box[1].start - 1, 0), min(box[1].stop + 1, comp.shape[1])
        own = comp[y0:y1, x0:x1] == i
        ring = cv2.dilate(own.astype(np.uint8), k3).astype(bool) & ~own
        touched = np.unique(crop[y0:y1, x0:x1][ring])
        touched = touched[touched > 0]
        if len(touched) < 2:
            continue
        vv, uu = np.nonzero(own)
        # each pixel's target in input coordinates: its own position plus the offset of its input pixel
        ux, uy = _input_coords(uu + x0, vv + y0, origin, scale)
        iu = np.clip(np.rint(ux).astype(int), 0, out.shape[2] - 1)
        iv = np.clip(np.rint(uy).astype(int), 0, out.shape[1] - 1)
        qx, qy = ux + out[1][iv, iu] * OFFSET_SCALE, uy + out[2][iv, iu] * OFFSET_SCALE
        cand = peaks[touched - 1]
        d = (qy[:, None] - cand[None, :, 0]) ** 2 + (qx[:, None] - cand[None, :, 1]) ** 2
        votes = np.bincount(d.argmin(axis=1), minlength=len(touched))
        crop[y0:y1, x0:x1][own] = int(touched[int(np.argmax(votes))])


def learned_regions(left_rgb: np.ndarray, heights_mm: np.ndarray | None, foreground: np.ndarray,
                    cfg: LearnedRegionsConfig, net: RegionNet | None = None) -> np.ndarray:
    """Label image of the clusters in a rectified left image (the net of cfg.model unless `net` is given)."""
    if not foreground.any():
        return np.zeros(foreground.shape, np.int32)
    net = net or load_region_net(cfg.model)
    x, share = net_input(left_rgb, heights_mm, foreground)
    return regions_from_output(net.predict(x), foreground, share, cfg)

"""Belt appearance: what colour the empty belt is, so clusters are foreground on any belt.

The article segments in the HSV S channel, which assumes a grey, unsaturated
belt: on a green or blue belt S is high everywhere and most of the image
becomes foreground. Here the background is modelled as "near neutral OR near
the belt's chromaticity": a pixel's foreground score is the smaller of its
plain saturation (steel guards, highlights, a grey or white belt) and its
saturation after white-balancing by the belt colour (von Kries: each channel
divided by the belt's, so the belt and its shadows become neutral). On a grey
belt the two agree and the score is the article's S; on a coloured belt the
belt drops to ~0 while the yellow-green berries and green-brown stalks keep
their saturation.

The belt colour comes from, in this order: a model learned from frames of the
empty belt (the line shows it between batches), a configured colour, or an
estimate from the frame itself (the most frequent chromaticity, accepted only
when it covers enough of the image, else a neutral belt is assumed).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

NEUTRAL = np.array([128.0, 128.0, 128.0])


@dataclass
class BeltModel:
    """Belt colour (mean RGB 0-255 of the belt's dominant chromaticity) and where it came from."""

    rgb: np.ndarray
    source: str                # "learned" | "parameter" | "frame" | "neutral"
    share: float = 1.0         # share of the (valid) pixels that showed this chromaticity

    def __post_init__(self) -> None:
        self.rgb = np.asarray(self.rgb, float).reshape(3)
        if not np.all(np.isfinite(self.rgb)) or np.any(self.rgb <= 0) or np.any(self.rgb > 255):
            raise ValueError(f"belt colour must be three values in (0, 255], got {self.rgb.tolist()}")

    @property
    def saturation(self) -> float:
        """HSV S of the belt colour (0-1)."""
        return float(self.rgb.max() - self.rgb.min()) / float(self.rgb.max())

    @property
    def is_neutral(self) -> bool:
        return self.saturation < 0.04


def dominant_colour(rgb: np.ndarray, min_value: int = 40, bin_width: float = 0.01,
                    step: int = 8) -> tuple[np.ndarray, float]:
    """Mean RGB of the most frequent chromaticity (r, g) of an image, and the share of pixels near it.

    Works on a `step`-times reduced image (area average): the belt's texture averages out.
    """
    small = cv2.resize(rgb, (max(rgb.shape[1] // step, 1), max(rgb.shape[0] // step, 1)),
                       interpolation=cv2.INTER_AREA).reshape(-1, 3).astype(np.float64)
    small = small[small.max(axis=1) >= min_value]
    if len(small) == 0:
        return NEUTRAL.copy(), 0.0
    chrom = small[:, :2] / small.sum(axis=1, keepdims=True)
    nb = round(1.0 / bin_width)
    hist, _, _ = np.histogram2d(chrom[:, 0], chrom[:, 1], bins=nb, range=[[0, 1], [0, 1]])
    hist = cv2.GaussianBlur(hist.astype(np.float32), (0, 0), 1.0)
    i, j = np.unravel_index(int(np.argmax(hist)), hist.shape)
    mode = np.array([(i + 0.5) * bin_width, (j + 0.5) * bin_width])
    near = np.linalg.norm(chrom - mode, axis=1) <= 2.0 * bin_width
    if not near.any():
        return NEUTRAL.copy(), 0.0
    return small[near].mean(axis=0), float(near.mean())


def learn_belt_model(frames: list[np.ndarray], min_value: int = 40) -> BeltModel:
    """Belt model from frames of the empty belt (RGB uint8): the dominant colour over all of them."""
    if not frames:
        raise ValueError("learning the belt needs at least one frame of the empty belt")
    cols, shares = zip(*(dominant_colour(f, min_value) for f in frames), strict=True)
    return BeltModel(rgb=np.median(np.array(cols), axis=0), source="learned", share=float(np.min(shares)))


def estimate_belt_model(rgb: np.ndarray, min_share: float = 0.3, min_value: int = 40) -> BeltModel:
    """Belt model from a frame with clusters on it: its dominant colour when that covers at least
    `min_share` of the image (the belt shows between the clusters), else a neutral belt."""
    col, share = dominant_colour(rgb, min_value)
    if share < min_share:
        return BeltModel(rgb=NEUTRAL, source="neutral", share=share)
    return BeltModel(rgb=col, source="frame", share=share)


NOISE_ALLOWANCE = 4.0   # grey levels (sRGB) per channel that sensor noise explains
S_PER_CHROMA = 1.8      # HSV S per unit of linear-light chromaticity offset from neutral, for the berry and
#                         stalk colours (berries: 0.40 / 0.234, stalks: 0.53 / 0.287): keeps the score on S's scale
_LUT_BITS = 6           # the score is tabulated on 64 levels per channel


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB 0-255 -> linear light 0-1 (IEC 61966-2-1)."""
    c = np.asarray(c, np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _chromaticity(rgb_linear: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb_linear, np.float64)
    return rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-12)


_GRID: dict[float, tuple[np.ndarray, np.ndarray]] = {}


def _colour_grid(noise_allowance: float) -> tuple[np.ndarray, np.ndarray]:
    """Belt-independent part of the score table, computed once: the linear-light chromaticity
    offset from neutral of every quantised colour, and the offset that noise explains there."""
    if noise_allowance not in _GRID:
        q = (np.arange(1 << _LUT_BITS, dtype=np.float32) + 0.5) * (256.0 / (1 << _LUT_BITS))
        srgb = np.stack(np.meshgrid(q, q, q, indexing="ij"), axis=-1).reshape(-1, 3)
        lin = srgb_to_linear(srgb).astype(np.float32)
        total = np.maximum(lin.sum(axis=1), 1e-6)
        offset = (lin / total[:, None] - 1.0 / 3.0).astype(np.float32)
        moved = srgb_to_linear(np.minimum(srgb + noise_allowance, 255.0)).astype(np.float32)
        _GRID[noise_allowance] = (offset, (np.linalg.norm(moved - lin, axis=1) / total).astype(np.float32))
    return _GRID[noise_allowance]


def belt_score_table(belt_chromaticity: np.ndarray, noise_allowance: float = NOISE_ALLOWANCE) -> np.ndarray:
    """Foreground score (uint8) of every RGB colour quantised to 64 levels per channel, for a belt of
    the given linear-light chromaticity (r, g, b summing to 1).

    Background is any mix of a neutral colour (steel guards, highlights) and the belt's colour,
    at any brightness: the segment from neutral to the belt's chromaticity, in linear light (a
    shadow scales the light linearly, which in gamma-encoded sRGB would shift the chromaticity
    towards the belt's strongest channel). A colour's score is its chromaticity distance from
    that segment, less the shift `noise_allowance` grey levels per channel cause at its
    brightness, on the S scale (S_PER_CHROMA)."""
    offset, shift = _colour_grid(float(noise_allowance))
    d = (np.asarray(belt_chromaticity, np.float64) - 1.0 / 3.0).astype(np.float32)
    t = np.clip(offset @ d / max(float(d @ d), 1e-12), 0.0, 1.0)
    perp = np.linalg.norm(offset - t[:, None] * d[None, :], axis=1)
    perp = np.maximum(perp - shift, 0.0)
    return np.clip(255.0 * S_PER_CHROMA * perp, 0, 255).astype(np.uint8)


_TABLES: dict[tuple, np.ndarray] = {}
_QUANT = (np.arange(256) >> (8 - _LUT_BITS)).astype(np.int16)
_ROW_OF_R = _QUANT << _LUT_BITS          # table row of a colour: its quantised (R, G)
_ROW_OF_G = _QUANT.copy()
_COL_OF_B = _QUANT.copy()                # table column: its quantised B


def foreground_saturation(rgb: np.ndarray, belt: BeltModel | None, s: np.ndarray | None = None,
                          planes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Per-pixel foreground score, uint8 0-255 on the scale of HSV S.

    With no belt model or a neutral belt this is the HSV S channel (the article's; `s`: that
    channel if the caller has it already). On a coloured belt it is the chromaticity distance
    from the neutral-to-belt segment (belt_score_table): the belt, its shadows and its mixtures
    with the steel guards are background, berries and stalks keep a score close to their S
    (`planes`: cv2.split(rgb) if the caller has it already)."""
    if belt is None or belt.is_neutral:
        return s if s is not None else cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)[:, :, 1]
    # the table depends only on the belt's chromaticity: frames of one belt share it (building
    # one costs ~15 ms after the first, a lookup ~5 ms); steps of 0.004 move the score by ~2 levels
    chrom = np.round(_chromaticity(srgb_to_linear(belt.rgb)) / 0.004) * 0.004
    key = tuple(chrom.round(4))
    table = _TABLES.get(key)
    if table is None:
        if len(_TABLES) > 8:
            _TABLES.clear()
        table = _TABLES[key] = belt_score_table(chrom)
    # the lookup as a remap of the table seen as a (R, G) x B image, with int16 coordinates from
    # per-channel LUTs: same values as table[idx] in a quarter of the time (a 32-bit index image
    # and numpy's gather from it cost 12-25 ms per frame)
    r, g, b = planes if planes is not None else cv2.split(rgb)
    rows = cv2.add(cv2.LUT(r, _ROW_OF_R), cv2.LUT(g, _ROW_OF_G))
    return cv2.remap(table.reshape(1 << (2 * _LUT_BITS), 1 << _LUT_BITS), cv2.merge((cv2.LUT(b, _COL_OF_B), rows)),
                     None, cv2.INTER_NEAREST)

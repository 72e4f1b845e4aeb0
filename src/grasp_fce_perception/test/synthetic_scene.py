"""Small synthetic top-view images of grape clusters with known answers.

Drawn here (not by the world's renderer) so that each pipeline stage can be
tested alone: berries are shaded ellipses with a specular highlight, the belt
is a low-saturation textured grey, stalks are thin green or brown bars.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

BELT_RGB = (70, 72, 75)
BERRY_RGB = np.array([196, 206, 96], dtype=np.float32)   # yellow-green White Rosa-like
GREEN_STALK = (80, 130, 40)
BROWN_STALK = (120, 85, 45)


@dataclass
class SynthCluster:
    centre: tuple[float, float]          # px (u, v) of the cluster body centre
    axes: tuple[float, float]            # semi-axes of the body envelope, px
    angle_deg: float                     # body major axis direction in the image
    berry_radius: float = 9.0
    stalk_length: float = 60.0           # px, from the body edge outwards
    stalk_width: int = 5
    stalk_rgb: tuple[int, int, int] = GREEN_STALK
    berries: list[tuple[float, float]] = field(default_factory=list)
    node_length: float = 0.0             # > 0: a node this far (px) outside the body, two arms into it
    stalk_a: tuple[float, float] = (0.0, 0.0)
    stalk_b: tuple[float, float] = (0.0, 0.0)
    arm_ends: list[tuple[float, float]] = field(default_factory=list)


def _draw_berry(img: np.ndarray, u: float, v: float, r: float, rng: np.random.Generator) -> None:
    """A shaded oval berry: dark rim, bright centre, small white highlight up-left."""
    h, w = img.shape[:2]
    x0, x1 = max(int(u - r - 2), 0), min(int(u + r + 3), w)
    y0, y1 = max(int(v - r * 1.15 - 2), 0), min(int(v + r * 1.15 + 3), h)
    yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
    d2 = ((xx - u) / r) ** 2 + ((yy - v) / (1.15 * r)) ** 2
    inside = d2 <= 1.0
    shade = np.clip(1.0 - 0.55 * d2, 0.3, 1.0)[..., None]
    col = BERRY_RGB * shade * rng.uniform(0.92, 1.05)
    hl = ((xx - (u - 0.3 * r)) ** 2 + (yy - (v - 0.35 * r)) ** 2) <= (0.22 * r) ** 2
    col = np.where(hl[..., None], np.array([250, 250, 245], np.float32), col)
    patch = img[y0:y1, x0:x1]
    patch[inside] = np.clip(col[inside], 0, 255).astype(np.uint8)


def render(clusters: list[SynthCluster], size: tuple[int, int] = (480, 360), seed: int = 0,
           labels_out: np.ndarray | None = None) -> np.ndarray:
    """Draw the clusters in list order (later ones on top); fills berries/stalk answers in place."""
    rng = np.random.default_rng(seed)
    w, h = size
    img = np.empty((h, w, 3), np.uint8)
    img[:] = BELT_RGB
    noise = rng.normal(0.0, 4.0, (h, w, 1))
    img = np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)
    for idx, c in enumerate(clusters, start=1):
        a, b = c.axes
        th = np.deg2rad(c.angle_deg)
        ux, uy = np.cos(th), np.sin(th)
        # stalk leaves the body at the end of the major axis, pointing outwards
        bu, bv = c.centre[0] + ux * a * 0.9, c.centre[1] + uy * a * 0.9
        c.arm_ends = []
        if c.node_length > 0:
            eu, ev = bu, bv
            bu, bv = eu + ux * c.node_length, ev + uy * c.node_length
            spread = 0.45 * c.node_length + 8
            for sgn in (1, -1):
                du, dv = eu - uy * spread * sgn - ux * 6, ev + ux * spread * sgn - uy * 6
                c.arm_ends.append((du, dv))
                cv2.line(img, (round(bu), round(bv)), (round(du), round(dv)), c.stalk_rgb, c.stalk_width - 1,
                         cv2.LINE_AA)
                if labels_out is not None:
                    cv2.line(labels_out, (round(bu), round(bv)), (round(du), round(dv)), idx, c.stalk_width - 1)
        au, av = bu + ux * c.stalk_length, bv + uy * c.stalk_length
        c.stalk_b, c.stalk_a = (bu, bv), (au, av)
        cv2.line(img, (round(bu), round(bv)), (round(au), round(av)), c.stalk_rgb, c.stalk_width, cv2.LINE_AA)
        if labels_out is not None:
            cv2.line(labels_out, (round(bu), round(bv)), (round(au), round(av)), idx, c.stalk_width)
        # berries on a jittered hexagonal grid inside the envelope
        r = c.berry_radius
        c.berries = []
        step = 1.7 * r
        for i in np.arange(-a, a + 1e-6, step):
            for j in np.arange(-b, b + 1e-6, step * 0.9):
                jj = j + (step / 2 if round(i / step) % 2 else 0.0)
                if (i / a) ** 2 + (jj / b) ** 2 > 1.0:
                    continue
                pu = c.centre[0] + i * ux - jj * uy + rng.uniform(-1, 1)
                pv = c.centre[1] + i * uy + jj * ux + rng.uniform(-1, 1)
                c.berries.append((pu, pv))
        for pu, pv in c.berries:
            _draw_berry(img, pu, pv, r, rng)
            if labels_out is not None:
                cv2.ellipse(labels_out, (round(pu), round(pv)), (round(r), round(1.15 * r)), 0, 0, 360, idx, -1)
    return img

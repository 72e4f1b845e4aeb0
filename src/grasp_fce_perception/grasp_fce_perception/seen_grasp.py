"""The grasp planner fed with what perception sees: stereo stalk, berry ellipses of the own and nearby regions.

Why: the pipeline knows the stalk as A, B (and E) from stereo and each region's
berries as fitted ellipses in the left image; the planner (grasp_planner) wants
3-D polylines and berry bounding spheres in the world frame. This module makes
that conversion and finds the neighbours worth testing, so the pipeline's change
is one call (docs/perception.md, "Grasp-pose planner").

A berry ellipse becomes a sphere: its centre pixel's ray meets the stereo height
of the berry's top (the height map, the median over a 5 x 5 px window), the
radius is the major semi-axis measured at that height, and the centre lies one
radius below the top. Without a height (no height map, or unmatched there) the
berry is taken to rest on the belt (top = 2 r). Neighbours are the regions whose
bounding box comes within reach of the stalk's (the jaw's half-diagonal plus half
the largest berry and a margin); each region's berries are detected once per
frame and shared between its own plan and its neighbours'. A neighbour without a
visible stalk gets no berry detection (it is never published, and detecting its
berries would cost a berry stage of its own): its outline stands for it, each
contour point a zero-radius sphere at the highest stereo height next to it (the
top of its edge berries), which is what the finger sweep meets first. With
grasp_planner.obstacle_model = height_map (the default) the stereo height map under
the jaw's reach is added as points on a grid (each at its stereo height),
outside the own region: the berries of a stalk-less cluster under the stalk, which
its outline leaves out, and berries the segmentation dropped as specks
(docs/perception.md, "Seventh round"). Points within surface_stalk_band_mm of the
planned stalk's own pixels are the stalk itself and are left out.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from grasp_fce_perception.grasp_planner import GraspPlan, GraspPlannerConfig, distinct_alternatives, plan_grasp

__all__ = ["RegionBerries", "berry_spheres", "plan_seen_grasp", "seen_stalk_line", "stalk_centreline_px"]


def _rays_to_heights(stereo: Any, uv: np.ndarray, z_world: np.ndarray) -> np.ndarray:
    """World points where the left-image rays through `uv` reach the heights `z_world` (m)."""
    rays = stereo.left.rays(uv) @ stereo.world_from_left_optical[:3, :3].T
    origin = stereo.world_from_left_optical[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (np.asarray(z_world, dtype=float) - origin[2]) / rays[:, 2]
    return origin + rays * t[:, None]


def _row_nanmedian(rows: np.ndarray) -> np.ndarray:
    """np.nanmedian(rows, axis=1) of rows with at least one finite value, by one sort (NaNs sort
    last): the same values (the mean of the two middle ones in the array's dtype), without
    nanmedian's per-call masked-array path (it was a tenth of the planner's time)."""
    s = np.sort(rows, axis=1)
    n = np.isfinite(s).sum(axis=1)
    i = np.arange(len(s))
    hi = s[i, n // 2]
    lo = s[i, np.maximum(n - 1, 0) // 2]
    return np.where(n % 2 == 1, hi, (lo + hi) / np.asarray(2, s.dtype))


def berry_spheres(berries: Sequence[Any] | None, stereo: Any, heights_mm: np.ndarray | None,
                  window_px: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """World bounding spheres (centres (n, 3) m, radii (n,) m) of berry ellipse fits (centre px, axes px)."""
    if not berries:
        return np.zeros((0, 3)), np.zeros(0)
    uv = np.array([b.centre for b in berries], dtype=float).reshape(-1, 2)
    r_px = np.array([max(b.axes) / 2.0 for b in berries], dtype=float)
    edge = uv + np.column_stack([r_px, np.zeros_like(r_px)])
    # radius on the belt plane first: the fallback height (a berry on the belt has its top at 2 r)
    r_belt = np.linalg.norm(_rays_to_heights(stereo, edge, np.zeros(len(uv)))
                            - _rays_to_heights(stereo, uv, np.zeros(len(uv))), axis=1)
    top = 2.0 * r_belt
    known = np.zeros(len(uv), dtype=bool)
    if heights_mm is not None:
        h, w = heights_mm.shape
        k = np.arange(-window_px, window_px + 1)
        iu = np.clip(np.rint(uv[:, 0]).astype(int)[:, None, None] + k[None, None, :], 0, w - 1)
        iv = np.clip(np.rint(uv[:, 1]).astype(int)[:, None, None] + k[None, :, None], 0, h - 1)
        patch = heights_mm[iv, iu].reshape(len(uv), -1)
        known = np.isfinite(patch).any(axis=1)
        if known.any():
            med = _row_nanmedian(patch[known])
            top[known] = np.maximum(med, 0.0) / 1000.0
    unknown = ~known
    c_top = _rays_to_heights(stereo, uv, top)
    radii = np.linalg.norm(_rays_to_heights(stereo, edge, top) - c_top, axis=1)
    if unknown.any():   # on the belt: the radius measured at 2 r_belt, then the top at 2 r once more
        top = np.where(unknown, 2.0 * radii, top)
        c_top = _rays_to_heights(stereo, uv, top)
        radii = np.linalg.norm(_rays_to_heights(stereo, edge, top) - c_top, axis=1)
    centres = c_top - np.column_stack([np.zeros((len(uv), 2)), radii])
    return centres, radii


class RegionBerries:
    """Each region's berry ellipses, detected once per frame, and their world spheres on demand.

    detect(region) returns the region's berry fits, or None for a region whose berries are not
    detected (no visible stalk): its outline (contour points at heights_edge_mm) is used instead."""

    def __init__(self, detect: Callable[[Any], list | None], stereo: Any, heights_mm: np.ndarray | None,
                 heights_edge_mm: np.ndarray | None = None, outline_points: int = 160,
                 foreground: np.ndarray | None = None) -> None:
        self._detect = detect
        self._stereo = stereo
        self._heights = heights_mm
        self._edge = heights_edge_mm
        self._outline_points = outline_points
        self._foreground = foreground
        self._fits: dict[int, list | None] = {}
        self._spheres: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def fits(self, region: Any) -> list | None:
        if region.label not in self._fits:
            self._fits[region.label] = self._detect(region)
        return self._fits[region.label]

    def spheres(self, region: Any) -> tuple[np.ndarray, np.ndarray]:
        if region.label not in self._spheres:
            fits = self.fits(region)
            self._spheres[region.label] = (berry_spheres(fits, self._stereo, self._heights) if fits is not None
                                           else self._outline(region))
        return self._spheres[region.label]

    def surface(self, box: tuple[int, int, int, int], spacing_px: int, min_height_mm: float,
                region: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(world points (n, 3) m, their left pixels (n, 2), whether each lies in `region` (n,)) on a grid of
        `spacing_px` over the box (x0, y0, x1, y1), each at its stereo height (not the edge map's: that spreads
        a stalk's height 5 px to its sides), where that height is at least min_height_mm and the pixel is
        foreground (when a foreground mask was given: SGBM's blocks carry an object's height a few px onto
        the belt beside it)."""
        empty = (np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0, dtype=bool))
        if self._heights is None:
            return empty
        h, w = self._heights.shape
        x0, y0 = max(int(box[0]), 0), max(int(box[1]), 0)
        x1, y1 = min(int(box[2]), w), min(int(box[3]), h)
        if x1 <= x0 or y1 <= y0:
            return empty
        ys = np.arange(y0, y1, spacing_px)
        xs = np.arange(x0, x1, spacing_px)
        hz = self._heights[np.ix_(ys, xs)]
        keep = np.isfinite(hz) & (hz >= min_height_mm)
        if self._foreground is not None:
            keep &= self._foreground[np.ix_(ys, xs)]
        m = np.asarray(region.mask, dtype=bool)
        ly, lx = ys - region.y, xs - region.x
        in_y = (ly >= 0) & (ly < m.shape[0])
        in_x = (lx >= 0) & (lx < m.shape[1])
        inside = np.zeros_like(keep)
        inside[np.ix_(in_y, in_x)] = m[np.ix_(ly[in_y], lx[in_x])]
        iv, iu = np.nonzero(keep)
        if len(iv) == 0:
            return empty
        px = np.column_stack([xs[iu], ys[iv]]).astype(float)
        return _rays_to_heights(self._stereo, px, hz[iv, iu] / 1000.0), px, inside[iv, iu]

    def _outline(self, region: Any) -> tuple[np.ndarray, np.ndarray]:
        """Contour points as zero-radius spheres at the stereo height beside them (belt level if unknown)."""
        c = np.asarray(region.contour, dtype=float).reshape(-1, 2)
        if len(c) == 0:
            return np.zeros((0, 3)), np.zeros(0)
        c = c[np.linspace(0, len(c) - 1, min(len(c), self._outline_points)).astype(int)]
        z = np.zeros(len(c))
        if self._edge is not None:
            h, w = self._edge.shape
            hz = self._edge[np.clip(c[:, 1].astype(int), 0, h - 1), np.clip(c[:, 0].astype(int), 0, w - 1)]
            z = np.where(np.isfinite(hz), np.maximum(hz, 0.0) / 1000.0, 0.0)
        return _rays_to_heights(self._stereo, c, z), np.zeros(len(c))


def seen_stalk_line(a: np.ndarray, b: np.ndarray, e: np.ndarray | None, has_node: bool) -> np.ndarray:
    """The seen stalk as a polyline: A, B, then E for a stalk with a node (E = B means no E)."""
    pts = [np.asarray(a, dtype=float), np.asarray(b, dtype=float)]
    if has_node and e is not None and float(np.linalg.norm(np.asarray(e, dtype=float) - pts[1])) > 1e-6:
        pts.append(np.asarray(e, dtype=float))
    return np.vstack(pts)


def stalk_centreline_px(pixels: np.ndarray, p_a: np.ndarray, p_b: np.ndarray, step_px: float) -> np.ndarray:
    """(K, 2) image points from A to B along the detected stalk: A, the mean pixel of each `step_px`
    slice across the chord B-A, B.

    Why: the planner takes the jaw's yaw from the local heading of the stalk line it is given. The
    straight line A-B misses a stalk's bend: on a stalk bending near its free end (mixed seed 1) the
    one yaw that cleared its own berries at A lay 11 deg off A-B, between two of the planner's yaw
    offsets (docs/perception.md, "Fourteenth round"). The slices are taken along the chord, so a
    stalk that bends back on itself (more than 90 deg) is not followed; A-B is returned then, and
    when there are no pixels."""
    a, b = np.asarray(p_a, dtype=float), np.asarray(p_b, dtype=float)
    chord = a - b
    length = float(np.linalg.norm(chord))
    px = np.asarray(pixels, dtype=float).reshape(-1, 2)
    if length < 2.0 * step_px or len(px) < 3 or step_px <= 0:
        return np.vstack([a, b])
    t = (px - b) @ chord / length ** 2
    keep = (t > 0.0) & (t < 1.0)
    k = max(round(length / step_px), 2)
    idx = np.minimum((t[keep] * k).astype(int), k - 1)
    counts = np.bincount(idx, minlength=k)
    if (counts == 0).any():
        return np.vstack([a, b])
    sums = np.column_stack([np.bincount(idx, px[keep, 0], k), np.bincount(idx, px[keep, 1], k)])
    mids = (sums / counts[:, None])[::-1]                    # from the slice at A to the one at B
    return np.vstack([a, mids, b])


def _stalk_band(stalk_px: np.ndarray, lo: np.ndarray, hi: np.ndarray, band_px: float) -> np.ndarray:
    """Boolean mask over the box [lo, hi) (px): within band_px of any of the stalk's pixels (one dilation
    instead of a distance from every surface point to every stalk pixel)."""
    mask = np.zeros((int(hi[1] - lo[1]), int(hi[0] - lo[0])), np.uint8)
    sp = np.rint(stalk_px).astype(int) - lo
    inside = (sp[:, 0] >= 0) & (sp[:, 0] < mask.shape[1]) & (sp[:, 1] >= 0) & (sp[:, 1] < mask.shape[0])
    mask[sp[inside, 1], sp[inside, 0]] = 1
    r = math.floor(band_px)
    if r > 0:
        mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return mask.astype(bool)


def _densified(px: np.ndarray, step_px: float = 1.0) -> np.ndarray:
    """Points every step_px along the polyline through `px` (the stalk band's pixels when only A, B are known)."""
    if len(px) < 2:
        return px
    out = [px[:1]]
    for p0, p1 in itertools.pairwise(px):
        n = max(1, int(np.ceil(np.linalg.norm(p1 - p0) / step_px)))
        out.append(p0 + np.linspace(0.0, 1.0, n + 1)[1:, None] * (p1 - p0))
    return np.vstack(out)


def _near(region: Any, regions: Sequence[Any], stalk_px: np.ndarray, reach_px: float) -> list:
    """Regions other than `region` whose bounding box comes within reach_px of the stalk's."""
    lo = stalk_px.min(axis=0) - reach_px
    hi = stalk_px.max(axis=0) + reach_px
    return [r for r in regions if r.label != region.label
            and r.x <= hi[0] and r.x + r.w >= lo[0] and r.y <= hi[1] and r.y + r.h >= lo[1]]


def plan_seen_grasp(cfg: GraspPlannerConfig, gripper: Any, line: np.ndarray, stalk_px: np.ndarray, region: Any,
                    regions: Sequence[Any], berries: RegionBerries, px_per_mm: float,
                    midpoint: np.ndarray, midpoint_yaw: float,
                    stalk_pixels: np.ndarray | None = None) -> tuple[np.ndarray, float, GraspPlan | None]:
    """(grasp point, yaw, plan) for one seen cluster; the article's midpoint when cfg.method is midpoint, or
    when no pose is acceptable and cfg.fallback is midpoint (plan None only for method midpoint).
    plan.alternatives are the retry poses, distinct from the pose returned (also when it is the midpoint).
    stalk_pixels: the stalk's own left pixels (n, 2), whose surface_stalk_band_mm band is kept out of the
    height-map obstacle points (default: the polyline through stalk_px, one point per pixel)."""
    if cfg.method == "midpoint":
        return midpoint, midpoint_yaw, None
    reach_mm = math.hypot(float(gripper.finger_length_mm) / 2.0,
                          float(gripper.opening_width_mm) / 2.0 + float(gripper.finger_width_mm)) + 20.0
    own_c, own_r = berries.spheres(region)
    near = _near(region, regions, np.asarray(stalk_px, dtype=float).reshape(-1, 2), reach_mm * px_per_mm)
    spheres = [berries.spheres(r) for r in near]
    if cfg.obstacle_model == "height_map":
        spacing_px = max(1, round(cfg.surface_spacing_mm * px_per_mm))
        band_px = cfg.surface_stalk_band_mm * px_per_mm
        box_px = np.asarray(stalk_px, dtype=float).reshape(-1, 2)
        own_px = _densified(box_px) if stalk_pixels is None else np.asarray(stalk_pixels, dtype=float).reshape(-1, 2)
        reach_px = 1.25 * reach_mm * px_per_mm      # px_per_mm is the belt's: nearer the camera a mm is more px
        lo = np.floor(box_px.min(axis=0) - reach_px).astype(int)
        hi = np.ceil(box_px.max(axis=0) + reach_px).astype(int) + 1
        box = (lo[0], lo[1], hi[0], hi[1])
        band = _stalk_band(own_px, lo, hi, band_px)
        pts, px, in_own = berries.surface(box, spacing_px, cfg.surface_min_height_mm, region)
        if len(pts):
            off = ~band[px[:, 1].astype(int) - lo[1], px[:, 0].astype(int) - lo[0]]
            others = pts[off & ~in_own]
            if len(others):
                spheres.append((others, np.zeros(len(others))))
            mine = pts[off & in_own] if cfg.surface_own_region else pts[:0]
            if len(mine):
                own_c, own_r = np.vstack([own_c, mine]), np.concatenate([own_r, np.zeros(len(mine))])
    nb_c = np.vstack([c for c, _ in spheres]) if spheres else np.zeros((0, 3))
    nb_r = np.concatenate([r for _, r in spheres]) if spheres else np.zeros(0)
    plan = plan_grasp(line, gripper, own_centres=own_c, own_radii=own_r, neighbour_centres=nb_c,
                      neighbour_radii=nb_r, belt_z=0.0, config=cfg)
    if not plan.acceptable and cfg.fallback == "midpoint":
        alts = distinct_alternatives(plan.ranked, [(midpoint, midpoint_yaw)], cfg)
        return midpoint, midpoint_yaw, replace(plan, alternatives=alts)
    return plan.point, plan.yaw, plan

"""Stalk of one cluster region: end points p_a, p_b, node flag, fitted segment (section 2.3.2).

The article finds p_a as a trough of the contour's direction-change curve and
p_b1, p_b2 as the neighbouring peaks. Equivalent here, and cheaper to make
robust: the stalk is the part of the region that a morphological opening with
a disc wider than any stalk removes (a thin appendage touching the body). Its
far end is p_a, its contact with the body is p_b (midpoint of the two contour
points p_b1, p_b2 where the stalk borders meet the body), and a line fitted to
its pixels is the stalk segment. A node (branch, "herringbone" skeleton) shows
as a second thin arm leaving the main stalk; the branch point is B then, and the
branch arms give D and C for the point E of Eq 28 (computed in factors.py).
"""

from __future__ import annotations

import hashlib
import itertools
import threading
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class StalkConfig:
    max_width_px: float = 14.0        # opening disc diameter: wider parts are cluster body
    min_length_px: float = 12.0       # shorter thin parts are berry bumps, not stalks
    min_elongation: float = 2.5       # length / mean width of a stalk candidate
    branch_min_offset_px: float = 6.0  # a side arm must leave the stalk line by this to be a node
    branch_min_pixels: int = 25
    min_darkening: float = 0.0        # a stalk is darker than the berries by this (Lab L, 0-255); 0 = off
    min_chroma: float = 0.0           # ... or its (r, g) chromaticity differs from theirs by this; 0 = off
    short_reach_px: float = 0.0       # a candidate reaching less than this from the body must differ in colour
    short_min_chroma: float = 0.0     # ... by this (darkness alone does not pass it); 0 = off
    max_foot_dive_mm: float = 0.0     # a candidate this far below the body at its foot dives under it; 0 = off
    node_arms_reach_body: bool = False  # a node's arms both enter the body; an arm ending free is a crossing stalk

    @property
    def uses_colour(self) -> bool:
        """A colour rule is on (min_chroma or short_min_chroma): the stalk test needs the (r, g) chromaticity."""
        return self.min_chroma > 0 or self.short_min_chroma > 0

    def validate(self) -> None:
        if self.max_width_px < 3:
            raise ValueError(f"stalk max_width_px must be >= 3, got {self.max_width_px}")
        if self.min_length_px < 2:
            raise ValueError(f"stalk min_length_px must be >= 2, got {self.min_length_px}")
        if not np.isfinite(self.min_darkening) or self.min_darkening < 0:
            raise ValueError(f"stalk min_darkening must be >= 0, got {self.min_darkening}")
        if not np.isfinite(self.min_chroma) or self.min_chroma < 0:
            raise ValueError(f"stalk min_chroma must be >= 0, got {self.min_chroma}")
        if not np.isfinite(self.short_reach_px) or self.short_reach_px < 0:
            raise ValueError(f"stalk short_reach_px must be >= 0, got {self.short_reach_px}")
        if not np.isfinite(self.short_min_chroma) or self.short_min_chroma < 0:
            raise ValueError(f"stalk short_min_chroma must be >= 0, got {self.short_min_chroma}")
        if not np.isfinite(self.max_foot_dive_mm) or self.max_foot_dive_mm < 0:
            raise ValueError(f"stalk max_foot_dive_mm must be >= 0, got {self.max_foot_dive_mm}")
        if not isinstance(self.node_arms_reach_body, bool):
            raise ValueError(f"stalk node_arms_reach_body must be true or false, got {self.node_arms_reach_body!r}")
        if self.min_elongation < 1:
            raise ValueError(f"stalk min_elongation must be >= 1, got {self.min_elongation}")


@dataclass
class StalkObservation:
    """Stalk geometry in full-image pixels (u, v)."""

    p_a: np.ndarray            # free end of the stalk
    p_b: np.ndarray            # where the stalk meets the cluster body (node point if has_node)
    p_b1: np.ndarray           # the two contour points either side of the stalk foot
    p_b2: np.ndarray
    direction: np.ndarray      # unit vector B -> A in the image
    width_px: float
    has_node: bool
    branch_ends: list[np.ndarray]   # D, C: ends of the node's side arms (empty without node)
    pixels: np.ndarray         # (N, 2) int (u, v) of the stalk region (Eq 27)
    body_mask: np.ndarray      # bool crop: the region without its stalk (Eq 23 areas)

    @property
    def length_px(self) -> float:
        return float(np.linalg.norm(self.p_a - self.p_b))


_THIN_PARTS_CACHE_SIZE = 32     # masks: a frame asks for 7-15 distinct ones (16 held every repeat of seed 13's piles)
_THIN_PARTS_CACHE: OrderedDict = OrderedDict()
_THIN_PARTS_LOCK = threading.Lock()


def _disc(d: float) -> np.ndarray:
    k = max(round(d) | 1, 3)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


def body_of(mask: np.ndarray, cfg: StalkConfig) -> np.ndarray:
    """The region without thin parts: opening with a disc of `max_width_px`, largest part kept."""
    m8 = mask.astype(np.uint8)
    opened = cv2.morphologyEx(m8, cv2.MORPH_OPEN, _disc(cfg.max_width_px))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(opened, connectivity=8)
    if n <= 1:
        return opened.astype(bool)
    keep = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    big = stats[keep, cv2.CC_STAT_AREA]
    out = np.zeros(mask.shape, bool)
    for i in range(1, n):          # keep body parts that are a sizeable fraction of the largest
        if stats[i, cv2.CC_STAT_AREA] >= 0.2 * big:
            out |= lab == i
    return out


def geodesic_steps(region: np.ndarray, seed_vu: tuple[int, int]) -> np.ndarray:
    """Steps (8-connected) from `seed_vu` to every pixel of `region` inside it; -1 where unreachable.

    A breadth-first search on the graph of the region's pixels (scipy's csgraph): the same step
    counts as growing the seed by 3 x 3 dilations inside the region, without a full-box dilation
    per step (a stalk of 100 px took 100 of them)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import shortest_path

    reg = region.astype(np.uint8)
    reg[seed_vu] = 1                    # the seed counts as reached even off the region
    x0, y0, w, h = cv2.boundingRect(reg)        # the search runs inside the pixels' box
    vs, us = np.nonzero(reg[y0:y0 + h, x0:x0 + w])
    index = np.full((h, w), -1, np.int64)
    index[vs, us] = np.arange(len(vs))
    rows, cols = [], []
    for dv, du in ((0, 1), (1, -1), (1, 0), (1, 1)):      # each neighbour pair once (undirected)
        v2, u2 = vs + dv, us + du
        ok = (v2 < h) & (u2 >= 0) & (u2 < w)
        j = index[v2[ok], u2[ok]]
        hit = j >= 0
        rows.append(np.flatnonzero(ok)[hit])
        cols.append(j[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r)), (r, c)), shape=(len(vs), len(vs))).tocsr()
    steps = shortest_path(graph, directed=False, unweighted=True, indices=int(index[seed_vu[0] - y0, seed_vu[1] - x0]))
    dist = np.full(region.shape, -1, np.int32)
    reached = np.isfinite(steps)
    dist[vs[reached] + y0, us[reached] + x0] = steps[reached].astype(np.int32)
    return dist


def _arm_end(pts: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Mean of an arm's pixels nearest the body (where it enters the cluster)."""
    k = max(len(pts) // 8, 1)
    return pts[np.argsort(db)[:k]].mean(axis=0)


#: an arm whose distance to the body falls by more than this per pixel along it heads for the body (_free_arms)
_ARM_HEADING = 0.4


def _heading(db: np.ndarray, g: np.ndarray) -> float:
    """How an arm's distance to the body changes per pixel along it, from its start (the split) to its far end:
    about -1 heading straight for the body, 0 running across, > 0 leading away (the 15 % of its pixels nearest
    and farthest along it)."""
    lo, hi = g <= np.percentile(g, 15), g >= np.percentile(g, 85)
    return float((db[hi].mean() - db[lo].mean()) / max(float(g[hi].mean() - g[lo].mean()), 1.0))


def _free_arms(pts: np.ndarray, db: np.ndarray, g: np.ndarray, split_geo: float, step: float,
               shape: tuple[int, int], reach_px: float, cut: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """The pixels of the arms beyond a band split that never come within `reach_px` of the body, and
    how many arms do. An arm reaching `cut` (bool, like `shape`: pixels next to another region) is cut
    there by a neighbour's region, which may hold the berry it enters: it is not free.

    A node's two arms both enter the cluster (B->C, B->D end in its shoulder berries). Where another
    cluster's stalk crosses this one, the band split is the crossing, and an arm of it ends free, away
    from the body (first frames of seeds 3, 7 and 13: the arms of true nodes come within 2 px of the
    body, the free arm of a crossing stays 19-115 px off; docs/perception.md, "Thirtieth round").
    Two arms leaving the split at a narrow angle are still one piece in its first bands, so the arms
    are read at the split and at quarter bands (`step`, a stalk width) up to two bands past it.
    An arm heading for the body (its distance to it falling by more than `_ARM_HEADING` per pixel along
    it) is a node's arm that the segmentation cut short, not free: on green and blue belts the arms of
    true nodes ended 13-65 px short of the body with such a heading (-0.58 to -0.71), the free arms of
    crossings ran across or away (-0.23 to +1.14).
    `pts`, `db`, `g`: the stalk's pixels, their distance to the body and geodesic distance from the tip."""
    free = np.zeros(len(pts), bool)
    n_reach = 0
    for past in np.arange(0.0, 2.0 * step + 1e-9, max(step / 4.0, 1.0)):
        idx = np.flatnonzero((g > split_geo + past) & ~free)
        if not len(idx):
            break
        img = np.zeros(shape, np.uint8)
        u, v = pts[idx, 0].astype(int), pts[idx, 1].astype(int)
        img[v, u] = 1
        n, alab = cv2.connectedComponents(img, connectivity=8)
        arm_of = alab[v, u]
        reach = 0
        for j in range(1, n):
            sel = arm_of == j
            if float(db[idx[sel]].min()) > reach_px and (cut is None or not cut[v[sel], u[sel]].any()) \
                    and _heading(db[idx[sel]], g[idx[sel]]) >= -_ARM_HEADING:
                free[idx[sel]] = True
            else:
                reach += 1
        n_reach = max(n_reach, reach)
    return free, n_reach


def _thin_parts(m: np.ndarray, cfg: StalkConfig) -> tuple[np.ndarray, np.ndarray, list] | None:
    """Body, distance-to-body map and the thin parts touching the body long and slender enough for a stalk.

    The geometry half of `_appendages` (no colour). The stages ask it several times for the same
    region mask (stalk feet for the depth split, candidates for the stalk split, the stalk itself),
    so the answer is memoised on the mask's bytes (`_THIN_PARTS_CACHE`): the same mask gives the
    same arrays, which are made read-only so that no caller can change another's."""
    key = (m.shape, cfg.max_width_px, cfg.min_length_px, cfg.min_elongation,
           hashlib.blake2b(np.packbits(m).tobytes(), digest_size=16).digest())
    with _THIN_PARTS_LOCK:
        if key in _THIN_PARTS_CACHE:
            _THIN_PARTS_CACHE.move_to_end(key)
            return _THIN_PARTS_CACHE[key]
    found = _thin_parts_uncached(m, cfg)
    if found is not None:
        for a in (found[0], found[1], *(x for c in found[2] for x in c[1:])):
            a.flags.writeable = False
    with _THIN_PARTS_LOCK:
        _THIN_PARTS_CACHE[key] = found
        while len(_THIN_PARTS_CACHE) > _THIN_PARTS_CACHE_SIZE:
            _THIN_PARTS_CACHE.popitem(last=False)
    return found


def _thin_parts_uncached(m: np.ndarray, cfg: StalkConfig) -> tuple[np.ndarray, np.ndarray, list] | None:
    body = body_of(m, cfg)
    if not body.any():
        return None
    body_grown = cv2.dilate(body.astype(np.uint8), _disc(3)).astype(bool)
    thin = m & ~body_grown
    n, lab, stats, _ = cv2.connectedComponentsWithStats(thin.astype(np.uint8), connectivity=8)
    dist_body = cv2.distanceTransform((~body).astype(np.uint8), cv2.DIST_L2, 5)
    cands = []
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] < 6:
            continue
        x, y, w, h = (int(v) for v in stats[i, :4])
        own = lab[y:y + h, x:x + w] == i          # the component inside its own box
        vs, us = np.nonzero(own)
        vs, us = vs + y, us + x
        db = dist_body[vs, us]
        if db.min() > 4.0:
            continue
        reach = float(db.max())
        width = float(len(vs) / max(reach, 1.0))
        if reach < cfg.min_length_px or reach / max(width, 1.0) < cfg.min_elongation / 2.0:
            continue
        comp = np.zeros(m.shape, bool)
        comp[y:y + h, x:x + w] = own
        cands.append((reach, comp, np.column_stack([us, vs]).astype(np.float64), db))
    return body, dist_body, cands


def _appendages(m: np.ndarray, cfg: StalkConfig,
                light: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, list] | None:
    """Body, distance-to-body map and the thin parts touching the body that qualify as stalks.

    Each candidate: (reach px, component mask, pixels (N, 2) u v, distance to the body per pixel).
    With `light` (Lab L of the same padded crop) and `cfg.min_darkening` > 0, a candidate must
    be darker than the body's median by that much: peduncles (green to brown) are darker than
    the berries, while a thin sliver of berries cut off by a neighbour or the image border is
    not (measured on rendered scenes: stalks 27-140 L units darker, slivers of berries -1..+13).
    With the (r, g) chromaticity in `light` too, a candidate reaching less than `cfg.short_reach_px`
    passes only by colour (`cfg.short_min_chroma`): a short dark gap or shadow between berries is as
    dark as a stalk but of the berries' colour (docs/perception.md, "Nineteenth round").
    """
    found = _thin_parts(m, cfg)
    if found is None:
        return None
    body, dist_body, cands = found
    if light is not None and cfg.min_darkening > 0 and cands:
        chroma = None
        if light.ndim == 3:            # L plus (r, g) chromaticity: a stalk is darker OR of another colour
            light, chroma = light[:, :, 0], light[:, :, 1:3]
        body_l = float(np.median(light[body]))
        c0 = None
        if chroma is not None and cfg.uses_colour:
            bright = body & (light > body_l)
            c0 = np.median(chroma[bright], axis=0) if bright.sum() >= 20 else None

        def stalk_like(c: tuple) -> bool:
            v, u = c[2][:, 1].astype(int), c[2][:, 0].astype(int)

            def colour_gap() -> float:        # median (r, g) distance of the candidate from the bright berries
                return float(np.median(np.linalg.norm(chroma[v, u] - c0, axis=1)))

            if c0 is not None and cfg.short_min_chroma > 0 and c[0] < cfg.short_reach_px:
                return colour_gap() > cfg.short_min_chroma
            if float(np.median(light[v, u])) <= body_l - cfg.min_darkening:
                return True
            # in a shadowed cluster the berries are dark too; a peduncle still differs in colour
            return c0 is not None and cfg.min_chroma > 0 and colour_gap() > cfg.min_chroma

        cands = [c for c in cands if stalk_like(c)]
    return body, dist_body, cands


def _pad_light(light: np.ndarray | None, pad: int) -> np.ndarray | None:
    if light is None:
        return None
    light = np.asarray(light, np.float32)
    width = ((pad, pad), (pad, pad)) + (((0, 0),) if light.ndim == 3 else ())
    return np.pad(light, width, mode="edge")


def _foot(pts: np.ndarray, db: np.ndarray) -> np.ndarray:
    """Where a thin part meets the body: the mean of its pixels nearest the body (`db`, their distance to it)."""
    return pts[db <= np.percentile(db, 5) + 1.0].mean(axis=0)


def foot_dive_mm(pts: np.ndarray, db: np.ndarray, body: np.ndarray, heights: np.ndarray, width_px: float) -> float:
    """How far a stalk candidate's foot lies below the body's surface beside it (mm; -inf when unknown).

    The body's surface: the 75th percentile of the heights of the body pixels within 2 stalk widths
    (`width_px`, the opening disc) of the foot; the foot: the median height of the candidate's
    pixels within one width of it. A cluster's own stalk leaves its rachis, a berry below the
    berries round it (median 20 mm, 90 % under 30 mm on the first frames of seeds 3, 7 and 13);
    a stalk that goes on under the cluster, the stalk of a cluster beneath it, is lower (median 43 mm).
    `pts` (N, 2) u v and `db` (their distance to the body) as _thin_parts gives them; `body`, `heights`
    the same (padded) crop."""
    foot = _foot(pts, db)
    near = np.linalg.norm(pts - foot, axis=1) < width_px
    hs = heights[pts[near, 1].astype(int), pts[near, 0].astype(int)]
    r = int(np.ceil(2 * width_px))
    fu, fv = round(float(foot[0])), round(float(foot[1]))
    v0, u0 = max(fv - r, 0), max(fu - r, 0)
    bv, bu = np.nonzero(body[v0:fv + r + 1, u0:fu + r + 1])
    bv, bu = bv + v0, bu + u0
    ring = (bu - foot[0]) ** 2 + (bv - foot[1]) ** 2 < (2 * width_px) ** 2
    hb = heights[bv[ring], bu[ring]]
    hs, hb = hs[np.isfinite(hs)], hb[np.isfinite(hb)]
    if len(hs) < 3 or len(hb) < 5:
        return float("-inf")
    return float(np.percentile(hb, 75) - np.median(hs))


def stalk_feet(mask: np.ndarray, cfg: StalkConfig | None = None,
               light: np.ndarray | None = None) -> list[np.ndarray]:
    """(u, v) crop pixels where each stalk candidate of a region meets its body: one per visible stalk.

    `light`: Lab L of the crop, for the darkness test (`cfg.min_darkening`). The candidates' own
    feet (stalk_candidates), so that the depth split and the stalk split place a foot alike."""
    return [c.foot for c in stalk_candidates(mask, cfg, light)]


@dataclass
class StalkCandidate:
    """A thin appendage of a region that qualifies as a stalk (crop pixels, (u, v))."""

    pixels: np.ndarray         # (N, 2) int u, v
    foot: np.ndarray           # where it meets the body
    inward: np.ndarray         # unit vector from the free end to the foot (into the cluster)
    reach_px: float            # how far it reaches from the body
    tip: np.ndarray            # its far end (mean of its pixels farthest from the body)


def stalk_candidates(mask: np.ndarray, cfg: StalkConfig | None = None,
                     light: np.ndarray | None = None) -> list[StalkCandidate]:
    """Every stalk candidate of a region (bool crop): its pixels, foot and direction into the body."""
    cfg = cfg or StalkConfig()
    pad = int(cfg.max_width_px) + 2
    found = _appendages(np.pad(mask.astype(bool), pad), cfg, _pad_light(light, pad))
    if found is None:
        return []
    out = []
    for reach, _, pts, db in found[2]:
        foot = _foot(pts, db)
        tip = pts[db >= np.percentile(db, 95) - 1.0].mean(axis=0)
        d = foot - tip
        n = float(np.linalg.norm(d))
        inward = d / n if n > 1e-6 else np.zeros(2)
        px = (pts - pad).astype(np.int32)
        ok = (px[:, 0] >= 0) & (px[:, 1] >= 0) & (px[:, 0] < mask.shape[1]) & (px[:, 1] < mask.shape[0])
        out.append(StalkCandidate(pixels=px[ok], foot=foot - pad, inward=inward, reach_px=float(reach),
                                  tip=tip - pad))
    return out


def _tip_is_free(cand: tuple, blocked: np.ndarray | None, pad: int) -> bool:
    """The candidate's far end does not touch `blocked` (other regions near the crop, bool crop)."""
    if blocked is None:
        return True
    _, _, pts, db = cand
    u, v = (int(c) - pad for c in pts[int(np.argmax(db))])
    h, w = blocked.shape
    return not (0 <= v < h and 0 <= u < w and blocked[v, u])


def detect_stalk(mask: np.ndarray, offset: tuple[int, int] = (0, 0),
                 cfg: StalkConfig | None = None, light: np.ndarray | None = None,
                 blocked: np.ndarray | None = None, heights: np.ndarray | None = None,
                 neighbours: np.ndarray | None = None) -> StalkObservation | None:
    """Find the stalk of one cluster region (bool crop at `offset` = (x, y) in the image).

    Candidates are thin parts touching the body; the one reaching furthest from the
    body is the stalk. Walking from its free end towards the body in bands of equal
    distance to the body, a stalk without a node stays one piece; a stalk with a node
    splits into the two arms B->D, B->C: the band where it splits is the node B.
    Returns None when no thin appendage qualifies (stalk hidden or lying over the body).

    `blocked` (bool crop like `mask`): pixels next to another region. A stalk's far end
    is free; a candidate whose far end touches another region is a stalk cut where a
    neighbour's region begins (the stalk goes on there, so its A is not there) or a sliver
    between two regions, and the longest candidate with a free end is taken instead
    (measured: docs/perception.md, "Stalk ends that touch a neighbour").

    `heights` (float crop like `mask`, mm above the belt, NaN unmatched) with `cfg.max_foot_dive_mm`
    > 0: a candidate whose foot lies that much below the body's surface beside it is a stalk that
    dives under the region's cluster, the stalk of a cluster beneath, and is not taken
    (docs/perception.md, "Twenty-ninth round").

    With `cfg.node_arms_reach_body`, a split whose arm ends free, away from the body and not heading
    for it, is not a node but another cluster's stalk crossing this one (_free_arms); an arm reaching
    `neighbours` (bool crop like `mask`: pixels next to another region) is cut there, not free.
    """
    cfg = cfg or StalkConfig()
    pad = int(cfg.max_width_px) + 2
    m = np.pad(mask.astype(bool), pad)
    found = _appendages(m, cfg, _pad_light(light, pad))
    if found is None:
        return None
    body, _, cands = found
    touch_px = 4.0
    cands = [c for c in cands if _tip_is_free(c, blocked, pad)]
    if heights is not None and cfg.max_foot_dive_mm > 0 and cands:
        h = np.pad(np.asarray(heights, np.float32), pad, constant_values=np.nan)
        cands = [c for c in cands if foot_dive_mm(c[2], c[3], body, h, cfg.max_width_px) <= cfg.max_foot_dive_mm]
    best = max(cands, key=lambda c: c[0]) if cands else None
    if best is None:
        return None
    reach, comp, pts, db = best
    # width from the free half of the stalk (arms would inflate it)
    far = db >= 0.5 * reach
    width = float(far.sum() / max(reach - 0.5 * reach, 1.0))
    step = max(width, 2.0)
    # walk from the free end along the stalk (geodesic distance inside the thin part):
    # one piece up to the node, two arms after it
    tip = int(np.argmax(db))
    geo = geodesic_steps(comp, (int(pts[tip, 1]), int(pts[tip, 0])))
    g = geo[pts[:, 1].astype(int), pts[:, 0].astype(int)].astype(float)
    g_max = float(g.max())
    edges = np.arange(0.0, g_max + step, step)
    counts = []
    # band images in the stalk's own bounding box (not the whole padded region)
    pv0, pu0 = int(pts[:, 1].min()), int(pts[:, 0].min())
    box = (int(pts[:, 1].max()) - pv0 + 1, int(pts[:, 0].max()) - pu0 + 1)
    pv, pu = pts[:, 1].astype(int) - pv0, pts[:, 0].astype(int) - pu0
    for lo, hi in itertools.pairwise(edges):
        sel = (g >= lo) & (g < hi)
        if sel.sum() < 2:
            counts.append(0)
            continue
        img = np.zeros(box, np.uint8)
        img[pv[sel], pu[sel]] = 1
        _, _, st2, _ = cv2.connectedComponentsWithStats(img, connectivity=8)
        counts.append(int((st2[1:, cv2.CC_STAT_AREA] >= 2).sum()))
    counts = np.array(counts)
    has_node = False
    node_geo = g_max
    for k0 in range(1, len(counts)):
        if counts[k0] >= 2 and counts[:k0].max(initial=0) <= 1:
            run = 0
            while k0 + run < len(counts) and counts[k0 + run] >= 2:
                run += 1
            if run * step >= cfg.branch_min_offset_px and (g >= edges[k0]).sum() >= cfg.branch_min_pixels:
                has_node = True
                node_geo = float(edges[k0])
            break
    if has_node and cfg.node_arms_reach_body:
        # a split with an arm ending free is another cluster's stalk crossing this one: its free arms are
        # not this stalk's (a node only if two arms still enter the body). B goes on to the body along the
        # line of the pixels kept; the stalk's pixels stay those up to the crossing (past it they may be
        # the other stalk's, which the search for stalks over berries must still find)
        cut = None if neighbours is None else np.pad(np.asarray(neighbours, bool), pad)
        free, n_reach = _free_arms(pts, db, g, node_geo, step, comp.shape, max(touch_px, step), cut)
        if free.any():
            pts, db, g = pts[~free], db[~free], g[~free]
            tip = int(np.argmin(g))
            has_node = n_reach >= 2
    main = g <= node_geo
    main_pts = pts[main] if main.sum() >= 4 else pts
    line = cv2.fitLine((main_pts if has_node else pts).astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
    t = np.array([line[0], line[1]], float)
    p0 = np.array([line[2], line[3]], float)
    # orient t from the body to the free end
    if (pts[tip] - p0) @ t < 0:
        t = -t
    # A: the free end's cap (pixels within half a width, along the stalk, of the tip); for a
    # curved stalk this stays on the stalk where a point on the fitted line would not
    cap = g <= max(0.5 * width, 1.0)
    p_a = pts[cap].mean(axis=0) if cap.any() else pts[tip].astype(float)
    branch_ends: list[np.ndarray] = []
    nrm = np.array([-t[1], t[0]])
    if has_node:
        band = (g >= node_geo - 0.5 * step) & (g < node_geo + 0.5 * step)
        p_b_raw = pts[band].mean(axis=0) if band.any() else pts[np.argmin(np.abs(g - node_geo))]
        p_b = p0 + ((p_b_raw - p0) @ t) * t
        arm_sel = g > node_geo
        arms = pts[arm_sel]
        img = np.zeros(comp.shape, np.uint8)
        img[arms[:, 1].astype(int), arms[:, 0].astype(int)] = 1
        k, alab = cv2.connectedComponents(img, connectivity=8)
        sizes = [(alab == j).sum() for j in range(1, k)]
        for j in np.argsort(sizes)[::-1][:2] + 1:
            sel = alab[arms[:, 1].astype(int), arms[:, 0].astype(int)] == j
            branch_ends.append(_arm_end(arms[sel], db[arm_sel][sel]))
        foot = arms
        if len(branch_ends) < 2:
            has_node = False
        else:
            # the arms are straight: their lines meet at the node (the split seen in the
            # mask lies further out, where the gap between the arms opens)
            lines = []
            for j in np.argsort(sizes)[::-1][:2] + 1:
                sel = alab[arms[:, 1].astype(int), arms[:, 0].astype(int)] == j
                if sel.sum() >= 5:
                    ln = cv2.fitLine(arms[sel].astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
                    lines.append((np.array(ln[2:4], float), np.array(ln[0:2], float)))
            if len(lines) == 2:
                (q1, d1), (q2, d2) = lines
                M = np.column_stack([d1, -d2])
                if abs(np.linalg.det(M)) > 0.15:
                    a1, _ = np.linalg.solve(M, q2 - q1)
                    meet = q1 + a1 * d1
                    if np.linalg.norm(meet - p_b) < 3.0 * step:
                        p_b = meet
    if not has_node:
        contact = db <= max(touch_px, step)
        foot = pts[contact] if contact.any() else pts
        # B at the body outline: the stalk's end nearest the body (its foot's innermost pixels)
        p_b = p0 + float(np.percentile((pts - p0) @ t, 2.0)) * t
        branch_ends = []
    rf = (foot - p0) @ nrm
    p_b1 = foot[int(np.argmin(rf))]
    p_b2 = foot[int(np.argmax(rf))]
    off = np.asarray(offset, float) - pad
    comp_crop = comp[pad:-pad, pad:-pad]
    body_crop = mask.astype(bool) & ~comp_crop
    # stalk region for Eq 27: the main stalk's pixels, shrunk by one pixel off its outline
    core = cv2.erode(comp.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    core_main = np.zeros(comp.shape, bool)
    core_main[main_pts[:, 1].astype(int), main_pts[:, 0].astype(int)] = True
    vs, us = np.nonzero(core & core_main)
    region_px = np.column_stack([us, vs]) if len(vs) >= 4 else main_pts
    return StalkObservation(
        p_a=p_a + off, p_b=p_b + off, p_b1=p_b1 + off, p_b2=p_b2 + off, direction=t,
        width_px=width, has_node=has_node, branch_ends=[e + off for e in branch_ends],
        pixels=(np.asarray(region_px, float) + off).round().astype(np.int32), body_mask=body_crop,
    )

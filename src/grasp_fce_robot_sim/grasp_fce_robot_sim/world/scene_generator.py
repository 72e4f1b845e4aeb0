"""Random, reproducible conveyor batches of White Rosa-like table-grape clusters.

Why: the four experiment groups of the article (section 3) differ mainly in
one factor category each (grasp position constraints, cluster features, stalk
features, robot pose change). A scene *family* reproduces that: it varies its
own category widely and keeps the others alike. Everything is drawn from one
numpy Generator seeded by (seed, batch_id), so a batch is reproducible.

A cluster is built in a local frame (x from the stalk junction B to the tip,
z up), lying on its side: berries packed around a curved rachis inside a
shouldered cone, flattened by gravity, each berry an oval (prolate
ellipsoid, 18-24 mm long) pointing away from the rachis along its pedicel.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from grasp_fce_common.parameter_file import parameter_block
from grasp_fce_robot_sim.world.shading import BELT_COLOURS
from grasp_fce_robot_sim.world.world import Cluster, SettleConfig, Stalk, World, settle_onto

__all__ = ["FAMILIES", "FamilySpec", "WorldConfig", "check_family", "generate_batch", "load_world_config",
           "make_cluster"]

#: Density of grape berries (g/cm^3); White Rosa berries weigh about 4-7 g.
BERRY_DENSITY = 1.08
#: Mass of rachis + stalk as a fraction of the berries' mass.
STEM_MASS_FRACTION = 0.03


@dataclass(frozen=True)
class FamilySpec:
    """Ranges a scene family draws from (lengths in mm, angles in degrees)."""

    n_clusters: tuple[int, int] = (4, 9)
    berries: tuple[int, int] = (20, 120)
    berry_length_mm: tuple[float, float] = (18.0, 24.0)
    packing: tuple[float, float] = (0.40, 0.58)  # berry volume / cluster envelope volume (compactness)
    stack_probability: float = 0.45  # chance a cluster is dropped partly onto an earlier one
    stack_overlap: tuple[float, float] = (0.35, 0.75)  # centre offset / (sum of cluster half lengths)
    node_probability: float = 0.5
    stalk_ab_mm: tuple[float, float] = (12.0, 85.0)  # A-B length (to the node when there is one)
    stalk_eb_mm: tuple[float, float] = (10.0, 55.0)  # node to cluster, stalks with a node
    stalk_bend_deg: tuple[float, float] = (-45.0, 45.0)  # stalk heading off the cluster axis
    stalk_elevation_deg: tuple[float, float] = (-20.0, 20.0)
    stalk_radius_mm: tuple[float, float] = (1.6, 2.6)
    freshness: tuple[float, float] = (0.0, 1.0)
    spread: float = 1.0  # fraction of the usable belt area the clusters are spread over
    min_gap_mm: float = 0.0  # clearance kept between non-stacked clusters (0 = may touch)


FAMILIES: dict[str, FamilySpec] = {
    # Group 1: free space around the stalks differs most: crowded, stacked, stalks near neighbours.
    "position_constraints": FamilySpec(
        n_clusters=(7, 12), berries=(45, 90), stack_probability=0.6, node_probability=0.2,
        stalk_ab_mm=(45.0, 75.0), freshness=(0.6, 0.9), spread=0.75, stalk_elevation_deg=(-20.0, 25.0),
    ),
    # Group 2: occlusion, compactness, weight (berry count), berry colour differ most.
    "cluster_features": FamilySpec(
        n_clusters=(4, 8), berries=(20, 120), packing=(0.32, 0.62), stack_probability=0.55,
        node_probability=0.0, stalk_ab_mm=(50.0, 70.0), stalk_bend_deg=(-20.0, 20.0),
        stalk_elevation_deg=(0.0, 15.0), freshness=(0.6, 0.9), min_gap_mm=25.0,
    ),
    # Group 3: stalk category, length, direction, freshness differ most; clusters alike and apart.
    "stalk_features": FamilySpec(
        n_clusters=(4, 8), berries=(50, 75), packing=(0.45, 0.52), stack_probability=0.0,
        node_probability=0.6, stalk_ab_mm=(8.0, 90.0), stalk_eb_mm=(8.0, 60.0), stalk_bend_deg=(-60.0, 60.0),
        stalk_elevation_deg=(-25.0, 35.0), freshness=(0.0, 1.0), min_gap_mm=40.0,
    ),
    # Group 4: position and yaw over the whole field differ most (pose change of the robot).
    "robot_pose": FamilySpec(
        n_clusters=(3, 7), berries=(50, 75), packing=(0.45, 0.52), stack_probability=0.15,
        node_probability=0.0, stalk_ab_mm=(50.0, 70.0), stalk_bend_deg=(-25.0, 25.0),
        stalk_elevation_deg=(0.0, 15.0), freshness=(0.6, 0.9), spread=1.0, min_gap_mm=40.0,
    ),
    # Everything varies.
    "mixed": FamilySpec(n_clusters=(2, 12)),
}


@dataclass
class WorldConfig:
    """Belt area and material constants (config/world.yaml `world:` block)."""

    area_x: tuple[float, float] = (-0.37, 0.37)  # m, belt area both cameras see (config/camera.yaml)
    area_y: tuple[float, float] = (-0.25, 0.25)
    belt_half_width: float = 0.30
    belt_colour: str = "grey"  # a name of shading.BELT_COLOURS; the renderer draws the belt in it
    berry_colour_srgb: tuple[float, float, float] = (205.0, 208.0, 128.0)  # White Rosa yellow-green
    berry_colour_jitter: float = 0.06  # relative per-cluster spread of the berry colour
    drape_slope: float = 0.55
    contact_radius_scale: float = 0.92
    max_stack_level: int = 3  # layers: a cluster's level is 1 + the highest level of those it rests on
    camera_height: float = 0.80  # m above the belt (config/camera.yaml); settled points must stay in view
    families: dict[str, FamilySpec] = field(default_factory=lambda: dict(FAMILIES))

    def settle_config(self) -> SettleConfig:
        return SettleConfig(drape_slope=self.drape_slope, contact_radius_scale=self.contact_radius_scale)


def load_world_config(source: str | Path | Mapping[str, Any] | None = None) -> WorldConfig:
    """WorldConfig from config/world.yaml (ROS param form), a `world:` dict, or defaults."""
    if source is None:
        return WorldConfig()
    if isinstance(source, WorldConfig):
        return source
    if isinstance(source, (str, Path)):
        block = parameter_block(source, "world")
        if not isinstance(block, dict):
            raise ValueError(f"{source}: no 'world' parameter block")
        source = block
    cfg = WorldConfig()
    names = {f.name for f in fields(WorldConfig)}
    for key, value in source.items():
        if key == "families":
            fams = dict(cfg.families)
            spec_names = {f.name for f in fields(FamilySpec)}
            for fam, overrides in (value or {}).items():
                base = fams.get(fam, FamilySpec())
                bad = set(overrides) - spec_names
                if bad:
                    raise ValueError(f"world config: family {fam!r}: unknown keys {sorted(bad)}")
                conv = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
                fams[fam] = replace(base, **conv)
                check_family(fam, fams[fam], keys=sorted(conv))
            cfg.families = fams
        elif key in names:
            setattr(cfg, key, tuple(value) if isinstance(value, list) else value)
        else:
            raise ValueError(f"world config: unknown key {key!r} (known: {sorted(names)})")
    if not (isinstance(cfg.camera_height, (int, float)) and cfg.camera_height > 0.1):
        raise ValueError(f"world config: camera_height must be a height above the belt in m (> 0.1), "
                         f"got {cfg.camera_height!r}")
    if not (isinstance(cfg.max_stack_level, int) and cfg.max_stack_level >= 1):
        raise ValueError(f"world config: max_stack_level must be an integer >= 1, got {cfg.max_stack_level!r}")
    if cfg.belt_colour not in BELT_COLOURS:
        raise ValueError(f"world config: belt_colour {cfg.belt_colour!r} is not one of {sorted(BELT_COLOURS)}")
    return cfg


# Bounds of the FamilySpec fields: (low, high, low inclusive, integers). A (lo, hi) range must also
# have lo <= hi. Values outside would make numpy's generator fail far from the cause ("low >= high").
_FAMILY_BOUNDS: dict[str, tuple[float, float, bool, bool]] = {
    "n_clusters": (1, 1000, True, True),
    "berries": (1, 10000, True, True),
    "berry_length_mm": (0.0, 1000.0, False, False),
    "packing": (0.0, 1.0, False, False),
    "stack_probability": (0.0, 1.0, True, False),
    "stack_overlap": (0.0, 10.0, True, False),
    "node_probability": (0.0, 1.0, True, False),
    "stalk_ab_mm": (0.0, 1000.0, False, False),
    "stalk_eb_mm": (0.0, 1000.0, False, False),
    "stalk_bend_deg": (-180.0, 180.0, True, False),
    "stalk_elevation_deg": (-90.0, 90.0, True, False),
    "stalk_radius_mm": (0.0, 100.0, False, False),
    "freshness": (0.0, 1.0, True, False),
    "spread": (0.0, 1.0, False, False),
    "min_gap_mm": (0.0, 1000.0, True, False),
}


def check_family(name: str, spec: FamilySpec, keys: list[str] | None = None) -> None:
    """Refuse family values the generator cannot draw from, naming the family, key and value."""
    for key in keys if keys is not None else list(_FAMILY_BOUNDS):
        lo_b, hi_b, lo_incl, integer = _FAMILY_BOUNDS[key]
        value = getattr(spec, key)
        where = f"world config: family {name!r}: {key}"
        pair = isinstance(getattr(FamilySpec(), key), tuple)
        vals = value if pair else (value,)
        if pair and (not isinstance(value, tuple) or len(value) != 2):
            raise ValueError(f"{where}: expected [low, high], got {value!r}")
        for v in vals:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{where}: expected numbers, got {value!r}")
            if integer and float(v) != int(v):
                raise ValueError(f"{where}: expected integers, got {value!r}")
            if not ((v >= lo_b if lo_incl else v > lo_b) and v <= hi_b):
                bracket = "[" if lo_incl else "("
                raise ValueError(f"{where}: {v!r} outside {bracket}{lo_b}, {hi_b}]")
        if pair and vals[0] > vals[1]:
            raise ValueError(f"{where}: low {vals[0]!r} > high {vals[1]!r}")


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def stalk_colour_srgb(freshness: float) -> np.ndarray:
    """Peduncle colour (sRGB 0-255) from fresh green (1) to dry brown (0)."""
    fresh = np.array([112.0, 148.0, 58.0])
    dry = np.array([118.0, 88.0, 56.0])
    f = float(np.clip(freshness, 0.0, 1.0))
    return dry + (fresh - dry) * f


def _rotz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _frame_from_axis(axis: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rotation matrices (n,3,3) whose first column is `axis` (n,3), the others random about it."""
    a = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    helper = rng.normal(size=a.shape)
    b = helper - (helper * a).sum(axis=1, keepdims=True) * a
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    c = np.cross(a, b)
    return np.stack([a, b, c], axis=2)


def _radius_profile(s: np.ndarray, R0: float) -> np.ndarray:
    """Envelope radius along the cluster: shoulders near the stalk, tapering to the tip."""
    shoulder = 0.7 + 0.3 * np.minimum(1.0, s / 0.18)
    taper = np.maximum(0.28, (1.0 - s) ** 0.75)
    return R0 * shoulder * taper


def _pack_berries(
    n: int, semi: np.ndarray, length: float, R0: float, rng: np.random.Generator
) -> np.ndarray:
    """Centres (n,3) of berries packed around the rachis (x axis) inside the envelope."""
    r_mean = semi.mean(axis=1)
    centres = np.zeros((0, 3))
    radii = np.zeros(0)
    s_grid = np.linspace(0, 1, 200)
    w = _radius_profile(s_grid, R0) ** 2
    cdf = np.cumsum(w) / w.sum()
    for i in range(n):
        ri = r_mean[i]
        for attempt in range(6):
            k = 48
            s = np.interp(rng.uniform(size=k), cdf, s_grid)
            R = _radius_profile(s, R0)
            rho = np.clip(R * np.sqrt(rng.uniform(0.15, 1.0, size=k)), ri * 0.7, None)
            phi = rng.uniform(0, 2 * math.pi, size=k)
            u = s * length + ri * 0.8
            cand = np.column_stack([u, rho * np.cos(phi), rho * np.sin(phi)])
            if len(centres) == 0:
                choice = 0
            else:
                d = np.linalg.norm(cand[:, None, :] - centres[None, :, :], axis=2)
                ratio = (d / (ri + radii[None, :])).min(axis=1)
                need = 0.86 - 0.05 * attempt
                ok = np.nonzero(ratio > need)[0]
                if len(ok) == 0:
                    continue
                # Prefer candidates close to the others (packed, not scattered).
                choice = ok[np.argmin(ratio[ok])]
            centres = np.vstack([centres, cand[choice]])
            radii = np.append(radii, ri)
            break
        else:
            # No room left inside the envelope: grow it a little for the remaining berries.
            R0 *= 1.06
            length *= 1.04
            centres = np.vstack([centres, [rng.uniform(0.1, 0.9) * length, 0.0, R0]])
            radii = np.append(radii, ri)
    return centres


def make_cluster(
    cluster_id: int,
    spec: FamilySpec,
    cfg: WorldConfig,
    rng: np.random.Generator,
    position_xy: tuple[float, float] = (0.0, 0.0),
    yaw: float = 0.0,
    n_berries: int | None = None,
) -> Cluster:
    """One cluster in its rest shape on a bare belt, at `position_xy` (its centroid) and `yaw`."""
    n = int(n_berries if n_berries is not None else rng.integers(spec.berries[0], spec.berries[1] + 1))
    n = max(1, n)
    lo_len, hi_len = spec.berry_length_mm[0] / 1000.0, spec.berry_length_mm[1] / 1000.0
    margin = min(0.0012, (hi_len - lo_len) / 4.0)
    mean_len = rng.uniform(lo_len + margin, hi_len - margin)
    lengths = np.clip(rng.normal(mean_len, 0.0008, n), lo_len, hi_len)
    width_ratio = rng.uniform(0.76, 0.86)
    a = lengths / 2.0
    b = a * np.clip(rng.normal(width_ratio, 0.02, n), 0.7, 0.95)
    c = b * rng.uniform(0.94, 1.0, n)
    semi = np.column_stack([a, b, c])
    packing = rng.uniform(*spec.packing)
    v_berries = float(np.sum(4.0 / 3.0 * math.pi * a * b * c))
    aspect = rng.uniform(2.4, 3.4)
    # Envelope volume of the shouldered cone ~ 0.42 pi R0^2 L (numerical integral of the profile).
    R0 = (v_berries / packing / (0.42 * math.pi * aspect)) ** (1.0 / 3.0)
    length = aspect * R0
    local = _pack_berries(n, semi, length, R0, rng)

    # Berries point away from the rachis, leaning to the tip (pedicel direction).
    radial = local.copy()
    radial[:, 0] = 0.0
    rn = np.linalg.norm(radial, axis=1, keepdims=True)
    radial = np.where(rn > 1e-6, radial / np.maximum(rn, 1e-9), rng.normal(size=radial.shape))
    axis_dir = radial + np.array([0.4, 0.0, 0.0]) + rng.normal(scale=0.25, size=radial.shape)
    axes = _frame_from_axis(axis_dir, rng)
    # Pedicels start on short laterals: 30 % of the way out from the rachis, a little towards the stalk.
    axis_pt = np.column_stack([np.maximum(local[:, 0] - 0.25 * rn[:, 0], 0.0), np.zeros(n), np.zeros(n)])
    roots = axis_pt + 0.3 * (local - axis_pt)

    # Lying on its side: random roll about the axis, then gravity flattens and spreads it.
    roll = rng.uniform(0, 2 * math.pi)
    cr, sr = math.cos(roll), math.sin(roll)
    Rroll = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    flat = np.diag([1.0, 1.12, 0.80])
    M = flat @ Rroll
    local = local @ M.T
    roots = roots @ M.T
    axes = np.einsum("ij,njk->nik", Rroll, axes)
    # Gentle curvature of the whole cluster in the belt plane.
    bend = rng.uniform(-0.25, 0.25) / max(length, 1e-3)
    for arr in (local, roots):
        arr[:, 1] += bend * arr[:, 0] ** 2
    half_h = np.sqrt(np.einsum("nk,nk->n", axes[:, 2, :] ** 2, semi**2))
    z0 = -np.min(local[:, 2] - half_h)
    local[:, 2] += z0
    roots[:, 2] += z0
    rach_u = np.linspace(0.0, max(local[:, 0].max() * 0.92, 0.02), 8)
    rachis = np.column_stack([rach_u, bend * rach_u**2, np.full(8, z0)])

    # Stalk (peduncle): from B at the cluster's top end outward, A its free end.
    freshness = float(rng.uniform(*spec.freshness))
    has_node = bool(rng.uniform() < spec.node_probability)
    radius = rng.uniform(*spec.stalk_radius_mm) / 1000.0
    heading = math.pi + math.radians(rng.uniform(*spec.stalk_bend_deg))
    elev = math.radians(rng.uniform(*spec.stalk_elevation_deg))
    l_ab = rng.uniform(*spec.stalk_ab_mm) / 1000.0
    junction = np.array([0.0, 0.0, z0])
    dirv = np.array([math.cos(heading) * math.cos(elev), math.sin(heading) * math.cos(elev), math.sin(elev)])
    branches: list[np.ndarray] = []
    e_point = None
    if has_node:
        l_eb = rng.uniform(*spec.stalk_eb_mm) / 1000.0
        node_dir = np.array([math.cos(heading), math.sin(heading), 0.0])
        node_dir = 0.6 * node_dir + 0.4 * np.array([-1.0, 0.0, 0.0])
        node_dir /= np.linalg.norm(node_dir)
        # The top (shoulder) berries the two arms enter.
        order_u = np.argsort(local[:, 0])
        top = order_u[: max(4, min(n, int(np.sum(local[:, 0] < 0.4 * length))))]
        outline_u = float(np.min(local[top, 0] - semi[top, 0]))
        node = np.array([min(outline_u, 0.0), 0.0, z0]) + node_dir * l_eb
        node[2] = max(z0 + l_eb * rng.uniform(0.0, 0.3), radius)
        # Arms B->D and B->C (the article's herringbone skeleton) end in the outermost shoulder
        # berries on either side of the line from the node to the shoulder.
        to_c = local[top, :2].mean(axis=0) - node[:2]
        to_c /= np.linalg.norm(to_c)
        perp = np.array([-to_c[1], to_c[0]])
        off = (local[top, :2] - node[:2]) @ perp
        d_pt, c_pt = local[top[int(np.argmax(off))]], local[top[int(np.argmin(off))]]
        for tgt in (d_pt, c_pt):
            t = np.linspace(0, 1, 5)[:, None]
            branches.append(node[None, :] * (1 - t) + tgt[None, :] * t)
        # E (Eq 28): where the bisector of angle DBC meets the cluster outline (first berry disc from B).
        u1 = (d_pt - node)[:2] / np.linalg.norm((d_pt - node)[:2])
        u2 = (c_pt - node)[:2] / np.linalg.norm((c_pt - node)[:2])
        bis = u1 + u2
        bis = bis / np.linalg.norm(bis) if np.linalg.norm(bis) > 1e-9 else to_c
        rel = local[:, :2] - node[:2]
        along = rel @ bis
        across2 = (rel**2).sum(axis=1) - along**2
        r_xy = semi[:, 1]
        inside = (across2 < r_xy**2) & (along > 0)
        t_hit = np.where(inside, along - np.sqrt(np.maximum(r_xy**2 - across2, 0.0)), np.inf)
        t_e = float(np.min(t_hit)) if np.isfinite(t_hit).any() else float(np.linalg.norm(to_c))
        t_e = max(t_e, 0.002)
        e_point = np.array([node[0] + bis[0] * t_e, node[1] + bis[1] * t_e, 0.0])
        frac = t_e / max(np.linalg.norm((d_pt - node)[:2]), 1e-6)
        e_point[2] = node[2] + (0.5 * (d_pt[2] + c_pt[2]) - node[2]) * min(frac, 1.0)
        b_point = node
        stalk_dir = dirv
    else:
        b_point = junction + np.array([-0.004, 0.0, 0.002])
        stalk_dir = dirv
    m = 7
    t = np.linspace(1.0, 0.0, m)  # A first
    curve = rng.uniform(-0.15, 0.15)
    perp_xy = np.array([-stalk_dir[1], stalk_dir[0], 0.0])
    pts = b_point[None, :] + np.outer(t * l_ab, stalk_dir) + np.outer(curve * l_ab * t * (1 - t) * 4, perp_xy)
    droop = np.where(pts[:, 2] < radius, radius, pts[:, 2])
    pts[:, 2] = droop

    # Place in the world: centroid at position_xy, cluster axis along yaw.
    R = _rotz(yaw)
    centroid = local.mean(axis=0)
    offset = np.array([position_xy[0], position_xy[1], 0.0]) - R @ np.array([centroid[0], centroid[1], 0.0])

    def tw(p: np.ndarray) -> np.ndarray:
        return p @ R.T + offset

    axes_w = np.einsum("ij,njk->nik", R, axes)
    base = _srgb_to_linear(np.array(cfg.berry_colour_srgb))
    tint = np.array([1.0 + rng.normal(0, cfg.berry_colour_jitter), 1.0, 1.0 + rng.normal(0, cfg.berry_colour_jitter)])
    ripeness = rng.uniform(-1.0, 1.0)  # greener (-1) .. more amber (+1)
    tint *= np.array([1.0 + 0.06 * ripeness, 1.0, 1.0 - 0.25 * ripeness])
    colours = np.clip(base * tint * rng.normal(1.0, 0.035, (n, 1)) * rng.normal(1.0, 0.02, (n, 3)), 0.0, 1.0)
    mass = v_berries * 1e6 * BERRY_DENSITY * (1.0 + STEM_MASS_FRACTION)
    stalk = Stalk(points=tw(pts), radius=radius, has_node=has_node,
                  branches=[tw(b) for b in branches], e_point=None if e_point is None else tw(e_point))
    centres_w = tw(local)
    roots_w = tw(roots)
    rach_w = [tw(rachis)]
    return Cluster(
        id=cluster_id,
        berry_centres=centres_w.copy(),
        berry_semi_axes=semi,
        berry_axes=axes_w,
        berry_colours=colours,
        rachis_points=[r.copy() for r in rach_w],
        pedicel_roots=roots_w.copy(),
        stalk=stalk,
        freshness=freshness,
        mass_g=float(mass),
        yaw=float(math.atan2(math.sin(yaw), math.cos(yaw))),
        rest_centres=centres_w,
        rest_pedicel_roots=roots_w,
        rest_rachis_points=rach_w,
        rest_stalk_points=stalk.points.copy(),
        rest_branches=[b.copy() for b in stalk.branches],
        rest_e_point=None if stalk.e_point is None else stalk.e_point.copy(),
    )


def _extent_points(cl: Cluster) -> np.ndarray:
    return np.vstack([cl.rest_centres[:, :2], cl.rest_stalk_points[:, :2]])


def _inside(cl: Cluster, cfg: WorldConfig) -> bool:
    p = _extent_points(cl)
    margin = 0.012
    return bool(
        np.all(p[:, 0] > cfg.area_x[0] + margin) and np.all(p[:, 0] < cfg.area_x[1] - margin)
        and np.all(p[:, 1] > cfg.area_y[0] + margin) and np.all(p[:, 1] < cfg.area_y[1] - margin)
    )


def _in_view(cl: Cluster, cfg: WorldConfig) -> bool:
    """Every settled berry and stalk point, seen from the cameras `camera_height` above the area's
    centre, falls inside the belt area both cameras see (a high point shows farther out)."""
    p = np.vstack([cl.berry_centres, cl.stalk.points])
    scale = cfg.camera_height / np.maximum(cfg.camera_height - p[:, 2], 1e-3)
    cx, cy = sum(cfg.area_x) / 2.0, sum(cfg.area_y) / 2.0
    x = cx + (p[:, 0] - cx) * scale
    y = cy + (p[:, 1] - cy) * scale
    return bool(np.all((x > cfg.area_x[0]) & (x < cfg.area_x[1]) & (y > cfg.area_y[0]) & (y < cfg.area_y[1])))


def _min_gap(cl: Cluster, others: list[Cluster]) -> float:
    if not others:
        return math.inf
    p = _extent_points(cl)
    r = np.concatenate([cl.berry_radii, np.full(len(cl.rest_stalk_points), cl.stalk_radius)])
    gap = math.inf
    for o in others:
        q = _extent_points(o)
        rq = np.concatenate([o.berry_radii, np.full(len(o.rest_stalk_points), o.stalk_radius)])
        d = np.sqrt(((p[:, None, :] - q[None, :, :]) ** 2).sum(axis=2)) - r[:, None] - rq[None, :]
        gap = min(gap, float(d.min()))
    return gap


def generate_batch(
    family: str,
    seed: int,
    batch_id: int,
    n_clusters: int | None = None,
    config: WorldConfig | Mapping[str, Any] | str | Path | None = None,
) -> World:
    """A reproducible conveyor batch of the given scene family.

    `seed` and `batch_id` together seed the generator, so batch k of a recording
    is the same whatever was generated before it. Each cluster gets 40 tries
    at a pose meeting the family's gap (or, stacked, overlap) rule; failing
    that, the best try is used, and a cluster none of whose tries fits inside
    the belt area is left out (`world.scene_params` records how many were
    requested and placed).
    """
    cfg = load_world_config(config)
    if family not in cfg.families:
        raise ValueError(f"unknown scene family {family!r}; choose one of {sorted(cfg.families)}")
    spec = cfg.families[family]
    if n_clusters is not None and not 1 <= int(n_clusters) <= 30:
        raise ValueError(f"n_clusters must be 1..30, got {n_clusters}")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(batch_id) & 0xFFFFFFFF, 0x67726170])
    count = int(n_clusters) if n_clusters is not None else int(rng.integers(spec.n_clusters[0], spec.n_clusters[1] + 1))
    ax = np.array(cfg.area_x) * spec.spread
    ay = np.array(cfg.area_y) * spec.spread
    placed: list[Cluster] = []
    levels: dict[int, int] = {}
    settle_cfg = cfg.settle_config()
    for k in range(count):
        cid = len(placed) + 1
        best = None
        best_level = 1
        best_score = -math.inf
        n_b = int(rng.integers(spec.berries[0], spec.berries[1] + 1))
        stack = bool(placed) and rng.uniform() < spec.stack_probability
        cluster_rng_seed = rng.integers(0, 2**63 - 1)
        for _attempt in range(40):
            yaw = rng.uniform(-math.pi, math.pi)
            if stack:
                candidates = [c for c in placed if levels[c.id] < cfg.max_stack_level]
                if not candidates:
                    stack = False
                    continue
                base = candidates[int(rng.integers(len(candidates)))]
                size = np.ptp(base.rest_centres[:, :2], axis=0).max() / 2.0 + 0.06
                dist = size * rng.uniform(*spec.stack_overlap)
                ang = rng.uniform(-math.pi, math.pi)
                pos = base.rest_centres[:, :2].mean(axis=0) + dist * np.array([math.cos(ang), math.sin(ang)])
            else:
                pos = np.array([rng.uniform(*ax), rng.uniform(*ay)])
            cl = make_cluster(cid, spec, cfg, np.random.default_rng(cluster_rng_seed), tuple(pos), yaw, n_b)
            if not _inside(cl, cfg):
                continue
            # Settled where it would lie: no more than max_stack_level layers, still in the cameras' view.
            rests = settle_onto(cl, placed, settle_cfg)
            level = 1 + max((levels[o] for o in rests), default=0)
            if level > cfg.max_stack_level or not _in_view(cl, cfg):
                continue
            gap = _min_gap(cl, placed)
            if stack:
                score = 1.0 if gap < 0 else -gap  # stacked: must overlap something
            else:
                score = min(gap, 0.2) if spec.min_gap_mm <= 0 else (gap - spec.min_gap_mm / 1000.0)
            if score > best_score:
                best, best_score = cl, score
                best_level = level
            if (stack and gap < 0) or (not stack and gap >= spec.min_gap_mm / 1000.0 and gap > 0.0):
                break
        if best is None:
            continue  # no room left on the belt for this one
        best.order = k
        placed.append(best)
        levels[best.id] = best_level
    if not placed:
        raise RuntimeError(f"could not place any cluster for family {family!r}, seed {seed}")
    world = World(placed, batch_id=batch_id, family=family, seed=seed, settle_config=cfg.settle_config(),
                  belt_half_width=cfg.belt_half_width,
                  scene_params={"spec": spec, "requested_clusters": count, "placed_clusters": len(placed),
                                "belt_srgb": BELT_COLOURS[cfg.belt_colour]})
    return world

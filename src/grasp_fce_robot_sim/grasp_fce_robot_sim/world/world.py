"""The simulated conveyor batch: grape clusters lying on the belt and on each other.

Why: the project has no vineyard; this world is its only ground truth. It is a
pure-Python model (numpy, no ROS) that the renderer draws, the true factors are
computed from, and the robot's grasp outcome model acts on.

Geometry is in the `world` frame (docs/interfaces.md): belt plane z = 0, x
downstream, z up, metres. Each cluster keeps its "rest shape" (as it would lie
on a bare belt); `settle` drops the clusters, in placement order, onto the belt
and onto the clusters placed before them. A cluster drapes over what is under
it: each berry is lifted at least to its support, and its neighbours follow
with a bounded slope (the cluster's stiffness), so a cluster lies partly on
another and partly on the belt at plausible heights. Removing a cluster (a
pick) re-settles every later cluster, so those that rested on it fall lower.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Cluster", "SettleConfig", "Stalk", "World", "settle"]

#: Contact tolerance (m) for "rests on": a berry within this of its support touches it.
CONTACT_TOL = 1.0e-3
#: Movement (m) above which a re-settled cluster counts as having moved.
MOVE_TOL = 0.5e-3


@dataclass
class SettleConfig:
    """How clusters come to rest on one another (configurable in config/world.yaml)."""

    drape_slope: float = 0.55  # max height drop per metre of horizontal distance inside a cluster (stiffness)
    contact_radius_scale: float = 0.92  # berries are soft: contact spheres slightly smaller than the berries


@dataclass
class Stalk:
    """Peduncle geometry, rest shape (relative to a bare belt) and settled shape.

    `points` is the stalk's centre-line polyline from A (free end) to B (where it
    meets the cluster, or the node when there is one). With a node, `branches`
    are the two skeleton segments B->D and B->C that enter the cluster (the
    article's herringbone skeleton, Figure 9), and E lies on the bisector of
    angle DBC where it meets the cluster outline (Eq 28).
    """

    points: np.ndarray  # (m, 3) A .. B
    radius: float
    has_node: bool
    branches: list[np.ndarray] = field(default_factory=list)  # each (k, 3), starting at B
    e_point: np.ndarray | None = None


@dataclass
class Cluster:
    """One grape cluster in the world (settled geometry, world frame, metres)."""

    id: int
    berry_centres: np.ndarray  # (n, 3)
    berry_semi_axes: np.ndarray  # (n, 3) semi-axes along the berry's own axes
    berry_axes: np.ndarray  # (n, 3, 3) rotation: columns are the berry's axes in the world
    berry_colours: np.ndarray  # (n, 3) linear RGB albedo 0..1
    rachis_points: list[np.ndarray]  # polylines of the rachis and its laterals, (k, 3) each
    pedicel_roots: np.ndarray  # (n, 3) where each berry's pedicel leaves the rachis
    stalk: Stalk
    freshness: float  # 1 fresh green .. 0 brown
    mass_g: float
    yaw: float  # rad, direction of the cluster axis (stalk end -> tip) in the world XY plane
    # Rest shape (as placed on a bare belt) from which `settle` computes the pose above.
    rest_centres: np.ndarray = field(repr=False, default=None)
    rest_pedicel_roots: np.ndarray = field(repr=False, default=None)
    rest_rachis_points: list[np.ndarray] = field(repr=False, default=None)
    rest_stalk_points: np.ndarray = field(repr=False, default=None)
    rest_branches: list[np.ndarray] = field(repr=False, default=None)
    rest_e_point: np.ndarray | None = field(repr=False, default=None)
    order: int = 0  # placement order (lower clusters first)

    # ---- the API the grasp outcome model uses ---------------------------------
    @property
    def berry_radii(self) -> np.ndarray:
        """Bounding-sphere radius of each berry (m)."""
        return self.berry_semi_axes.max(axis=1)

    @property
    def berry_count(self) -> int:
        return len(self.berry_centres)

    @property
    def stalk_a(self) -> np.ndarray:
        """A: the stalk's free end (world, m)."""
        return self.stalk.points[0].copy()

    @property
    def stalk_b(self) -> np.ndarray:
        """B: where the stalk meets the cluster (or the node, for a stalk with a node)."""
        return self.stalk.points[-1].copy()

    @property
    def stalk_e(self) -> np.ndarray | None:
        """E: auxiliary point on the bisector of angle DBC (stalks with a node only; Eq 28)."""
        return None if self.stalk.e_point is None else self.stalk.e_point.copy()

    @property
    def has_node(self) -> bool:
        return self.stalk.has_node

    @property
    def stalk_radius(self) -> float:
        return float(self.stalk.radius)

    @property
    def contact_radii(self) -> np.ndarray:
        """Radius of the sphere used for berry-berry contact (mean semi-axis)."""
        return self.berry_semi_axes.mean(axis=1)

    @property
    def vertical_half_extent(self) -> np.ndarray:
        """Half height of each berry ellipsoid (its support distance from the belt)."""
        return np.sqrt(np.einsum("nk,nk->n", self.berry_axes[:, 2, :] ** 2, self.berry_semi_axes**2))

    @property
    def top_z(self) -> float:
        return float(np.max(self.berry_centres[:, 2] + self.vertical_half_extent))

    @property
    def centroid(self) -> np.ndarray:
        return self.berry_centres.mean(axis=0)

    def xy_footprint_discs(self) -> tuple[np.ndarray, np.ndarray]:
        """(centres (n,2), radii (n,)) of the discs the berries cover seen from above."""
        horiz = np.sqrt(
            np.maximum(
                np.einsum("nk,nk->n", self.berry_axes[:, 0, :] ** 2, self.berry_semi_axes**2),
                np.einsum("nk,nk->n", self.berry_axes[:, 1, :] ** 2, self.berry_semi_axes**2),
            )
        )
        return self.berry_centres[:, :2].copy(), horiz


def _support_lift(cluster: Cluster, lower: Iterable[Cluster], scale: float) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Per-berry height each berry must rise above its rest height to clear the `lower` clusters.

    Returns the lift (n,) and, for each lower cluster id, the contact height
    each berry would need for that cluster alone (for the "rests on" relation).
    """
    c = cluster.rest_centres
    rc = cluster.contact_radii * scale
    lift = np.zeros(len(c))
    needs: dict[int, np.ndarray] = {}
    for other in lower:
        o = other.berry_centres
        ro = other.contact_radii * scale
        d2 = ((c[:, None, :2] - o[None, :, :2]) ** 2).sum(axis=2)
        reach = (rc[:, None] + ro[None, :]) ** 2
        touching = d2 < reach
        if not touching.any():
            continue
        z_need = np.where(touching, o[None, :, 2] + np.sqrt(np.maximum(reach - d2, 0.0)), -np.inf)
        need = z_need.max(axis=1) - c[:, 2]
        needs[other.id] = need
        lift = np.maximum(lift, need)
    return lift, needs


def _drape(lift: np.ndarray, xy: np.ndarray, slope: float) -> np.ndarray:
    """Spread the lifts over the cluster: L_i = max_k (lift_k - slope * |xy_i - xy_k|), and L >= 0."""
    if not np.any(lift > 0):
        return lift
    d = np.sqrt(((xy[:, None, :] - xy[None, :, :]) ** 2).sum(axis=2))
    return np.maximum((lift[None, :] - slope * d).max(axis=1), 0.0)


def _interp_lift(points: np.ndarray, anchor_xy: np.ndarray, anchor_lift: np.ndarray, slope: float) -> np.ndarray:
    """Lift of non-berry points (rachis, pedicel roots, stalk) from the nearby berries' lifts."""
    if len(points) == 0:
        return np.zeros(0)
    d = np.sqrt(((points[:, None, :2] - anchor_xy[None, :, :]) ** 2).sum(axis=2))
    return np.maximum((anchor_lift[None, :] - slope * d).max(axis=1), 0.0)


def _ground_height(xy: np.ndarray, lower: Iterable[Cluster], clearance: np.ndarray) -> np.ndarray:
    """Height a thin part (stalk) at xy must keep above the belt and the lower clusters' berries."""
    h = clearance.copy()
    for other in lower:
        o = other.berry_centres
        ro = other.contact_radii
        d2 = ((xy[:, None, :] - o[None, :, :2]) ** 2).sum(axis=2)
        reach = (ro[None, :] + clearance[:, None]) ** 2
        z = np.where(d2 < reach, o[None, :, 2] + np.sqrt(np.maximum(reach - d2, 0.0)), -np.inf)
        h = np.maximum(h, z.max(axis=1))
    return h


def settle(clusters: list[Cluster], config: SettleConfig | None = None) -> dict[int, set[int]]:
    """Drop the clusters (in `order`) onto the belt and onto each other; returns rests-on sets.

    Each cluster's rest shape is lifted per berry to clear the lower clusters
    (spheres of the contact radius), then draped with `drape_slope`; the stalk
    is carried with the berries near B and kept above belt and berries.
    """
    cfg = config or SettleConfig()
    placed: list[Cluster] = []
    rests: dict[int, set[int]] = {}
    for cl in sorted(clusters, key=lambda c: c.order):
        rests[cl.id] = settle_onto(cl, placed, cfg)
        placed.append(cl)
    return rests


def settle_onto(cl: Cluster, placed: list[Cluster], config: SettleConfig | None = None) -> set[int]:
    """Drop one cluster onto the belt and the already settled `placed` ones; returns the ids it rests on.

    Why apart from settle(): the scene generator settles each candidate pose to know how many
    layers it would make and whether it stays in the cameras' view before accepting it.
    """
    cfg = config or SettleConfig()
    lift, needs = _support_lift(cl, placed, cfg.contact_radius_scale)
    xy = cl.rest_centres[:, :2]
    draped = _drape(lift, xy, cfg.drape_slope)
    cl.berry_centres = cl.rest_centres + np.column_stack([np.zeros((len(xy), 2)), draped])
    rests = {
        oid for oid, need in needs.items() if np.any((need > 0) & (draped - need < CONTACT_TOL))
    }
    # Rachis and pedicel roots move with the berries.
    cl.pedicel_roots = cl.rest_pedicel_roots.copy()
    cl.pedicel_roots[:, 2] += _interp_lift(cl.rest_pedicel_roots, xy, draped, cfg.drape_slope)
    cl.rachis_points = []
    for poly in cl.rest_rachis_points:
        p = poly.copy()
        p[:, 2] += _interp_lift(poly, xy, draped, cfg.drape_slope)
        cl.rachis_points.append(p)
    # Stalk: a stiff rod carried by the lift at B, kept above belt and lower clusters.
    st = cl.rest_stalk_points
    lift_b = _interp_lift(st[-1:], xy, draped, cfg.drape_slope)[0]
    pts = st.copy()
    pts[:, 2] += lift_b
    r = np.full(len(pts), cl.stalk.radius)
    pts[:, 2] = np.maximum(pts[:, 2], _ground_height(pts[:, :2], placed, r))
    cl.stalk.points = pts
    branches = []
    for br in cl.rest_branches or []:
        b = br.copy()
        b[:, 2] += _interp_lift(br, xy, draped, cfg.drape_slope)
        b[0] = pts[-1]
        branches.append(b)
    cl.stalk.branches = branches
    if cl.rest_e_point is not None:
        e = cl.rest_e_point.copy()
        e[2] += _interp_lift(e[None, :], xy, draped, cfg.drape_slope)[0]
        cl.stalk.e_point = e
    return rests


class World:
    """A conveyor batch: the present clusters, who rests on whom, and picks."""

    def __init__(
        self,
        clusters: Iterable[Cluster],
        batch_id: int,
        family: str,
        seed: int,
        settle_config: SettleConfig | None = None,
        belt_half_width: float = 0.30,
        scene_params: dict | None = None,
    ) -> None:
        self._clusters: dict[int, Cluster] = {}
        for c in clusters:
            if c.id in self._clusters:
                raise ValueError(f"World: duplicate cluster id {c.id}")
            if c.id <= 0:
                raise ValueError(f"World: cluster ids must be positive (0 means 'none'), got {c.id}")
            self._clusters[c.id] = c
        self.batch_id = int(batch_id)
        self.family = str(family)
        self.seed = int(seed)
        self.settle_config = settle_config or SettleConfig()
        self.belt_half_width = float(belt_half_width)
        self.scene_params = dict(scene_params or {})
        self.removed: list[int] = []
        self._rests = settle(list(self._clusters.values()), self.settle_config)

    @property
    def clusters(self) -> dict[int, Cluster]:
        """Present clusters by id (a copy of the mapping; the clusters themselves are live)."""
        return dict(self._clusters)

    def __len__(self) -> int:
        return len(self._clusters)

    def _check(self, cluster_id: int) -> None:
        if cluster_id not in self._clusters:
            gone = " (already removed)" if cluster_id in self.removed else ""
            raise KeyError(
                f"cluster {cluster_id} is not in batch {self.batch_id}{gone}; present: {sorted(self._clusters)}"
            )

    def resting_on(self, cluster_id: int) -> set[int]:
        """Ids of the clusters this one lies on (touches from above)."""
        self._check(cluster_id)
        return set(self._rests.get(cluster_id, set()))

    def supported_by_me(self, cluster_id: int) -> set[int]:
        """Ids of the clusters that lie on this one."""
        self._check(cluster_id)
        return {cid for cid, under in self._rests.items() if cluster_id in under and cid in self._clusters}

    def rests_on_map(self) -> dict[int, set[int]]:
        return {cid: set(self._rests.get(cid, set())) for cid in self._clusters}

    def remove(self, cluster_id: int) -> list[int]:
        """Take a cluster out (a pick); re-settle the rest. Returns ids of the clusters that moved."""
        self._check(cluster_id)
        before = {cid: c.berry_centres.copy() for cid, c in self._clusters.items() if cid != cluster_id}
        before_stalk = {cid: c.stalk.points.copy() for cid, c in self._clusters.items() if cid != cluster_id}
        del self._clusters[cluster_id]
        self.removed.append(cluster_id)
        self._rests = settle(list(self._clusters.values()), self.settle_config)
        moved = []
        for cid, c in self._clusters.items():
            shift = max(
                float(np.max(np.abs(c.berry_centres - before[cid]))),
                float(np.max(np.abs(c.stalk.points - before_stalk[cid]))),
            )
            if shift > MOVE_TOL:
                moved.append(cid)
        return sorted(moved)

    def stacking_order(self) -> list[int]:
        """Cluster ids from the lowest (placed first) to the highest."""
        return [c.id for c in sorted(self._clusters.values(), key=lambda c: c.order)]

    def describe(self) -> str:
        parts = [f"batch {self.batch_id} family {self.family} seed {self.seed}: {len(self)} clusters"]
        for cid in self.stacking_order():
            c = self._clusters[cid]
            on = sorted(self._rests.get(cid, set()))
            parts.append(
                f"  #{cid}: {c.berry_count} berries, {c.mass_g:.0f} g, top {c.top_z * 1000:.0f} mm, "
                f"node={c.has_node}, on {on if on else 'belt'}"
            )
        return "\n".join(parts)

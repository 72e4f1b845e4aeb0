"""What happens when the robot grasps a stalk in the simulated world: the outcome model.

Why: the ranking (FCE) is only worth what its picks achieve, so each pick is judged
against the world's TRUE geometry, not against what perception saw. The rules, in
the order a real pick meets them (docs/robot.md, "Outcome model"):

1. not found: no cluster with the target's id (match_mode id) or the grasp point is
   farther than the tolerance from that cluster's true stalk;
2. finger collision: the open fingers, descending vertically to the grasp and
   closing, would sweep through a berry of another cluster (a vertical prism over
   the jaw's (w + 2g) x l footprint from the fingertips up, against the berries'
   bounding spheres);
3. stalk too low: the stalk's underside is less than min_stalk_clearance above the
   belt, so the fingertips cannot get under it;
4. stalk too short: less than min_held_stalk of stalk lies between the fingers, or
   the fingers would touch the cluster's own berries (the free stalk is shorter
   than the jaw);
5. pinned: a cluster resting on it lies on its shoulder (berries within pin_radius
   of B, above it) or weighs more than pin_mass_ratio times it: the stalk slips;
6. otherwise success: the cluster is removed from the world; the clusters that
   rested on it fall (World.remove re-settles them) and are reported damaged.
A failed grasp leaves the world unchanged (the fingers open and retreat).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from grasp_fce_common.gripper import GripperGeometry
from grasp_fce_robot_sim.robot.robot_config import MATCH_TOLERANCE, OutcomeConfig


class PickResult(IntEnum):
    """Values equal grasp_fce_msgs/PickOutcome's constants."""

    SUCCESS = 0
    FAILED_FINGER_COLLISION = 1
    FAILED_STALK_TOO_SHORT = 2
    FAILED_STALK_TOO_LOW = 3
    FAILED_PINNED = 4
    REFUSED_UNREACHABLE = 5
    REFUSED_STALE = 6
    REFUSED_DUPLICATE = 7
    FAILED_NOT_FOUND = 8


@dataclass
class GraspOutcome:
    result: PickResult
    cluster_id: int                       # world cluster grasped (0 if none matched)
    detail: str
    damaged: list[int] = field(default_factory=list)
    moved: list[int] = field(default_factory=list)
    obstacle_ids: list[int] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.result == PickResult.SUCCESS


def stalk_polyline(cluster: Any) -> np.ndarray:
    """The stalk's graspable centre line: A .. B (the world's polyline when it has one), then B -> E."""
    stalk = getattr(cluster, "stalk", None)
    pts = getattr(stalk, "points", None)
    line = np.asarray(pts, dtype=float) if pts is not None and len(pts) >= 2 else np.stack(
        [np.asarray(cluster.stalk_a, dtype=float), np.asarray(cluster.stalk_b, dtype=float)])
    if cluster.stalk_e is not None:
        line = np.vstack([line, np.asarray(cluster.stalk_e, dtype=float)[None, :]])
    return line


def distance_to_polyline(point: np.ndarray, line: np.ndarray) -> float:
    """Shortest 3-D distance from `point` to the polyline."""
    p = np.asarray(point, dtype=float)
    best = math.inf
    for a, b in itertools.pairwise(line):
        ab = b - a
        denom = float(ab @ ab)
        t = 0.0 if denom == 0.0 else min(1.0, max(0.0, float((p - a) @ ab) / denom))
        best = min(best, float(np.linalg.norm(a + t * ab - p)))
    return best


def match_cluster(world: Any, cluster_id: int, grasp_point: np.ndarray, tolerance: float,
                  mode: str = "id") -> tuple[int, str]:
    """World cluster the target means: (id, "") or (0, why not). mode id: by id and stalk check;
    nearest_stalk: the cluster whose true stalk passes closest to the grasp point; id_then_nearest:
    by id when that cluster's stalk is near, else by position (perception numbers its own clusters)."""
    clusters = world.clusters
    if mode == "id_then_nearest":
        cid, why = match_cluster(world, cluster_id, grasp_point, tolerance, "id")
        if cid:
            return cid, ""
        cid, why_pos = match_cluster(world, cluster_id, grasp_point, tolerance, "nearest_stalk")
        return (cid, "") if cid else (0, f"{why}; {why_pos}")
    if mode == "nearest_stalk":
        best_id, best_d = 0, math.inf
        for cid, cl in clusters.items():
            d = distance_to_polyline(grasp_point, stalk_polyline(cl))
            if d < best_d:
                best_id, best_d = cid, d
        if best_id and best_d <= tolerance:
            return best_id, ""
        return 0, (f"no stalk within {tolerance * 1000:.0f} mm of the grasp point"
                   + (f" (nearest: cluster {best_id}, {best_d * 1000:.0f} mm)" if best_id else ""))
    cl = clusters.get(int(cluster_id))
    if cl is None:
        return 0, f"no cluster {cluster_id} in batch {world.batch_id} (present: {sorted(clusters)})"
    d = distance_to_polyline(grasp_point, stalk_polyline(cl))
    if d > tolerance:
        return 0, (f"grasp point {d * 1000:.0f} mm from cluster {cluster_id}'s stalk "
                   f"(tolerance {tolerance * 1000:.0f} mm)")
    return int(cluster_id), ""


@dataclass(frozen=True)
class JawGeometry:
    """The open gripper at a grasp, in metres: frame (t along the stalk, n across it, z up)."""

    t: np.ndarray
    n: np.ndarray
    centre: np.ndarray
    half_length: float          # l / 2
    gap_half: float             # w / 2
    finger: float               # g
    tip_z: float                # fingertips' height

    @staticmethod
    def at(grasp_point: np.ndarray, yaw: float, stalk_radius: float, gripper: GripperGeometry,
           outcome: OutcomeConfig) -> JawGeometry:
        p = np.asarray(grasp_point, dtype=float)
        return JawGeometry(
            t=np.array([math.cos(yaw), math.sin(yaw), 0.0]),
            n=np.array([-math.sin(yaw), math.cos(yaw), 0.0]),
            centre=p,
            half_length=gripper.finger_length_mm / 2000.0,
            gap_half=gripper.opening_width_mm / 2000.0,
            finger=gripper.finger_width_mm / 1000.0,
            tip_z=float(p[2]) - stalk_radius - outcome.finger_tip_margin_mm / 1000.0,
        )

    def local(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = np.asarray(pts, dtype=float) - self.centre
        return d @ self.t, d @ self.n, np.asarray(pts, dtype=float)[:, 2]

    def swept_hits(self, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Berries (spheres) the gripper would touch: the open fingers descend vertically to the grasp
        and then close across the gap, so the whole jaw footprint ((w + 2g) x l) is swept from the
        fingertips up."""
        if len(centres) == 0:
            return np.zeros(0, dtype=bool)
        u, v, z = self.local(centres)
        du = np.maximum(np.abs(u) - self.half_length, 0.0)
        dv = np.maximum(np.abs(v) - (self.gap_half + self.finger), 0.0)
        dz = np.maximum(self.tip_z - z, 0.0)
        return du**2 + dv**2 + dz**2 < radii**2

    def held_length(self, line: np.ndarray, samples_per_m: float = 5000.0) -> float:
        """Length of stalk centre line inside the jaw (|t| <= l/2, |n| <= w/2)."""
        total = 0.0
        for a, b in itertools.pairwise(line):
            seg = float(np.linalg.norm(b - a))
            k = max(2, int(seg * samples_per_m))
            pts = a + np.linspace(0.0, 1.0, k)[:, None] * (b - a)
            u, v, _ = self.local(pts)
            inside = (np.abs(u) <= self.half_length) & (np.abs(v) <= self.gap_half)
            total += seg * float(np.mean(inside))
        return total


def evaluate_grasp(world: Any, cluster_id: int, grasp_point: np.ndarray, grasp_yaw: float,
                   gripper: GripperGeometry, outcome: OutcomeConfig, *, match_tolerance: float = MATCH_TOLERANCE,
                   match_mode: str = "id") -> GraspOutcome:
    """Judge one grasp against the world's true geometry WITHOUT changing the world."""
    cid, why = match_cluster(world, cluster_id, grasp_point, match_tolerance, match_mode)
    if not cid:
        return GraspOutcome(PickResult.FAILED_NOT_FOUND, 0, why)
    clusters = world.clusters
    target = clusters[cid]
    p = np.asarray(grasp_point, dtype=float)
    r_s = float(target.stalk_radius)
    jaw = JawGeometry.at(p, grasp_yaw, r_s, gripper, outcome)

    hits = []
    for oid, other in clusters.items():
        if oid == cid:
            continue
        radii = np.asarray(other.berry_radii, dtype=float) * outcome.collision_radius_scale
        if np.any(jaw.swept_hits(np.asarray(other.berry_centres, dtype=float), radii)):
            hits.append(oid)
    if hits:
        return GraspOutcome(PickResult.FAILED_FINGER_COLLISION, cid,
                            f"the fingers would hit cluster(s) {hits} on the way down to cluster {cid}'s stalk",
                            obstacle_ids=hits)

    underside = float(p[2]) - r_s
    if underside < outcome.min_stalk_clearance_mm / 1000.0:
        return GraspOutcome(PickResult.FAILED_STALK_TOO_LOW, cid,
                            f"stalk underside {underside * 1000:.1f} mm above the belt, the fingertips need "
                            f"{outcome.min_stalk_clearance_mm:.1f} mm")

    held = jaw.held_length(stalk_polyline(target))
    if held < outcome.min_held_stalk_mm / 1000.0:
        return GraspOutcome(PickResult.FAILED_STALK_TOO_SHORT, cid,
                            f"only {held * 1000:.1f} mm of stalk between the fingers, "
                            f"{outcome.min_held_stalk_mm:.1f} mm needed")
    if outcome.check_own_berries:
        radii = np.asarray(target.berry_radii, dtype=float) * outcome.collision_radius_scale
        own = jaw.swept_hits(np.asarray(target.berry_centres, dtype=float), radii)
        if np.any(own):
            return GraspOutcome(PickResult.FAILED_STALK_TOO_SHORT, cid,
                                f"the free stalk is shorter than the jaw: the fingers would touch "
                                f"{int(np.sum(own))} of the cluster's own berries")

    upper = sorted(world.supported_by_me(cid))
    if upper:
        b = np.asarray(target.stalk_b, dtype=float)
        pin_r = outcome.pin_radius_mm / 1000.0
        on_shoulder = []
        for uid in upper:
            c = np.asarray(clusters[uid].berry_centres, dtype=float)
            near = (np.linalg.norm(c[:, :2] - b[:2], axis=1) < pin_r + np.asarray(clusters[uid].berry_radii)) \
                & (c[:, 2] > b[2])
            if np.any(near):
                on_shoulder.append(uid)
        if on_shoulder:
            return GraspOutcome(PickResult.FAILED_PINNED, cid,
                                f"cluster(s) {on_shoulder} lie on its shoulder at the stalk: it is pinned",
                                obstacle_ids=on_shoulder)
        upper_mass = sum(float(clusters[uid].mass_g) for uid in upper)
        if upper_mass > outcome.pin_mass_ratio * float(target.mass_g):
            return GraspOutcome(PickResult.FAILED_PINNED, cid,
                                f"cluster(s) {upper} ({upper_mass:.0f} g) rest on it ({float(target.mass_g):.0f} g): "
                                "it is pinned", obstacle_ids=upper)
    return GraspOutcome(PickResult.SUCCESS, cid, "grasped", damaged=upper)


def execute_grasp(world: Any, cluster_id: int, grasp_point: np.ndarray, grasp_yaw: float,
                  gripper: GripperGeometry, outcome: OutcomeConfig, *, match_tolerance: float = MATCH_TOLERANCE,
                  match_mode: str = "id") -> GraspOutcome:
    """Judge the grasp and apply it to the world: a success removes the cluster; those that rested
    on it fall (re-settle) and are reported damaged. A failure leaves the world as it was."""
    result = evaluate_grasp(world, cluster_id, grasp_point, grasp_yaw, gripper, outcome,
                            match_tolerance=match_tolerance, match_mode=match_mode)
    if result.success:
        upper = set(result.damaged)
        moved = list(world.remove(result.cluster_id))
        result.moved = sorted(moved)
        result.damaged = sorted(upper | set(moved))
        if result.damaged:
            result.detail = f"grasped; cluster(s) {result.damaged} fell off it (damaged)"
    return result

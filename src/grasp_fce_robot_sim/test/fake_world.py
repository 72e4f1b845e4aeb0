"""A tiny world with the same attributes as grasp_fce_robot_sim.world.world (World / Cluster), for rule tests
whose geometry must be exact (one berry here, one stalk there)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class FakeCluster:
    id: int
    berry_centres: np.ndarray
    berry_radii: np.ndarray
    stalk_a: np.ndarray
    stalk_b: np.ndarray
    stalk_e: np.ndarray | None = None
    has_node: bool = False
    stalk_radius: float = 0.002
    freshness: float = 0.8
    mass_g: float = 300.0
    yaw: float = 0.0

    @property
    def berry_semi_axes(self) -> np.ndarray:
        return np.repeat(self.berry_radii[:, None], 3, axis=1)


class FakeWorld:
    def __init__(self, clusters: list[FakeCluster], rests_on: dict[int, set[int]] | None = None,
                 batch_id: int = 1) -> None:
        self._clusters = {c.id: c for c in clusters}
        self._rests = {k: set(v) for k, v in (rests_on or {}).items()}
        self.batch_id = batch_id
        self.removed: list[int] = []

    @property
    def clusters(self) -> dict[int, FakeCluster]:
        return dict(self._clusters)

    def resting_on(self, cid: int) -> set[int]:
        return set(self._rests.get(cid, set()))

    def supported_by_me(self, cid: int) -> set[int]:
        return {k for k, v in self._rests.items() if cid in v and k in self._clusters}

    def remove(self, cid: int) -> list[int]:
        moved = sorted(self.supported_by_me(cid))
        del self._clusters[cid]
        self.removed.append(cid)
        for k in moved:           # they fall onto the belt
            c = self._clusters[k]
            c.berry_centres = c.berry_centres - np.array([0.0, 0.0, 0.02])
            self._rests[k].discard(cid)
        return moved


def blob(cid: int, centre: tuple[float, float, float], n: int = 5, radius: float = 0.01,
         spacing: float = 0.018, mass_g: float = 300.0, stalk: tuple | None = None) -> FakeCluster:
    """A row of `n` berries along +x from `centre`, with a stalk (A, B) given or pointing -x from it."""
    c = np.array(centre, dtype=float)
    centres = np.array([c + np.array([k * spacing, 0.0, 0.0]) for k in range(n)])
    if stalk is None:
        b = c + np.array([-radius - 0.005, 0.0, 0.02])
        a = b + np.array([-0.055, 0.0, 0.01])
    else:
        a, b = (np.array(p, dtype=float) for p in stalk)
    return FakeCluster(cid, centres, np.full(n, radius), a, b, mass_g=mass_g)


def three_clusters(batch_id: int) -> FakeWorld:
    """Three clusters lying apart, each with a free stalk (the sorting-line and ceiling tests' pile)."""
    return FakeWorld([blob(1, (0.10, 0.0, 0.012)), blob(2, (-0.20, 0.15, 0.012)), blob(3, (0.0, -0.18, 0.012))],
                     batch_id=batch_id)


def targets_for(world: FakeWorld, order: list[int]) -> object:
    """Targets at the A-B midpoints in `order` (priority 1 first)."""
    from grasp_fce_robot_sim.robot.target_queue import Target, TargetBatch

    ts = []
    for prio, cid in enumerate(order, start=1):
        cl = world.clusters[cid]
        d = cl.stalk_a - cl.stalk_b
        ts.append(Target(cid, prio, 0.5 * (cl.stalk_a + cl.stalk_b), math.atan2(d[1], d[0])))
    return TargetBatch(world.batch_id, tuple(ts))

"""Why the line damaged what it damaged: for each cluster that fell, what the frame before the pick
showed of it (bench_line.py --explain-damage).

Why: damage is one of the three figures a line operator reads, and the line damages about twice as
many clusters as the closed-loop ceiling (docs/accuracy.md). A cluster falls when one it rests on is
taken; the queue takes first the targets nothing is seen lying on (docs/robot.md, "Pile order"). So
each fallen cluster goes into the one class where that chain broke (DAMAGE_CAUSES, in this order):

- hidden: it rested on the picked cluster, and the frame showed less than MIN_VISIBLE_PX of it;
- stalk_hidden: the frame showed it, but not its stalk (more than MIN_STALK_PX), so no target could name it;
- stalk_seen_no_target: its stalk was in view, but no target named it (not published, or refused);
- no_shared_border: a target, not seen lying on the picked one, and their regions do not meet (the
  border test of pile_order.lying_on cannot see it: another region lies between them, or a gap);
- border_step_small: a target, not seen lying on it although their regions meet: the stereo step
  along the border stayed below pile_order.min_step_mm (or went the other way);
- stalk_over_it: none of its berries rested on the picked cluster, only its stalk lay over it (the
  world drapes a stalk over the clusters it crosses, and the stalk dropped); a target, not seen lying on it;
- seen_lying_on_it: a target seen lying on the picked one (resting on it or its stalk over it); the plan
  took the picked one first all the same (the upper one failed or was refused before, or every target
  carried one);
- picked_not_in_frame: no target of the last frame named the picked cluster (a retry of an older plan),
  so what perception said about the two cannot be read;
- moved_in_chain: it did not rest on the picked cluster; its berries moved in the re-settling (it
  rested on one that fell).

hidden, stalk_hidden and stalk_seen_no_target apply to the clusters whose stalk lay over the picked one too.

Ground truth (the world's "rests on", the renderer's labels) is used here only, never by the line.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grasp_fce_perception.pile_order import MIN_BORDER_PX, border_sides
from grasp_fce_robot_sim.world.world import MOVE_TOL

DAMAGE_CAUSES = ("hidden", "stalk_hidden", "stalk_seen_no_target", "no_shared_border", "border_step_small",
                 "stalk_over_it", "seen_lying_on_it", "picked_not_in_frame", "moved_in_chain")


@dataclass
class FrameRecord:
    """What one frame showed and what perception made of it, by world cluster id where the world is named."""

    visible_px: dict[int, int]              # world id -> pixels of it in the left image
    stalk_px: dict[int, int]                # world id -> pixels of its stalk there
    target_of: dict[int, int]               # world id -> the perception id of the (first) target naming it
    lying_on: dict[int, tuple[int, ...]]    # perception id -> perception ids seen lying on it
    region_of: dict[int, int]               # perception id -> its region's label in `labels`
    labels: np.ndarray                      # the pipeline's region label image
    band_px: int = 1                        # pile_order.band_mm in px: regions closer than this meet


def regions_meet(labels: np.ndarray, i: int, j: int, band_px: int) -> bool:
    """Whether regions i and j share a border as pile_order.lying_on asks: each has at least
    MIN_BORDER_PX pixels within `band_px` of the other (pile_order.border_sides)."""
    side_i, side_j = border_sides(labels == i, labels == j, band_px)
    return int(side_i.sum()) >= MIN_BORDER_PX and int(side_j.sum()) >= MIN_BORDER_PX


def damage_cause(fallen: int, picked: int, rested_on_picked: bool, berries_moved: bool, frame: FrameRecord | None,
                 min_visible_px: int, min_stalk_px: int) -> str:
    """The DAMAGE_CAUSES class of cluster `fallen`, which fell when world cluster `picked` was taken.
    `rested_on_picked`: the world's "rests on" before the pick; `berries_moved`: its berries moved in the
    re-settling (not only its stalk); `frame`: the last frame before it."""
    if not rested_on_picked and berries_moved:
        return "moved_in_chain"
    if frame is None:
        return "picked_not_in_frame"
    if frame.visible_px.get(fallen, 0) < min_visible_px:
        return "hidden"
    if frame.stalk_px.get(fallen, 0) <= min_stalk_px:
        return "stalk_hidden"
    upper = frame.target_of.get(fallen)
    if upper is None:
        return "stalk_seen_no_target"
    lower = frame.target_of.get(picked)
    if lower is None:
        return "picked_not_in_frame"
    if upper in frame.lying_on.get(lower, ()):
        return "seen_lying_on_it"
    if not rested_on_picked:
        return "stalk_over_it"
    ri, rj = frame.region_of.get(lower), frame.region_of.get(upper)
    if ri is None or rj is None or ri == rj or not regions_meet(frame.labels, ri, rj, frame.band_px):
        return "no_shared_border"
    return "border_step_small"


@dataclass
class DamageLedger:
    """Counts each fallen cluster once per batch (as BatchReport.damaged does), by its cause."""

    min_visible_px: int
    min_stalk_px: int
    frame: FrameRecord | None = None        # the last frame answered
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DAMAGE_CAUSES, 0))
    _seen: set[tuple[int, int]] = field(default_factory=set)

    def pick(self, batch_id: int, picked: int, rests_before: dict[int, set[int]], fell: set[int],
             berries_moved: set[int]) -> None:
        """World cluster `picked` was taken; `fell`: the clusters that fell (rested on it or moved),
        `berries_moved`: those of them whose berries moved (not only the stalk)."""
        for d in sorted(fell):
            if (batch_id, d) in self._seen:
                continue
            self._seen.add((batch_id, d))
            cause = damage_cause(d, picked, picked in rests_before.get(d, set()), d in berries_moved, self.frame,
                                 self.min_visible_px, self.min_stalk_px)
            self.counts[cause] += 1

    def watch(self, world: object, batch_id: int) -> object:
        """`world` with its remove (a successful pick) reporting to this ledger."""
        remove = world.remove

        def recording_remove(cluster_id: int) -> list[int]:
            rests = world.rests_on_map()
            berries = {c: cl.berry_centres.copy() for c, cl in world.clusters.items() if c != cluster_id}
            moved = remove(cluster_id)
            upper = {c for c, under in rests.items() if cluster_id in under}
            shifted = {c for c, b in berries.items()
                       if c in world.clusters and float(np.abs(world.clusters[c].berry_centres - b).max()) > MOVE_TOL}
            self.pick(batch_id, cluster_id, rests, upper | set(moved), shifted | upper)
            return moved

        world.remove = recording_remove
        return world

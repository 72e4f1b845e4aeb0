"""Target acceptance rules: stale, duplicate, unreachable, queued while moving, priority order."""

from __future__ import annotations

import math

import numpy as np

from grasp_fce_robot_sim.robot.grasp_outcome import PickResult
from grasp_fce_robot_sim.robot.target_queue import Target, TargetBatch, TargetQueue


def t(cid: int, prio: int, x: float = 0.0) -> Target:
    return Target(cid, prio, np.array([x, 0.0, 0.05]), 0.0)


def reach(target: Target) -> str | None:
    return "chain 2: K^2 > a^2 + b^2" if target.grasp_point[0] > 1.0 else None


def queue(batch: int = 3) -> TargetQueue:
    q = TargetQueue(reach)
    q.new_batch(batch)
    return q


def test_priority_order_and_attempts():
    q = queue()
    d = q.submit(TargetBatch(3, (t(5, 3), t(7, 1), t(2, 2))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [7, 2, 5] and not d.refused
    assert [q.next_target().cluster_id for _ in range(3)] == [7, 2, 5]
    assert q.next_target() is None


def test_stale_and_future_batches_refused():
    q = queue(3)
    d = q.submit(TargetBatch(2, (t(1, 1), t(2, 2))), robot_moving=False)
    assert [r.result for r in d.refused] == [PickResult.REFUSED_STALE] * 2
    assert "older than batch 3" in d.refused[0].detail
    d = q.submit(TargetBatch(4, (t(1, 1),)), robot_moving=False)
    assert d.refused[0].result == PickResult.REFUSED_STALE and "newer" in d.refused[0].detail
    assert q.plan == []
    d = q.submit(TargetBatch(0, (t(1, 1),)), robot_moving=False)     # unknown batch = current
    assert [x.cluster_id for x in d.accepted] == [1]


def test_duplicates_refused():
    q = queue()
    d = q.submit(TargetBatch(3, (t(4, 2), t(4, 1), t(6, 3))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [4, 6]
    assert d.accepted[0].priority == 1                          # the higher-priority entry is kept
    assert d.refused[0].result == PickResult.REFUSED_DUPLICATE
    q.next_target()                                             # cluster 4 attempted
    d = q.submit(TargetBatch(3, (t(4, 1), t(6, 2))), robot_moving=False)   # re-evaluation
    assert [x.cluster_id for x in d.accepted] == [6]
    assert d.refused[0].result == PickResult.REFUSED_DUPLICATE and "already had 1" in d.refused[0].detail


def test_unreachable_and_non_finite_refused():
    q = queue()
    bad = Target(9, 3, np.array([0.0, math.nan, 0.05]), 0.0)
    d = q.submit(TargetBatch(3, (t(1, 1, x=1.5), t(2, 2), bad)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [2]
    assert [(r.target.cluster_id, r.result) for r in d.refused] == [
        (1, PickResult.REFUSED_UNREACHABLE), (9, PickResult.REFUSED_UNREACHABLE)]
    assert "K^2" in d.refused[0].detail and "not finite" in d.refused[1].detail


def test_arrays_while_moving_are_queued_newest_wins():
    q = queue()
    q.submit(TargetBatch(3, (t(1, 1), t(2, 2))), robot_moving=False)
    assert q.next_target().cluster_id == 1
    d = q.submit(TargetBatch(3, (t(2, 1), t(3, 2))), robot_moving=True)
    assert d.queued and "queued" in d.message and q.plan[0].cluster_id == 2
    d = q.submit(TargetBatch(3, (t(3, 1), t(2, 2))), robot_moving=True)
    assert "replacing" in d.message
    d = q.take_pending()
    assert [x.cluster_id for x in d.accepted] == [3, 2]
    assert q.take_pending() is None


def test_new_batch_forgets():
    q = queue(3)
    q.submit(TargetBatch(3, (t(1, 1),)), robot_moving=False)
    q.next_target()
    q.new_batch(4)
    d = q.submit(TargetBatch(4, (t(1, 1),)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [1]

"""Target acceptance rules: stale, duplicate (id, grasp point, cluster, attempts, repeated failed pose),
unreachable, queued while moving, priority order, each refusal reported once per batch."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from grasp_fce_robot_sim.robot.grasp_outcome import PickResult
from grasp_fce_robot_sim.robot.target_queue import Target, TargetBatch, TargetQueue, pile_precedence


def t(cid: int, prio: int, x: float | None = None, y: float = 0.0, yaw: float = 0.0) -> Target:
    """Target of cluster cid; by default its grasp point lies 0.1 m * cid along x (apart from the others)."""
    return Target(cid, prio, np.array([0.1 * cid if x is None else x, y, 0.05]), yaw)


def reach(target: Target) -> str | None:
    return "chain 2: K^2 > a^2 + b^2" if target.grasp_point[0] > 1.0 else None


def queue(batch: int = 3, max_attempts: int = 1) -> TargetQueue:
    q = TargetQueue(reach, max_attempts, identify=lambda tg: round(tg.grasp_point[0] * 10) or None)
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
    assert d.refused[0].result == PickResult.REFUSED_DUPLICATE and "used up" in d.refused[0].detail
    # The next frame says the same: counted as a repeat, not reported again.
    d = q.submit(TargetBatch(3, (t(4, 1), t(6, 2))), robot_moving=False)
    assert not d.refused and d.repeats == 1 and "not repeated" in d.message


def test_same_grasp_point_under_two_ids_is_refused():
    """Issue 12: two targets at one grasp point (within the match tolerance) under two ids: one is taken."""
    q = queue()
    d = q.submit(TargetBatch(3, (t(1, 1, x=0.30), t(2, 2, x=0.31, y=0.01), t(3, 3, x=0.5))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [1, 3]
    assert [(r.target.cluster_id, r.result) for r in d.refused] == [(2, PickResult.REFUSED_DUPLICATE)]
    assert "same cluster as target 1" in d.refused[0].detail and "30 mm" in d.refused[0].detail
    # 40 mm apart on the same cluster's stalk (identify names one cluster): one taken, and the refusal
    # says why in plain words
    d = q.submit(TargetBatch(3, (t(7, 1, x=0.68), t(8, 2, x=0.72))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [7]
    assert "same cluster as another target of higher priority (both name the same world cluster)" in \
        d.refused[0].detail
    # 60 mm apart and on different clusters: both taken.
    d = q.submit(TargetBatch(3, (t(1, 1, x=0.10), t(2, 2, x=0.16))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [1, 2]
    # 15 mm apart but on two different clusters' stalks (identify tells them apart): both taken.
    d = q.submit(TargetBatch(3, (t(1, 1, x=0.14), t(2, 2, x=0.155))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [1, 2]
    # Without identification (a real robot), 15 mm apart is one grasp point.
    blind = TargetQueue(reach)
    blind.new_batch(3)
    d = blind.submit(TargetBatch(3, (t(1, 1, x=0.14), t(2, 2, x=0.155))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [1]


def test_retry_needs_another_pose_or_a_changed_pile():
    """A failed grasp is retried (up to max_attempts) from a later frame only at a pose that differs by more
    than retry_min_shift / retry_min_yaw, or at the same pose once a pick has changed the pile."""
    q = queue(max_attempts=3)
    q.submit(TargetBatch(3, (t(2, 1),)), robot_moving=False)
    first = q.next_target()
    q.failed(first)
    d = q.submit(TargetBatch(3, (t(2, 1, x=0.202),)), robot_moving=False)      # 2 mm away, same yaw
    assert not d.accepted and "repeats a failed one" in d.refused[0].detail
    d = q.submit(TargetBatch(3, (t(2, 1, x=0.202, yaw=0.5),)), robot_moving=False)   # yaw 29 deg off
    assert [x.cluster_id for x in d.accepted] == [2]
    q.failed(q.next_target())
    q.pile_changed(drop_plan=True)                               # a pick elsewhere changed the pile
    d = q.submit(TargetBatch(3, (t(2, 1),)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [2]             # the first pose again, on a new pile
    assert q.next_target().cluster_id == 2
    d = q.submit(TargetBatch(3, (t(2, 1, x=0.25),)), robot_moving=False)
    assert "3 attempt(s)" in d.refused[0].detail and "used up" in d.refused[0].detail


def test_cluster_identity_is_the_grasped_cluster_not_the_frame_id():
    """Perception numbers clusters per frame: a new id for an attempted cluster is still that cluster."""
    q = queue()
    q.submit(TargetBatch(3, (t(4, 1),)), robot_moving=False)
    q.next_target()
    renumbered = Target(1, 1, np.array([0.4, 0.0, 0.05]), 0.0)     # cluster 4's stalk, perception id 1
    d = q.submit(TargetBatch(3, (renumbered, t(5, 2))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [5]
    assert d.refused[0].target.cluster_id == 1 and d.refused[0].world_id == 4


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


def test_an_array_queued_during_a_pick_is_checked_for_staleness_when_applied():
    """An array that arrived while the robot moved may answer a frame from before that pick's change
    (seen under load: the robot then refused its target of the sorted cluster as a duplicate). When the
    pick ends it is checked again by the caller's stale rule: refused as REFUSED_STALE, nothing
    applied; an array the rule lets through is applied as before."""
    q = queue()
    q.submit(TargetBatch(3, (t(1, 1),)), robot_moving=False)
    assert q.next_target().cluster_id == 1
    q.submit(TargetBatch(3, (t(1, 1), t(2, 2)), stamp_ns=100), robot_moving=True)
    d = q.take_pending(lambda b: "answers an older frame" if b.stamp_ns < 200 else None)
    assert [r.result for r in d.refused] == [PickResult.REFUSED_STALE] * 2 and not d.accepted
    assert "older frame" in d.message and q.next_target() is None
    q.submit(TargetBatch(3, (t(2, 1),), stamp_ns=300), robot_moving=True)
    d = q.take_pending(lambda b: "answers an older frame" if b.stamp_ns < 200 else None)
    assert [x.cluster_id for x in d.accepted] == [2] and not d.refused


def test_new_batch_forgets():
    q = queue(3)
    q.submit(TargetBatch(3, (t(1, 1),)), robot_moving=False)
    q.next_target()
    q.new_batch(4)
    d = q.submit(TargetBatch(4, (t(1, 1),)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [1]


def alt(target: Target, *poses: tuple[float, float, float]) -> Target:
    """`target` with alternative poses (x, y, yaw) at its z, best first."""
    return Target(target.cluster_id, target.priority, target.grasp_point, target.grasp_yaw,
                  alternatives=tuple((np.array([x, y, target.grasp_point[2]]), yaw, 1.0) for x, y, yaw in poses))


def test_a_failed_grasp_is_retried_at_its_first_distinct_alternative_after_the_frames_other_targets():
    """Right after a failure the cluster's first alternative that differs from the failed pose by more than
    the thresholds joins the end of the plan; one within 5 mm and 10 deg of the failed pose is skipped."""
    q = queue(max_attempts=3)
    first = alt(t(2, 1), (0.203, 0.0, 0.05), (0.212, 0.0, 0.0), (0.2, 0.0, 0.6))
    q.submit(TargetBatch(3, (first, t(3, 2))), robot_moving=False)
    taken = q.next_target()
    retry = q.failed(taken)
    assert retry is not None and retry.cluster_id == 2
    assert np.allclose(retry.grasp_point, [0.212, 0.0, 0.05]) and retry.grasp_yaw == 0.0     # 12 mm on
    assert np.linalg.norm(retry.grasp_point - taken.grasp_point) > q.retry_min_shift
    assert [x.cluster_id for x in q.remaining()] == [3, 2]           # the frame's other target first
    assert q.next_target().cluster_id == 3
    again = q.next_target()
    assert again is retry and q.attempts[q.key(again)] == 2          # counted on the same cluster
    third = q.failed(again)                                          # next: the yaw alternative (34 deg)
    assert third is not None and math.isclose(third.grasp_yaw, 0.6) and np.allclose(third.grasp_point[:2], [0.2, 0])
    q.next_target()
    assert q.failed(third) is None                                   # 3 of 3 attempts used


def test_a_later_frame_repeating_the_failed_pose_is_taken_at_an_alternative():
    """The next frame offers the failed pose again on an unchanged pile: the target is accepted at its first
    alternative that differs from every failed pose; without one it is refused as a repeat."""
    q = queue(max_attempts=3)
    q.submit(TargetBatch(3, (t(2, 1),)), robot_moving=False)
    q.failed(q.next_target())
    q.plan.clear()
    d = q.submit(TargetBatch(3, (alt(t(2, 1), (0.201, 0.0, 0.0), (0.2, 0.02, 0.0)),)), robot_moving=False)
    assert len(d.accepted) == 1 and np.allclose(d.accepted[0].grasp_point, [0.2, 0.02, 0.05])
    assert d.accepted[0].origin_point is not None
    q2 = queue(max_attempts=3)
    q2.submit(TargetBatch(3, (t(2, 1),)), robot_moving=False)
    q2.failed(q2.next_target())
    d = q2.submit(TargetBatch(3, (alt(t(2, 1), (0.201, 0.0, 0.0)),)), robot_moving=False)
    assert not d.accepted and "no published alternative differs" in d.refused[0].detail
    off = TargetQueue(reach, 3, identify=lambda tg: round(tg.grasp_point[0] * 10) or None, use_alternatives=False)
    off.new_batch(3)
    off.submit(TargetBatch(3, (alt(t(2, 1), (0.2, 0.02, 0.0)),)), robot_moving=False)
    assert off.failed(off.next_target()) is None and not off.remaining()


def test_after_a_finger_collision_a_retry_on_the_same_pile_moves_the_point_whatever_its_yaw():
    """FAILED_FINGER_COLLISION: turning the jaw about the same point sweeps the berry it hit again, so on the
    unchanged pile alternatives within collision_retry_min_shift are skipped at any yaw (here a 34 deg turn
    and an 8 mm shift) and the first one 12 mm away is taken; a later frame offering the collided point at
    another yaw is refused, naming the rule; once a pick changed the pile that point may be tried again."""
    q = TargetQueue(reach, 4, identify=lambda tg: round(tg.grasp_point[0] * 10) or None,
                    collision_retry_min_shift=0.010)
    q.new_batch(3)
    first = alt(t(2, 1), (0.2, 0.0, 0.6), (0.208, 0.0, 0.0), (0.212, 0.0, 0.3))
    q.submit(TargetBatch(3, (first,)), robot_moving=False)
    retry = q.failed(q.next_target(), collision=True)
    assert retry is not None and np.allclose(retry.grasp_point[:2], [0.212, 0.0]) and math.isclose(retry.grasp_yaw, 0.3)
    q.plan.clear()
    d = q.submit(TargetBatch(3, (alt(t(2, 1, yaw=0.7), (0.2, 0.004, 0.2)),)), robot_moving=False)
    assert not d.accepted and "hit a neighbour's berry, at any yaw" in d.refused[0].detail
    plain = queue(max_attempts=4)                                   # any other failure: the yaw turn is a retry
    plain.submit(TargetBatch(3, (first,)), robot_moving=False)
    other = plain.failed(plain.next_target())
    assert other is not None and math.isclose(other.grasp_yaw, 0.6) and np.allclose(other.grasp_point[:2], [0.2, 0])
    q.pile_changed(drop_plan=True)
    d = q.submit(TargetBatch(3, (t(2, 1, yaw=0.7),)), robot_moving=False)
    assert len(d.accepted) == 1 and np.allclose(d.accepted[0].grasp_point[:2], [0.2, 0.0])


def test_same_pose_after_a_pile_change_or_its_alternative():
    """After a pick changed the pile the failed pose itself is accepted again (default); with
    same_pose_after_change False its alternative is taken instead."""
    for same, expect in ((True, [0.2, 0.0]), (False, [0.2, 0.02])):
        q = TargetQueue(reach, 3, identify=lambda tg: round(tg.grasp_point[0] * 10) or None,
                        same_pose_after_change=same)
        q.new_batch(3)
        q.submit(TargetBatch(3, (t(2, 1),)), robot_moving=False)
        q.failed(q.next_target())
        q.pile_changed(drop_plan=True)
        d = q.submit(TargetBatch(3, (alt(t(2, 1), (0.2, 0.02, 0.0)),)), robot_moving=False)
        assert np.allclose(d.accepted[0].grasp_point[:2], expect)


def test_a_pinned_cluster_is_not_retried_on_the_same_pile_at_any_pose():
    """FAILED_PINNED does not depend on the pose: no alternative joins the plan, a later frame on the same pile
    is refused ('pinned'), and once a pick changed the pile the cluster is accepted again."""
    q = queue(max_attempts=3)
    q.submit(TargetBatch(3, (alt(t(2, 1), (0.2, 0.02, 0.0)),)), robot_moving=False)
    assert q.failed(q.next_target(), any_pose=True) is None and not q.remaining()
    d = q.submit(TargetBatch(3, (alt(t(2, 1, y=0.03), (0.2, 0.05, 0.0)),)), robot_moving=False)
    assert not d.accepted and "pinned" in d.refused[0].detail
    q.pile_changed(drop_plan=True)
    d = q.submit(TargetBatch(3, (t(2, 1),)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [2]


def test_a_pinned_cluster_seen_with_the_same_area_after_a_pick_goes_only_when_nothing_else_can():
    """pinned_retry_area_change: after a pick elsewhere, a pinned cluster whose visible area is within the
    share of that at the failure is refused ('pinned', with both areas) while another target of the frame
    can go, and accepted when none can; a larger or smaller area, an unknown area (0) or the rule off (0.0)
    retries it at once, and a new pinned failure records the new area."""
    from dataclasses import replace

    def pinned_at(area: int, limit: float) -> TargetQueue:
        q = TargetQueue(reach, 5, identify=lambda tg: round(tg.grasp_point[0] * 10) or None,
                        pinned_retry_area_change=limit)
        q.new_batch(3)
        q.submit(TargetBatch(3, (replace(t(2, 1), visible_area_px=area),)), robot_moving=False)
        q.failed(q.next_target(), any_pose=True)
        q.pile_changed(drop_plan=True)
        return q

    def ids(q: TargetQueue, area: int, *others: Target) -> list[int]:
        d = q.submit(TargetBatch(3, (replace(t(2, 1), visible_area_px=area), *others)), robot_moving=False)
        return [x.cluster_id for x in d.accepted]

    q = pinned_at(20000, 0.01)
    d = q.submit(TargetBatch(3, (replace(t(2, 1), visible_area_px=20150), t(4, 2))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [4] and "pinned" in d.refused[0].detail
    assert "20150 px" in d.refused[0].detail and "20000 px" in d.refused[0].detail
    assert ids(pinned_at(20000, 0.01), 20150) == [2]                      # nothing else can go
    assert ids(pinned_at(20000, 0.01), 20150, t(12, 2)) == [2]            # the other one is out of reach
    for area, limit in ((20300, 0.01), (19700, 0.01), (0, 0.01), (20000, 0.0)):
        assert ids(pinned_at(20000, limit), area, t(4, 2)) == [2, 4], (area, limit)
    assert ids(pinned_at(0, 0.01), 20000, t(4, 2)) == [2, 4]
    q = pinned_at(20000, 0.01)                          # retried at a larger area, pinned there again
    q.submit(TargetBatch(3, (replace(t(2, 1), visible_area_px=24000),)), robot_moving=False)
    q.failed(q.next_target(), any_pose=True)
    q.pile_changed(drop_plan=True)
    d = q.submit(TargetBatch(3, (replace(t(2, 1), visible_area_px=24100), t(4, 2))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [4] and "24000 px" in d.refused[0].detail


def test_fresh_first_order_and_deferred_predicted_failures():
    """fresh_first: clusters that failed in this batch go after the others (each group in priority order);
    defer_below_score: targets the planner predicts to miss a margin go last; an unknown score is not deferred."""
    q = TargetQueue(reach, 3, identify=lambda tg: round(tg.grasp_point[0] * 10) or None, order="fresh_first")
    q.new_batch(3)
    q.submit(TargetBatch(3, (t(2, 1),)), robot_moving=False)
    q.failed(q.next_target())
    q.pile_changed(drop_plan=True)
    d = q.submit(TargetBatch(3, (t(2, 1), t(3, 2), t(4, 3))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [3, 4, 2]
    p = TargetQueue(reach, 3, defer_below_score=-5.0)
    p.new_batch(3)
    doomed = Target(1, 1, np.array([0.1, 0.0, 0.05]), 0.0, plan_score=-8.0)
    tight = Target(2, 2, np.array([0.2, 0.0, 0.05]), 0.0, plan_score=-2.0)
    unknown = Target(3, 3, np.array([0.3, 0.0, 0.05]), 0.0)
    d = p.submit(TargetBatch(3, (doomed, tight, unknown)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [2, 3, 1]


def test_a_late_answer_for_a_sorted_cluster_is_refused_not_attempted():
    """An array that answers an older frame names clusters that are gone: a target whose grasp point
    names no present cluster where a grasp sorted one in this batch is refused, once."""
    present = {1, 2}
    q = TargetQueue(reach, 2, identify=lambda tg: (round(tg.grasp_point[0] * 10) or None)
                    if round(tg.grasp_point[0] * 10) in present else None)
    q.new_batch(3)
    q.submit(TargetBatch(3, (t(1, 1), t(2, 2))), robot_moving=False)
    first = q.next_target()
    q.succeeded(first)
    present.discard(first.cluster_id)
    q.pile_changed(drop_plan=False)
    late = q.submit(TargetBatch(3, (t(1, 1), t(2, 2))), robot_moving=False)
    assert [x.cluster_id for x in late.accepted] == [2]
    assert [(r.target.cluster_id, r.result) for r in late.refused] == [(1, PickResult.REFUSED_DUPLICATE)]
    assert "sorted" in late.refused[0].detail
    # a cluster that is still there at that point (one lying below, say) is not refused
    present.add(1)
    again = q.submit(TargetBatch(3, (t(1, 1),)), robot_moving=False)
    assert [x.cluster_id for x in again.accepted] == [1]


def test_a_pose_that_failed_for_the_clusters_own_stalk_is_not_repeated_after_a_pile_change():
    """FAILED_STALK_TOO_SHORT / TOO_LOW depend on the cluster alone: after a pick elsewhere the same pose is
    not tried again (an alternative is), while a collision's pose is (the neighbour may be gone)."""
    q = TargetQueue(reach, 3, identify=lambda tg: round(tg.grasp_point[0] * 10) or None, use_alternatives=False)
    q.new_batch(3)
    q.submit(TargetBatch(3, (t(1, 1), t(2, 2), t(5, 3))), robot_moving=False)
    q.failed(q.next_target(), own_geometry=True)                 # cluster 1: stalk too short at this pose
    q.failed(q.next_target())                                   # cluster 2: a finger collision
    q.succeeded(q.next_target())                                # cluster 5 sorted: the pile changed
    q.pile_changed(drop_plan=True)
    d = q.submit(TargetBatch(3, (t(1, 1), t(2, 2))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [2]
    assert d.refused[0].target.cluster_id == 1 and "own stalk" in d.refused[0].detail
    # with an alternative pose published, cluster 1 is taken at it
    alt = Target(1, 1, np.array([0.1, 0.02, 0.05]), 0.0, alternatives=((np.array([0.1, 0.02, 0.05]), 0.0, 1.0),))
    q2 = TargetQueue(reach, 3, identify=lambda tg: round(tg.grasp_point[0] * 10) or None)
    q2.new_batch(3)
    q2.submit(TargetBatch(3, (t(1, 1), t(5, 2))), robot_moving=False)
    q2.failed(q2.next_target(), own_geometry=True)
    q2.pile_changed(drop_plan=True)
    offered = Target(1, 1, np.array([0.1, 0.0, 0.05]), 0.0, alternatives=alt.alternatives)
    d = q2.submit(TargetBatch(3, (offered,)), robot_moving=False)
    assert len(d.accepted) == 1 and abs(d.accepted[0].grasp_point[1] - 0.02) < 1e-9


def test_one_grasp_at_a_pose_the_planner_predicts_to_fail_then_only_acceptable_alternatives():
    """predicted_failure_attempts 1: a cluster gets one grasp at a pose whose planner score is negative; after
    it fails, its alternatives that are also predicted failures are skipped, one that keeps the margins is
    tried, and a later frame offering a predicted failure again is refused with the reason (not attempted)."""
    q = TargetQueue(reach, 3, identify=lambda tg: 1, predicted_failure_attempts=1, predicted_failure_below=0.0)
    q.new_batch(3)
    alts = ((np.array([0.12, 0.0, 0.05]), 0.3, -2.0),      # predicted to fail: skipped
            (np.array([0.14, 0.0, 0.05]), 0.6, 1.5))       # keeps every margin: the retry
    doomed = Target(1, 1, np.array([0.1, 0.0, 0.05]), 0.0, plan_score=-2.0, alternatives=alts)
    d = q.submit(TargetBatch(3, (doomed,)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [1]
    first = q.next_target()
    assert first.plan_score == -2.0
    retry = q.failed(first)
    assert retry is not None and retry.plan_score == 1.5 and retry.grasp_point[0] == 0.14
    assert q.next_target() is retry
    q.failed(retry)
    # the next frame offers the cluster at another predicted-failure pose: refused, once, with the reason
    again = Target(1, 1, np.array([0.2, 0.0, 0.05]), 0.5, plan_score=-3.0)
    d = q.submit(TargetBatch(3, (again,)), robot_moving=False)
    assert d.accepted == [] and len(d.refused) == 1 and "predicts the pose to fail" in d.refused[0].detail
    assert q.next_target() is None
    # without the limit (None) the same pose is taken
    free = TargetQueue(reach, 3, identify=lambda tg: 1)
    free.new_batch(3)
    free.submit(TargetBatch(3, (doomed,)), robot_moving=False)
    free.failed(free.next_target())
    assert free.next_target().plan_score == -2.0          # its first alternative, predicted to fail too


def test_no_grasp_at_a_pose_predicted_to_fail_by_more_than_the_margin():
    """predicted_failure_attempts 0 with a 5 mm margin (the default): a pose scored below -5 mm is refused once,
    with its score, and never grasped; one scored -4 mm (within the margin) and one that keeps every margin
    are taken, and so is the refused cluster once a later frame offers it at a pose above the limit."""
    q = TargetQueue(reach, 3, identify=lambda tg: round(tg.grasp_point[0] * 10), predicted_failure_attempts=0,
                    predicted_failure_below=5.0)
    q.new_batch(4)
    doomed = Target(1, 1, np.array([0.1, 0.0, 0.05]), 0.0, plan_score=-6.1)
    close = Target(2, 2, np.array([0.2, 0.0, 0.05]), 0.0, plan_score=-4.0)
    fine = Target(3, 3, np.array([0.3, 0.0, 0.05]), 0.0, plan_score=2.0)
    d = q.submit(TargetBatch(4, (doomed, close, fine)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [2, 3]
    assert len(d.refused) == 1 and d.refused[0].target.cluster_id == 1
    assert "-6.1 mm, below -5.0 mm" in d.refused[0].detail and "not grasped" in d.refused[0].detail
    d = q.submit(TargetBatch(4, (doomed,)), robot_moving=False)
    assert d.accepted == [] and d.refused == [] and d.repeats == 1      # refused again, not logged again
    d = q.submit(TargetBatch(4, (replace(doomed, plan_score=0.5),)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [1]


def test_an_attempt_counts_for_the_cluster_the_grasp_closed_on():
    """An alternative pose can land on another cluster than its target names (the judge matches the grasp
    point used): the attempt is moved to that cluster, so neither gets more than max_attempts grasps
    (the ledger counted 4 of 3 on the default run before)."""
    q = TargetQueue(reach, 2, identify=lambda tg: round(tg.grasp_point[0] * 10) or None)
    q.new_batch(3)
    q.submit(TargetBatch(3, (t(2, 1), t(1, 2))), robot_moving=False)
    first = q.next_target()                       # names cluster 2 ...
    q.judged(first, 1)                            # ... but the fingers closed on cluster 1
    assert q.attempts.get(("world", 2), 0) == 0 and q.attempts[("world", 1)] == 1
    second = q.next_target()                      # cluster 1's own target: its second and last attempt
    assert second.cluster_id == 1 and q.attempts[("world", 1)] == 2
    q.judged(second, 1)                           # the same cluster: nothing moves
    assert q.attempts[("world", 1)] == 2
    d = q.submit(TargetBatch(3, (t(1, 1), t(2, 2))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [2]        # cluster 1 is used up, cluster 2 is not
    q.judged(t(2, 1), 0)                          # a grasp on no cluster moves nothing
    assert q.attempts.get(("world", 2), 0) == 0


def test_an_alternative_that_lands_on_a_used_up_cluster_is_skipped():
    """A retry pose of cluster 2 whose point lies on cluster 1's stalk is not taken once cluster 1 has had its
    grasps; the next alternative, on cluster 2 itself, is."""
    q = TargetQueue(reach, 2, identify=lambda tg: round(tg.grasp_point[0] * 10) or None)
    q.new_batch(3)
    alts = ((np.array([0.1, 0.05, 0.05]), 0.4, 1.0),      # names cluster 1
            (np.array([0.2, 0.05, 0.05]), 0.4, 1.0))      # cluster 2 again
    two = Target(2, 1, np.array([0.2, 0.0, 0.05]), 0.0, alternatives=alts)
    q.submit(TargetBatch(3, (t(1, 1),)), robot_moving=False)
    for _ in range(2):
        one = q.next_target()
        q.judged(one, 1)
        q.failed(one)
        q.pile_changed(drop_plan=False)
        q.submit(TargetBatch(3, (t(1, 1),)), robot_moving=False)
    assert q.attempts[("world", 1)] == 2 and q.next_target() is None
    q.submit(TargetBatch(3, (two,)), robot_moving=False)
    first = q.next_target()
    q.judged(first, 2)
    retry = q.failed(first)
    assert retry is not None and retry.grasp_point[0] == 0.2 and retry.grasp_point[1] == 0.05


def test_a_grasp_that_closed_on_no_stalk_is_not_repeated_there_on_the_same_pile():
    """cycle.empty_grasp_radius: a phantom stalk (no world cluster, renumbered in every frame) is not grasped
    again within the radius of an empty grasp until a pick changes the pile; elsewhere grasps go on."""
    q = TargetQueue(reach, 3, identify=lambda tg: None, empty_grasp_radius=0.015)
    q.new_batch(3)
    q.submit(TargetBatch(3, (t(1, 1, x=0.20), t(2, 2, x=0.50))), robot_moving=False)
    first = q.next_target()
    assert first.cluster_id == 1
    assert q.failed(first, empty=True) is None                 # no alternative queued for an empty grasp
    # the next frame numbers the phantom 4 and puts it 10 mm away: refused once, with the reason
    d = q.submit(TargetBatch(3, (t(4, 1, x=0.21), t(5, 2, x=0.50))), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [5]
    assert d.refused[0].result == PickResult.REFUSED_DUPLICATE and "closed on no stalk" in d.refused[0].detail
    # 20 mm away is another place
    d = q.submit(TargetBatch(3, (t(6, 1, x=0.22),)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [6]
    # after a pick changed the pile the spot may be tried again
    q.pile_changed(drop_plan=True)
    d = q.submit(TargetBatch(3, (t(7, 1, x=0.20),)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [7]
    # radius 0 (off): the same spot is taken again at once
    q0 = TargetQueue(reach, 3, identify=lambda tg: None)
    q0.new_batch(3)
    q0.submit(TargetBatch(3, (t(1, 1, x=0.20),)), robot_moving=False)
    q0.failed(q0.next_target(), empty=True)
    d = q0.submit(TargetBatch(3, (t(4, 1, x=0.20),)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [4]


def test_pile_order_takes_the_clusters_lying_on_a_target_first():
    """cycle.pile_order: 1 is ranked first but 3 lies on it, and 4 lies on 3: 4, 3, then 1; 2 keeps its
    place among the free ones. Off: the evaluator's order. A target lying on one that is not in the
    plan (refused, or another frame's) holds nothing up, and a loop falls back to the plan's order."""
    on = {1: (3,), 3: (4,), 2: (9,)}
    batch = TargetBatch(3, tuple(replace(t(c, p), lying_on=on.get(c, ())) for c, p in ((1, 1), (2, 2), (3, 3), (4, 4))))
    q = TargetQueue(reach, 1, identify=lambda tg: round(tg.grasp_point[0] * 10) or None, pile_order=True)
    q.new_batch(3)
    assert [x.cluster_id for x in q.submit(batch, robot_moving=False).accepted] == [2, 4, 3, 1]
    assert [q.next_target().cluster_id for _ in range(4)] == [2, 4, 3, 1]
    off = queue()
    assert [x.cluster_id for x in off.submit(batch, robot_moving=False).accepted] == [1, 2, 3, 4]
    loop = (replace(t(1, 1), lying_on=(2,)), replace(t(2, 2), lying_on=(1,)))
    assert [x.cluster_id for x in pile_precedence(loop)] == [1, 2]


def test_pile_order_unpublished_takes_the_targets_nothing_lies_on_first():
    """cycle.pile_order_unpublished: 1 is ranked first but an unpublished region (a cluster seen without a
    visible stalk) lies on it: 2 and 3 go first, then 1. Every target carrying one: the plan's order.
    The published relation still decides first: 4 lies on 3, so 4 goes before 3. Off: as pile_order alone."""
    plan = (replace(t(1, 1), unpublished_on=1), t(2, 2), replace(t(3, 3), lying_on=(4,)), t(4, 4))
    assert [x.cluster_id for x in pile_precedence(plan, unpublished_last=True)] == [2, 4, 3, 1]
    assert [x.cluster_id for x in pile_precedence(plan)] == [1, 2, 4, 3]
    every = tuple(replace(t(c, c), unpublished_on=2) for c in (1, 2, 3))
    assert [x.cluster_id for x in pile_precedence(every, unpublished_last=True)] == [1, 2, 3]
    q = TargetQueue(reach, 1, identify=lambda tg: None, pile_order=True, pile_order_unpublished=True)
    q.new_batch(3)
    assert [x.cluster_id for x in q.submit(TargetBatch(3, plan), robot_moving=False).accepted] == [2, 4, 3, 1]


def test_pile_order_a_retry_still_goes_before_the_target_it_lies_on():
    """cycle.pile_order: 3 lies on 1, so the plan is 2, 3, 1; 3 fails and its retry at an alternative
    pose goes before 1 (taking 1 first would drop 3), not to the end of the plan."""
    plan = (replace(t(1, 1), lying_on=(3,)), t(2, 2), alt(t(3, 3), (0.3, 0.02, 0.0)))
    q = TargetQueue(reach, 3, identify=lambda tg: round(tg.grasp_point[0] * 10) or None, pile_order=True)
    q.new_batch(3)
    assert [x.cluster_id for x in q.submit(TargetBatch(3, plan), robot_moving=False).accepted] == [2, 3, 1]
    assert [q.next_target().cluster_id for _ in range(2)] == [2, 3]
    retry = q.failed(replace(plan[2], priority=3))
    assert retry is not None and np.allclose(retry.grasp_point[:2], [0.3, 0.02])
    assert [(x.cluster_id, round(float(x.grasp_point[1]), 3)) for x in q.remaining()] == [(3, 0.02), (1, 0.0)]


def test_the_shipped_config_tries_a_pose_missing_a_margin_after_the_frames_others():
    """config/robot.yaml defers targets whose planner score is below 0 (no pose kept every margin) behind
    the frame's others, whatever their rank; a score of exactly 0 or an unknown one is not deferred
    (docs/robot.md, "Predicted failures")."""
    from pathlib import Path

    from grasp_fce_robot_sim.robot.robot_config import load_robot_config
    from grasp_fce_robot_sim.robot.sorting_line import queue_settings

    root = Path(__file__).resolve().parents[3]
    cycle = load_robot_config(root / "config" / "gripper.yaml", root / "config" / "robot.yaml").cycle
    q = TargetQueue(reach, 3)
    q.configure(**queue_settings(cycle))
    q.new_batch(3)
    tight = Target(1, 1, np.array([0.1, 0.0, 0.05]), 0.0, plan_score=-2.0)
    edge = Target(2, 2, np.array([0.2, 0.0, 0.05]), 0.0, plan_score=0.0)
    roomy = Target(3, 3, np.array([0.3, 0.0, 0.05]), 0.0, plan_score=7.0)
    unknown = Target(4, 4, np.array([0.4, 0.0, 0.05]), 0.0)
    d = q.submit(TargetBatch(3, (tight, edge, roomy, unknown)), robot_moving=False)
    assert [x.cluster_id for x in d.accepted] == [2, 3, 4, 1]

"""The closed loop in SortingLine (pure), its counts (BatchReport) and the closed-loop ceiling."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from fake_world import FakeWorld, blob, targets_for, three_clusters

from grasp_fce_robot_sim.robot.batch_report import (
    LEFT_REASONS,
    BatchLedger,
    BatchReport,
    aggregate,
    failed_grasps_text,
    score_band,
)
from grasp_fce_robot_sim.robot.closed_loop_ceiling import oracle_targets, run_ceiling, run_line
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult, evaluate_grasp
from grasp_fce_robot_sim.robot.robot_config import RobotConfig
from grasp_fce_robot_sim.robot.sorting_line import PickReport
from grasp_fce_robot_sim.robot.target_queue import Target, TargetBatch


def cfg(**cycle) -> RobotConfig:
    base = RobotConfig()
    return replace(base, cycle=replace(base.cycle, batches=1, **cycle))


def test_closed_loop_takes_the_best_of_the_newest_frame_and_reports_every_count():
    frames = []

    def answer(req, line):
        frames.append(sorted(req.world.clusters))
        return targets_for(req.world, sorted(req.world.clusters, reverse=True))
    line = run_line(cfg(), three_clusters, answer, latency=0.3)
    picks = [e for e in line.reports]
    assert frames == [[1, 2, 3], [1, 2], [1]]                      # one frame per pick, the pile as it now is
    r = picks[0]
    assert (r.on_belt, r.sorted, r.attempts, r.refused, r.left_on_belt, r.damaged) == (3, 3, 3, 0, 0, 0)
    assert r.eq37_checked == 3 and r.eq37_held == 3                 # 0.3 s against a 2.42 s window
    # Line time: transport 1.0 + the first evaluation's 0.3 s (the robot waited) + 3 picks + resume 0.5.
    cycles = r.pick_cycle_total
    assert r.line_time == pytest.approx(1.0 + 0.3 + cycles + 0.5, abs=0.05)


def test_a_late_evaluation_is_charged_as_robot_wait_and_fails_eq37():
    """3 s of latency: Eq 37 fails for every frame (window 2.42 s); the idle robot's wait is what its own
    motion since the frame did not cover: all 3 s for the first frame, 3 s - window for the later ones."""
    line = run_line(cfg(), three_clusters, lambda req, ln: targets_for(req.world, sorted(req.world.clusters)),
                    latency=3.0)
    r = line.reports[0]
    checks = line.completed[0].eq37
    assert r.eq37_checked == 3 and r.eq37_held == 0 and all(c.t_eval == pytest.approx(3.0, abs=0.02) for c in checks)
    assert all(2.0 < c.window < 3.0 for c in checks)
    expected = 3.0 + sum(3.0 - c.window for c in checks[1:])
    assert line.completed[0].robot_wait == pytest.approx(expected, abs=0.05)


def test_per_batch_budget_ends_the_batch_and_names_the_reason():
    line = run_line(cfg(max_picks_per_batch=1), three_clusters,
                    lambda req, ln: targets_for(req.world, sorted(req.world.clusters)))
    r = line.reports[0]
    assert r.sorted == 1 and r.left["budget_spent"] == 2 and "budget spent" in r.resume_reason


def test_batch_report_round_trip_and_totals():
    r = BatchReport(4, 6, 3, 1, 5, 2, {"attempts_used": 1, "never_seen": 2}, ("cluster 2: attempts used up",),
                    4, 3, 20.0, 60.0, "no acceptable target left",
                    {2: "attempts_used", 5: "never_seen", 7: "never_seen"})
    back = BatchReport.from_values(r.to_values())
    assert back.left == {k: r.left.get(k, 0) for k in LEFT_REASONS} and back.sorted == 3 and back.line_time == 60.0
    assert back.left_detail == r.left_detail and back.left_ids == {2: "attempts_used", 5: "never_seen", 7: "never_seen"}
    with pytest.raises(ValueError, match="sorted"):
        BatchReport.from_values({k: v for k, v in r.to_values().items() if k != "sorted"})
    with pytest.raises(ValueError, match=r"left_clusters.*'5:lost'"):
        BatchReport.from_values(r.to_values() | {"left_clusters": "2:attempts_used,5:lost"})
    t = aggregate([r, back])
    assert (t["on_belt"], t["sorted"], t["attempts"], t["refused"]) == (12, 6, 10, 4)
    assert t["eq37_held"] == pytest.approx(6 / 8) and t["pick_cycle_s"] == pytest.approx(40.0 / 10)
    assert t["sorted_per_min"] == pytest.approx(6 / 2.0) and t["left_on_belt"]["never_seen"] == 4


def pile(batch_id: int) -> FakeWorld:
    """Cluster 2 lies on cluster 1, its berries right above 1's stalk end B: 1 is pinned until 2 is gone."""
    low = blob(1, (0.10, 0.0, 0.012))
    # 5 mm past B (away from the jaw): on B's shoulder, out of the fingers' way (5 mm towards A, the grasp
    # failed by finger collision, and this pile tested no pinned grasp; the grasp counts showed it)
    up = blob(2, (low.stalk_b[0] + 0.005, 0.0, 0.034), stalk=((0.35, 0.0, 0.06), (0.30, 0.0, 0.05)))
    return FakeWorld([low, up], rests_on={2: {1}}, batch_id=batch_id)


def test_oracle_offers_only_successful_picks_safest_first():
    w = pile(1)
    c = cfg()
    batch = oracle_targets(w, c, np.array([0.0, 0.0, 0.45]))
    ids = [t.cluster_id for t in batch.targets]
    for t in batch.targets:
        assert evaluate_grasp(w, t.cluster_id, t.grasp_point, t.grasp_yaw, c.gripper, c.outcome).success
    assert 1 not in ids                                          # pinned now: not offered


def test_ceiling_sorts_the_pinned_pile_completely_and_never_fails():
    reports = run_ceiling(cfg(), pile)
    r = reports[0]
    assert (r.on_belt, r.sorted, r.attempts) == (2, 2, 2)


def test_a_ceiling_that_may_offer_only_some_clusters_loses_the_one_pinned_under_a_hidden_one():
    """offer(world) hides the upper cluster (its stalk unseen, say): the lower one stays pinned under it,
    so this ceiling sorts nothing; hiding the lower one sorts the upper one only."""
    hidden_upper = run_ceiling(cfg(), pile, offer=lambda w: set(w.clusters) - {2})[0]
    assert (hidden_upper.sorted, hidden_upper.attempts) == (0, 0)
    assert hidden_upper.left_ids == {1: "never_seen", 2: "never_seen"}
    hidden_lower = run_ceiling(cfg(), pile, offer=lambda w: set(w.clusters) - {1})[0]
    assert (hidden_lower.sorted, hidden_lower.left_ids) == (1, {1: "never_seen"})


def test_closed_loop_retries_a_pinned_cluster_once_the_pile_changed():
    """Ranked lower-first every frame: the lower fails (pinned), the upper is picked, the lower succeeds
    from the next frame at the same pose (the pile changed); open loop leaves it."""
    def lower_first(req, line):
        return targets_for(req.world, sorted(req.world.clusters))
    closed = run_line(cfg(), pile, lower_first)
    opened = run_line(cfg(reevaluate_after_each_pick=False), pile, lower_first)
    assert closed.reports[0].sorted == 2 and closed.reports[0].attempts == 3
    assert closed.reports[0].grasps == {"FAILED_PINNED": 1, "SUCCESS": 2}     # the grasps by outcome
    assert "(failed: pinned 1)" in closed.reports[0].summary()
    assert opened.reports[0].sorted == 1 and opened.reports[0].left_on_belt == 1


def test_refusals_are_reported_once_per_batch():
    """A frame after every pick repeats a refused target (unreachable tray point): one report, one count."""
    events = []

    def answer(req, line):
        b = targets_for(req.world, sorted(req.world.clusters))
        far = Target(9, 9, np.array([0.0, -0.5, 0.05]), 0.0)
        events.extend(line.events)
        return TargetBatch(b.batch_id, (*b.targets, far))
    line = run_line(cfg(), three_clusters, answer)
    assert line.reports[0].refused == 1 and line.reports[0].sorted == 3
    assert PickResult.REFUSED_UNREACHABLE.name
    assert not any(isinstance(e, PickReport) and e.result == PickResult.REFUSED_DUPLICATE for e in events)


def test_grasps_are_counted_by_outcome_carried_and_summed():
    """The batch report counts the grasps by outcome (the result named, else SUCCESS or the failure text's
    prefix), carries them through /diagnostics key-values (a report without them reads as none), and the
    totals sum them; the summary names the failed ones, most first."""
    ledger = BatchLedger(batch_id=1, on_belt=4)
    ledger.attempted(1, True, result="SUCCESS")
    ledger.attempted(2, False, "FAILED_PINNED: cluster(s) [3] rest on it")
    ledger.attempted(2, False, "whatever the text", result="FAILED_PINNED")
    ledger.attempted(4, False, "FAILED_FINGER_COLLISION: a berry of cluster 3", result="FAILED_FINGER_COLLISION")
    ledger.attempted(0, False, "FAILED_NOT_FOUND: no stalk within 30 mm")
    r = ledger.report([2, 3, 4], max_attempts=5, eq37=[], pick_cycle_times=[], line_time=1.0, resume_reason="")
    assert r.grasps == {"SUCCESS": 1, "FAILED_PINNED": 2, "FAILED_FINGER_COLLISION": 1, "FAILED_NOT_FOUND": 1}
    assert sum(r.grasps.values()) == r.attempts == 5
    assert "(failed: pinned 2, finger_collision 1, not_found 1)" in r.summary()
    back = BatchReport.from_values(r.to_values())
    assert back.grasps == r.grasps
    old = {k: v for k, v in r.to_values().items() if not k.startswith("grasps.")}
    assert BatchReport.from_values(old).grasps == {}
    with pytest.raises(ValueError, match=r"grasps\.FAILED_PINNED"):
        BatchReport.from_values(r.to_values() | {"grasps.FAILED_PINNED": "two"})
    t = aggregate([r, back])
    assert t["grasp_outcomes"] == {"FAILED_FINGER_COLLISION": 2, "FAILED_NOT_FOUND": 2, "FAILED_PINNED": 4,
                                   "SUCCESS": 2}
    assert failed_grasps_text({"SUCCESS": 3}) == ""


def test_grasps_are_counted_by_the_band_of_their_planner_score_carried_and_summed():
    """Each grasp is also counted within its band of the planner score (batch_report.SCORE_BANDS; the
    band edges -5 / 0 / 5 mm belong to the band above them, NaN and None count as none); the bands
    travel through /diagnostics key-values (a report without them reads as none), a malformed band
    is refused by name, and the totals sum them in band order."""
    assert [score_band(v) for v in (-7.0, -5.0, -2.0, 0.0, 4.9, 5.0, 10.0, math.nan, None)] == [
        "below_-5", "-5_to_0", "-5_to_0", "0_to_5", "0_to_5", "5_and_up", "5_and_up", "none", "none"]
    ledger = BatchLedger(batch_id=1, on_belt=4)
    ledger.attempted(1, True, result="SUCCESS", score=10.0)
    ledger.attempted(2, False, "FAILED_PINNED: cluster(s) [3] rest on it", score=8.5)
    ledger.attempted(3, False, "x", result="FAILED_STALK_TOO_SHORT", score=-2.0)
    ledger.attempted(3, True, result="SUCCESS", score=-2.0)
    ledger.attempted(4, True, result="SUCCESS")
    r = ledger.report([2], max_attempts=5, eq37=[], pick_cycle_times=[], line_time=1.0, resume_reason="")
    assert r.grasps_by_score == {"5_and_up": {"SUCCESS": 1, "FAILED_PINNED": 1},
                                 "-5_to_0": {"FAILED_STALK_TOO_SHORT": 1, "SUCCESS": 1}, "none": {"SUCCESS": 1}}
    assert sum(sum(g.values()) for g in r.grasps_by_score.values()) == r.attempts == 5
    back = BatchReport.from_values(r.to_values())
    assert back.grasps_by_score == r.grasps_by_score
    old = {k: v for k, v in r.to_values().items() if not k.startswith("grasps_by_score.")}
    assert BatchReport.from_values(old).grasps_by_score == {}
    with pytest.raises(ValueError, match=r"grasps_by_score\.-9_to_-5\.SUCCESS"):
        BatchReport.from_values(r.to_values() | {"grasps_by_score.-9_to_-5.SUCCESS": "1"})
    t = aggregate([r, back])
    assert t["grasp_outcomes_by_plan_score"] == {"-5_to_0": {"FAILED_STALK_TOO_SHORT": 2, "SUCCESS": 2},
                                                 "5_and_up": {"FAILED_PINNED": 2, "SUCCESS": 2},
                                                 "none": {"SUCCESS": 2}}
    assert list(t["grasp_outcomes_by_plan_score"]) == ["-5_to_0", "5_and_up", "none"]


def test_the_line_counts_each_grasp_in_the_band_of_its_targets_planner_score():
    """SortingLine hands the grasped target's plan_score to the batch report: the three clusters
    published with scores 7 / -2 / none are sorted and counted in 5_and_up / -5_to_0 / none."""
    scores = {1: 7.0, 2: -2.0, 3: math.nan}

    def answer(req, ln):
        b = targets_for(req.world, sorted(req.world.clusters))
        return TargetBatch(b.batch_id, tuple(replace(t, plan_score=scores[t.cluster_id]) for t in b.targets))

    r = run_line(cfg(), three_clusters, answer).reports[0]
    assert r.sorted == 3
    assert r.grasps_by_score == {"5_and_up": {"SUCCESS": 1}, "-5_to_0": {"SUCCESS": 1}, "none": {"SUCCESS": 1}}


def test_a_cluster_targeted_but_not_taken_names_its_last_refusal():
    ledger = BatchLedger(batch_id=2, on_belt=4)
    ledger.seen(1)
    ledger.refusal(3, "first reason")
    ledger.refusal(3, "the planner predicts the pose to fail (score -10.4 mm, below -5.0 mm)")
    ledger.refusal(0, "a target that names no cluster")          # counts for nobody
    ledger.attempted(4, False, "FAILED_PINNED: cluster(s) [3] rest on it")
    r = ledger.report([1, 2, 3, 4], max_attempts=5, eq37=[], pick_cycle_times=[], line_time=1.0, resume_reason="")
    assert r.left_ids == {1: "not_taken", 2: "never_seen", 3: "not_taken", 4: "failed"}
    detail = dict(d.split(": ", 1) for d in r.left_detail)
    assert detail["cluster 1"] == "targeted but not taken"
    assert detail["cluster 3"] == ("targeted but not taken (last refusal: the planner predicts the pose to fail "
                                   "(score -10.4 mm, below -5.0 mm))")
    assert detail["cluster 4"].startswith("failed, no retry offered (1 of 5, last: FAILED_PINNED")

"""The sorting line without ROS: a batch from arrival to resume, picks in order, outcomes, Eq 37."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from fake_world import targets_for, three_clusters

from grasp_fce_robot_sim.robot.conveyor_cycle import BeltState
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult
from grasp_fce_robot_sim.robot.robot_config import RobotConfig
from grasp_fce_robot_sim.robot.sorting_line import (
    BatchDone,
    ConveyorEvent,
    EvaluationRequest,
    PickReport,
    SortingLine,
)
from grasp_fce_robot_sim.robot.target_queue import Target, TargetBatch
from grasp_fce_robot_sim.robot.trajectory import Phase


def run(line: SortingLine, on_eval, max_ticks: int = 200000):
    seen = []
    wall = 0.0
    for _ in range(max_ticks):
        line.tick(0.01, wall)
        wall += 0.001
        events, line.events = line.events, []
        seen.extend(events)
        for ev in events:
            if isinstance(ev, EvaluationRequest):
                line.evaluation_published(wall)
                batch = on_eval(ev)
                if batch is not None:
                    line.submit_targets(batch, wall + 0.5)
        if line.finished:
            break
    return seen


def open_loop(**cycle) -> RobotConfig:
    return replace(RobotConfig(), cycle=replace(RobotConfig().cycle, reevaluate_after_each_pick=False, **cycle))


def test_one_batch_in_priority_order():
    cfg = open_loop(batches=1)
    line = SortingLine(cfg, three_clusters)
    samples = []
    original_tick = line.tick

    def tick(dt, wall):
        original_tick(dt, wall)
        samples.append(line.sample())
    line.tick = tick
    events = run(line, lambda ev: targets_for(ev.world, [3, 1, 2]))
    picks = [e for e in events if isinstance(e, PickReport)]
    assert [p.cluster_id for p in picks] == [3, 1, 2]
    assert all(p.result == PickResult.SUCCESS for p in picks)
    assert all(p.cycle_time > 4.0 for p in picks)
    states = [e.transition.state for e in events if isinstance(e, ConveyorEvent)]
    assert states == [BeltState.MOVING, BeltState.STOPPED_AT_EVALUATION, BeltState.SORTING,
                      BeltState.RESUMING, BeltState.MOVING]
    done = [e for e in events if isinstance(e, BatchDone)]
    assert len(done) == 1 and done[0].picked == 3 and done[0].left_on_belt == 0
    assert done[0].timing.eq37 and done[0].timing.eq37[0].ok        # 0.5 s evaluation fits
    phases = [s.phase for s in samples]
    for ph in (Phase.APPROACH, Phase.GRASP, Phase.LIFT, Phase.TRANSFER, Phase.LOWER, Phase.RELEASE, Phase.RETURN):
        assert ph in phases
    # Joint states follow the tool pose through the kinematics.
    s = next(s for s in samples if s.phase == Phase.TRANSFER)
    back = line.kin.forward(s.joints)
    assert np.allclose([back.x, back.y, back.z + cfg.geometry.base_height], s.position, atol=2e-3)


def test_failed_grasp_and_refusals_reported():
    cfg = open_loop(batches=1, max_attempts=1)
    line = SortingLine(cfg, three_clusters)

    def targets(ev):
        b = targets_for(ev.world, [1, 2])
        wrong = Target(3, 3, np.array([0.3, 0.2, 0.05]), 0.0)        # nowhere near cluster 3's stalk
        far = Target(9, 4, np.array([0.0, -0.5, 0.05]), 0.0)        # tray point out of the workspace
        dup = replace(b.targets[0], priority=5)
        return TargetBatch(b.batch_id, (*b.targets, wrong, far, dup))
    events = run(line, targets)
    picks = {p.cluster_id: p for p in events if isinstance(p, PickReport)}
    assert picks[9].result == PickResult.REFUSED_UNREACHABLE
    assert picks[3].result == PickResult.FAILED_NOT_FOUND
    assert picks[1].result == PickResult.SUCCESS and picks[2].result == PickResult.SUCCESS
    dups = [p for p in events if isinstance(p, PickReport) and p.result == PickResult.REFUSED_DUPLICATE]
    assert len(dups) == 1
    done = next(e for e in events if isinstance(e, BatchDone))
    assert done.left_on_belt == 1 and done.failed == 1


def test_reevaluation_after_each_pick_and_late_evaluation_warns():
    cfg = RobotConfig()
    cfg = replace(cfg, cycle=replace(cfg.cycle, batches=1, reevaluate_after_each_pick=True))
    line = SortingLine(cfg, three_clusters)
    evals = []

    def on_eval(ev):
        evals.append(ev.reason)
        remaining = sorted(ev.world.clusters)
        return targets_for(ev.world, remaining)
    events = run(line, on_eval)
    picks = [p for p in events if isinstance(p, PickReport)]
    assert [p.cluster_id for p in picks] == [1, 2, 3]
    assert evals == ["batch arrived", "re-evaluation after a pick", "re-evaluation after a pick"]
    states = [e.transition.state for e in events if isinstance(e, ConveyorEvent)]
    assert states.count(BeltState.STOPPED_AT_EVALUATION) == 3


def test_two_batches_and_stale_targets():
    cfg = open_loop(batches=2)
    line = SortingLine(cfg, three_clusters)
    sent = []

    def on_eval(ev):
        if ev.batch_id == 2:
            line.submit_targets(targets_for(three_clusters(1), [1]), 0.0)     # late array of batch 1
        sent.append(ev.batch_id)
        return targets_for(ev.world, [1, 2, 3])
    events = run(line, on_eval)
    stale = [p for p in events if isinstance(p, PickReport) and p.result == PickResult.REFUSED_STALE]
    assert sent == [1, 2] and len(stale) == 1 and stale[0].batch_id == 1
    assert len([e for e in events if isinstance(e, BatchDone)]) == 2
    assert line.finished


def test_no_targets_publishes_again_then_gives_up():
    cfg = RobotConfig()
    cfg = replace(cfg, cycle=replace(cfg.cycle, batches=1, target_timeout=0.05, evaluation_retries=2))
    line = SortingLine(cfg, three_clusters)
    reasons = []
    events = run(line, lambda ev: reasons.append(ev.reason))
    assert reasons == ["batch arrived", "no targets: evaluation repeated", "no targets: evaluation repeated"]
    states = [e.transition.state for e in events if isinstance(e, ConveyorEvent)]
    assert states[-2:] == [BeltState.RESUMING, BeltState.MOVING]
    done = next(e for e in events if isinstance(e, BatchDone))
    assert done.left_on_belt == 3 and done.picked == 0


def _closed_loop(**cycle) -> RobotConfig:
    return replace(RobotConfig(), cycle=replace(RobotConfig().cycle, batches=1, reevaluate_after_each_pick=True,
                                                **cycle))


def test_a_second_look_finds_what_the_last_frame_missed():
    # perception misses cluster 3 on every frame but the second looks: with looks it is sorted, without it rides on
    def seen_on_looks(ev):
        present = sorted(ev.world.clusters)
        return targets_for(ev.world, [c for c in present if c != 3 or ev.reason.startswith("second look")])

    for looks, sorted_ids in ((0, [1, 2]), (1, [1, 2, 3])):
        line = SortingLine(_closed_loop(second_looks=looks), three_clusters)
        reasons = []
        events = run(line, lambda ev, log=reasons: (log.append(ev.reason), seen_on_looks(ev))[1])
        picks = [p.cluster_id for p in events if isinstance(p, PickReport) and p.result == PickResult.SUCCESS]
        assert picks == sorted_ids
        assert reasons.count("second look: no acceptable target left") == looks
        done = next(e for e in events if isinstance(e, BatchDone))
        assert done.left_on_belt == 3 - len(sorted_ids)
        # Eq 37 is checked for the first frame and each pick's re-evaluation, not for the idle robot's look
        assert len(done.timing.eq37) == len(reasons) - looks


def test_second_looks_are_limited_and_renewed_by_a_successful_pick():
    # cluster 3 is never seen: after each state of the pile with no acceptable target the robot looks twice more
    line = SortingLine(_closed_loop(second_looks=2), three_clusters)
    reasons = []

    def never_three(ev):
        reasons.append(ev.reason)
        return targets_for(ev.world, [c for c in sorted(ev.world.clusters) if c != 3])
    events = run(line, never_three)
    assert reasons.count("second look: no acceptable target left") == 2   # only once the plan ran out
    done = next(e for e in events if isinstance(e, BatchDone))
    assert done.picked == 2 and done.left_on_belt == 1
    assert line.reports[-1].left.get("never_seen") == 1
    # the open loop never looks again
    line = SortingLine(open_loop(batches=1, second_looks=2), three_clusters)
    reasons.clear()
    run(line, never_three)
    assert reasons == ["batch arrived"]

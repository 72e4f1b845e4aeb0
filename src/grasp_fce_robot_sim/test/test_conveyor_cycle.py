"""The conveyor cycle's allowed order and the Eq 37 timing check."""

from __future__ import annotations

import pytest

from grasp_fce_robot_sim.robot.conveyor_cycle import BatchTiming, BeltState, ConveyorCycle, CycleError, eq37_check
from grasp_fce_robot_sim.robot.trajectory import poly345_duration


def test_full_cycle_order():
    c = ConveyorCycle()
    c.arrive(1, 0.0)
    c.start_sorting(0.5)
    c.reevaluate(3.0)
    c.start_sorting(3.8)
    c.resume(9.0)
    c.moving(9.5)
    c.arrive(2, 10.5)
    assert [t.state for t in c.history] == [
        BeltState.STOPPED_AT_EVALUATION, BeltState.SORTING, BeltState.STOPPED_AT_EVALUATION,
        BeltState.SORTING, BeltState.RESUMING, BeltState.MOVING, BeltState.STOPPED_AT_EVALUATION]
    assert [t.batch_id for t in c.history] == [1, 1, 1, 1, 1, 1, 2]


def test_nothing_graspable_resumes_directly():
    c = ConveyorCycle()
    c.arrive(1, 0.0)
    c.resume(1.0, "no graspable target")
    assert c.state == BeltState.RESUMING


@pytest.mark.parametrize("bad", ["start_sorting", "resume", "reevaluate"])
def test_refused_transitions_while_moving(bad):
    c = ConveyorCycle()
    with pytest.raises(CycleError, match="MOVING -> "):
        getattr(c, bad)(0.0)


def test_batches_in_sequence_only():
    c = ConveyorCycle()
    with pytest.raises(CycleError, match="batch 2 cannot follow batch 0"):
        c.arrive(2, 0.0)
    c.arrive(1, 0.0)
    with pytest.raises(CycleError):
        c.arrive(2, 1.0)                           # still stopped with batch 1
    with pytest.raises(CycleError, match="SORTING -> MOVING"):
        c.start_sorting(1.0)
        c.moving(2.0)


def test_eq37_article_numbers():
    # T_BC + T_CD + T_d + T_DC with the article's S and a_max, T_d = 0.2 s.
    t_bc, t_cd = poly345_duration(1.0, 6.0), poly345_duration(0.4, 6.0)
    ok = eq37_check(1.35, t_bc, t_cd, 0.2, t_cd)          # the article's slowest evaluation, 1.35 s
    assert ok.window == pytest.approx(2.2218 + 0.2, abs=1e-4)
    assert ok.ok and ok.robot_wait == 0.0 and "holds" in ok.message()
    late = eq37_check(3.0, t_bc, t_cd, 0.2, t_cd)
    assert not late.ok
    assert late.robot_wait == pytest.approx(3.0 - (2.2218 + 0.2), abs=1e-4)
    assert "robot would wait" in late.message()
    with pytest.raises(ValueError):
        eq37_check(-1.0, t_bc, t_cd, 0.2, t_cd)


def test_batch_timing_summary():
    b = BatchTiming(1, stopped_at=2.0, resumed_at=12.0, pick_cycle_times=[4.0, 5.0])
    b.eq37.append(eq37_check(3.0, 1.0, 0.6, 0.2, 0.6))
    assert b.stop_duration == 10.0
    assert "2 picks, mean cycle 4.500 s" in b.summary() and "violated 1/1" in b.summary()

"""The sorting line's cycle (article section 3) and its timing condition (Eq 37).

Why a state machine: the stop and resume signals are what the other nodes act on
(perception evaluates only while the batch is stopped), so the allowed order is
enforced in one place and a wrong call is refused with the two states named:

    MOVING -> STOPPED_AT_EVALUATION -> SORTING -> RESUMING -> MOVING
                       ^                  |
                       +---- re-evaluate -+   (only when re-evaluating after every pick)

STOPPED_AT_EVALUATION -> RESUMING is allowed too (nothing graspable in the batch).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum


class BeltState(IntEnum):
    """Values equal grasp_fce_msgs/ConveyorState's constants."""

    MOVING = 0
    STOPPED_AT_EVALUATION = 1
    SORTING = 2
    RESUMING = 3


_ALLOWED = {
    BeltState.MOVING: {BeltState.STOPPED_AT_EVALUATION},
    BeltState.STOPPED_AT_EVALUATION: {BeltState.SORTING, BeltState.RESUMING},
    BeltState.SORTING: {BeltState.STOPPED_AT_EVALUATION, BeltState.RESUMING},
    BeltState.RESUMING: {BeltState.MOVING},
}


class CycleError(RuntimeError):
    """A transition the cycle does not allow."""


@dataclass(frozen=True)
class Transition:
    time: float               # simulated s
    state: BeltState
    batch_id: int
    detail: str


@dataclass
class ConveyorCycle:
    """Belt state, batch counter and the history of transitions (simulated time)."""

    state: BeltState = BeltState.MOVING
    batch_id: int = 0
    history: list[Transition] = field(default_factory=list)

    def _go(self, new: BeltState, time: float, detail: str) -> Transition:
        if new not in _ALLOWED[self.state]:
            raise CycleError(f"conveyor: {self.state.name} -> {new.name} is not allowed "
                             f"(from {self.state.name}: {sorted(s.name for s in _ALLOWED[self.state])})")
        self.state = new
        tr = Transition(time, new, self.batch_id, detail)
        self.history.append(tr)
        return tr

    def arrive(self, batch_id: int, time: float, detail: str = "") -> Transition:
        """The next batch is at the evaluation position: stop the belt."""
        if batch_id != self.batch_id + 1:
            raise CycleError(f"conveyor: batch {batch_id} cannot follow batch {self.batch_id}")
        if self.state != BeltState.MOVING:
            raise CycleError(f"conveyor: batch {batch_id} cannot arrive while {self.state.name}")
        self.batch_id = batch_id
        return self._go(BeltState.STOPPED_AT_EVALUATION, time, detail or f"batch {batch_id} stopped for evaluation")

    def start_sorting(self, time: float, detail: str = "") -> Transition:
        return self._go(BeltState.SORTING, time, detail or "sorting")

    def reevaluate(self, time: float, detail: str = "") -> Transition:
        """Back to evaluation while the belt stays stopped (only from SORTING; a batch arrives by arrive())."""
        if self.state != BeltState.SORTING:
            raise CycleError(f"conveyor: {self.state.name} -> STOPPED_AT_EVALUATION (re-evaluation) is only "
                             "allowed from SORTING")
        return self._go(BeltState.STOPPED_AT_EVALUATION, time, detail or "re-evaluating the remaining clusters")

    def resume(self, time: float, detail: str = "") -> Transition:
        return self._go(BeltState.RESUMING, time, detail or "batch sorted, resuming")

    def moving(self, time: float, detail: str = "") -> Transition:
        return self._go(BeltState.MOVING, time, detail or "belt moving")


@dataclass(frozen=True)
class Eq37Check:
    """T_eval <= T_BC + T_CD + T_d + T_DC = T_total + T_d (Eq 37)."""

    t_eval: float
    window: float

    @property
    def ok(self) -> bool:
        return self.t_eval <= self.window

    @property
    def robot_wait(self) -> float:
        """How long the robot would stand still waiting for the evaluation."""
        return max(0.0, self.t_eval - self.window)

    def message(self) -> str:
        if self.ok:
            return (f"Eq 37 holds: evaluation {self.t_eval:.3f} s <= T_total + T_d {self.window:.3f} s "
                    f"(slack {self.window - self.t_eval:.3f} s)")
        return (f"Eq 37 violated: evaluation {self.t_eval:.3f} s > T_total + T_d {self.window:.3f} s: "
                f"the robot would wait {self.robot_wait:.3f} s")


def eq37_check(t_eval: float, t_bc: float, t_cd: float, t_d: float, t_dc: float) -> Eq37Check:
    """Eq 37 from the segment times of the robot's motion."""
    if t_eval < 0.0:
        raise ValueError(f"evaluation time must be >= 0, got {t_eval}")
    return Eq37Check(t_eval=t_eval, window=t_bc + t_cd + t_d + t_dc)


@dataclass
class BatchTiming:
    """Simulated times of one batch, for diagnostics and the benchmark."""

    batch_id: int
    stopped_at: float = 0.0
    resumed_at: float = 0.0
    evaluations: list[float] = field(default_factory=list)     # s per evaluation (wall clock or reported)
    pick_cycle_times: list[float] = field(default_factory=list)
    robot_wait: float = 0.0
    eq37: list[Eq37Check] = field(default_factory=list)

    @property
    def stop_duration(self) -> float:
        return self.resumed_at - self.stopped_at

    def summary(self) -> str:
        n = len(self.pick_cycle_times)
        mean = sum(self.pick_cycle_times) / n if n else 0.0
        bad = sum(1 for c in self.eq37 if not c.ok)
        return (f"batch {self.batch_id}: {n} picks, mean cycle {mean:.3f} s, stopped {self.stop_duration:.3f} s, "
                f"robot waited {self.robot_wait:.3f} s, Eq 37 violated {bad}/{len(self.eq37)}")

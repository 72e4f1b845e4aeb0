"""Point-to-point motion along the article's sorting path, and its sampling into joint trajectories.

Profiles (motion.profile):
- poly345: the article's 3-4-5 polynomial s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (Eq 36). Its peak
  acceleration is (10 / sqrt 3) S / T^2 = 5.7735 S / T^2, so T = sqrt(5.7735 S / a_max).
- ruckig: time-optimal jerk-limited motion per segment (ruckig, same a_max), stopping at every corner.
- ruckig_blended: the ruckig segments overlapped at the corners B and C where the robot need not stop
  (never at the grasp or the release), by the largest overlap that keeps the peak acceleration within
  a_max and the corner cut within motion.blend_max_deviation.
Every segment is a straight line in the world frame; the tool yaw moves with the same profile.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from grasp_fce_robot_sim.robot.kinematics import ParallelRobotKinematics, ToolPose, UnreachableError
from grasp_fce_robot_sim.robot.robot_config import MotionConfig, PathConfig

POLY345_PEAK_ACC = 10.0 / math.sqrt(3.0)   # 5.7735: max of s''(tau) for the 3-4-5 polynomial (Eq 36)


class Phase(IntEnum):
    """Motion phases; values equal grasp_fce_msgs/RobotState's constants."""

    IDLE = 0
    APPROACH = 1
    GRASP = 2
    LIFT = 3
    TRANSFER = 4
    LOWER = 5
    RELEASE = 6
    RETURN = 7
    FAULT = 8


# --- the 3-4-5 polynomial (Eq 36) --------------------------------------------------------------------
def poly345(tau: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Normalised 3-4-5 profile: s, s', s'', s''' at tau in [0, 1] (Eq 36)."""
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    ds = 30 * t**2 - 60 * t**3 + 30 * t**4
    dds = 60 * t - 180 * t**2 + 120 * t**3
    ddds = 60 - 360 * t + 360 * t**2
    return s, ds, dds, ddds


def poly345_duration(distance: float, a_max: float) -> float:
    """T = sqrt(5.7735 S / a_max): the shortest 3-4-5 motion over S whose peak acceleration is a_max (Eq 36)."""
    if a_max <= 0.0:
        raise ValueError(f"a_max must be > 0, got {a_max}")
    return math.sqrt(POLY345_PEAK_ACC * abs(distance) / a_max)


def poly345_path_time(lengths: Sequence[float], a_max: float) -> float:
    """Sum of the 3-4-5 segment times, e.g. A->B->C->D: 0.6204 + 0.9809 + 0.6204 = 2.2218 s (article)."""
    return sum(poly345_duration(s, a_max) for s in lengths)


# --- segments ------------------------------------------------------------------------------------------
@dataclass
class MotionState:
    position: np.ndarray      # world frame, m
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: float
    yaw_rate: float


class Segment(ABC):
    """A straight move (or a dwell) from `start` to `end`, world frame, lasting `duration` s."""

    def __init__(self, start: ToolPose, end: ToolPose, phase: Phase, duration: float) -> None:
        self.start = start
        self.end = end
        self.phase = phase
        self.duration = duration
        self.p0 = start.position()
        self.delta = end.position() - self.p0
        self.length = float(np.linalg.norm(self.delta))
        self.dyaw = end.yaw - start.yaw

    @abstractmethod
    def _progress(self, t: float) -> tuple[float, float, float]:
        """Normalised progress (0..1) and its first two time derivatives."""

    def state(self, t: float) -> MotionState:
        if self.duration <= 0.0:
            return MotionState(self.end.position(), np.zeros(3), np.zeros(3), self.end.yaw, 0.0)
        t = min(max(t, 0.0), self.duration)
        s, ds, dds = self._progress(t)
        return MotionState(self.p0 + s * self.delta, ds * self.delta, dds * self.delta,
                           self.start.yaw + s * self.dyaw, ds * self.dyaw)


class DwellSegment(Segment):
    """Standing still (grasp, release)."""

    def __init__(self, pose: ToolPose, phase: Phase, duration: float) -> None:
        super().__init__(pose, pose, phase, duration)

    def _progress(self, t: float) -> tuple[float, float, float]:
        return 1.0, 0.0, 0.0


class Poly345Segment(Segment):
    """3-4-5 polynomial move (Eq 36); duration from the linear a_max and the yaw's angular limit."""

    def __init__(self, start: ToolPose, end: ToolPose, phase: Phase, motion: MotionConfig) -> None:
        length = float(np.linalg.norm(end.position() - start.position()))
        duration = max(poly345_duration(length, motion.a_max),
                       poly345_duration(end.yaw - start.yaw, motion.yaw_acc_max))
        super().__init__(start, end, phase, duration)

    def _progress(self, t: float) -> tuple[float, float, float]:
        T = self.duration
        s, ds, dds, _ = poly345(t / T)
        return float(s), float(ds) / T, float(dds) / T**2


class RuckigSegment(Segment):
    """Time-optimal jerk-limited move (ruckig) along the line and in yaw, synchronised to one duration."""

    def __init__(self, start: ToolPose, end: ToolPose, phase: Phase, motion: MotionConfig) -> None:
        from ruckig import InputParameter, Result, Ruckig, Trajectory

        length = float(np.linalg.norm(end.position() - start.position()))
        dyaw = end.yaw - start.yaw
        self._ruckig_trajectory = None
        duration = 0.0
        if length > 1e-12 or abs(dyaw) > 1e-12:
            jerk = motion.jerk_max if motion.jerk_max > 0.0 else math.inf
            yaw_jerk = jerk * motion.yaw_acc_max / motion.a_max
            inp = InputParameter(2)
            inp.current_position = [0.0, 0.0]
            inp.target_position = [length, abs(dyaw)]
            inp.max_velocity = [motion.v_max, 1e3]
            inp.max_acceleration = [motion.a_max, motion.yaw_acc_max]
            inp.max_jerk = [jerk, yaw_jerk]
            traj = Trajectory(2)
            result = Ruckig(2).calculate(inp, traj)
            if result not in (Result.Working, Result.Finished):
                raise ValueError(f"ruckig could not plan the {phase.name} segment: {result}")
            self._ruckig_trajectory = traj
            self._scale = (length, abs(dyaw))
            duration = float(traj.duration)
        super().__init__(start, end, phase, duration)

    def _progress(self, t: float) -> tuple[float, float, float]:
        pos, vel, acc = self._ruckig_trajectory.at_time(t)
        # Both DOFs are time-synchronised and start/stop at rest; use the larger one as the progress.
        k = 0 if self._scale[0] > 1e-12 else 1
        scale = self._scale[k]
        return pos[k] / scale, vel[k] / scale, acc[k] / scale


def make_segment(start: ToolPose, end: ToolPose, phase: Phase, motion: MotionConfig) -> Segment:
    if motion.profile == "poly345":
        return Poly345Segment(start, end, phase, motion)
    return RuckigSegment(start, end, phase, motion)


# --- a timed sequence of (possibly overlapping) segments ---------------------------------------------
@dataclass
class TrajectorySample:
    t: float
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: float
    yaw_rate: float
    phase: Phase


class Trajectory:
    """Segments with start times; overlapping moves superpose (a blended corner)."""

    def __init__(self, segments: Sequence[Segment], starts: Sequence[float] | None = None) -> None:
        self.segments = list(segments)
        if starts is None:
            starts, t = [], 0.0
            for seg in self.segments:
                starts.append(t)
                t += seg.duration
        self.starts = list(starts)
        self.duration = max((s + seg.duration for s, seg in zip(self.starts, self.segments, strict=True)),
                            default=0.0)

    def phase_at(self, t: float) -> Phase:
        phase = self.segments[0].phase if self.segments else Phase.IDLE
        for start, seg in zip(self.starts, self.segments, strict=True):
            if t >= start:
                phase = seg.phase
        return phase

    def phase_times(self) -> dict[Phase, float]:
        """Time spent in each phase (the later segment owns an overlap)."""
        out: dict[Phase, float] = {}
        ends = [*self.starts[1:], self.duration]
        for start, end, seg in zip(self.starts, ends, self.segments, strict=True):
            out[seg.phase] = out.get(seg.phase, 0.0) + max(0.0, end - start)
        return out

    def sample(self, t: float) -> TrajectorySample:
        if not self.segments:
            raise ValueError("empty trajectory")
        first = self.segments[0]
        pos = first.start.position().astype(float)
        vel = np.zeros(3)
        acc = np.zeros(3)
        yaw, yaw_rate = first.start.yaw, 0.0
        for start, seg in zip(self.starts, self.segments, strict=True):
            if t <= start or seg.duration <= 0.0:
                continue
            st = seg.state(t - start)
            pos = pos + (st.position - seg.p0)
            yaw += st.yaw - seg.start.yaw
            if t < start + seg.duration:
                vel = vel + st.velocity
                acc = acc + st.acceleration
                yaw_rate += st.yaw_rate
        return TrajectorySample(t, pos, vel, acc, yaw, yaw_rate, self.phase_at(t))

    def times(self, rate: float) -> np.ndarray:
        """Sample times at `rate` Hz, always including both ends (no sliver interval at the end)."""
        grid = np.arange(0.0, self.duration, 1.0 / rate)
        if len(grid) > 1 and self.duration - grid[-1] < 0.5 / rate:
            grid = grid[:-1]
        return np.append(grid, self.duration)

    def peak_acceleration(self, dt: float = 1e-3) -> float:
        return max(float(np.linalg.norm(self.sample(t).acceleration)) for t in self.times(1.0 / dt))


def _blend_overlap(a: Segment, b: Segment, max_overlap: float, motion: MotionConfig) -> float:
    """Largest overlap of move b onto move a with |acc| <= a_max, |v| <= v_max and corner cut <= limit."""
    if max_overlap <= 0.0 or a.length < 1e-9 or b.length < 1e-9:
        return 0.0
    corner = a.end.position()

    def ok(delta: float) -> bool:
        trial = Trajectory([a, b], [0.0, a.duration - delta])
        t0 = a.duration - delta
        # Sampled check with a small margin, so the peak between samples stays within the limit.
        for t in np.linspace(t0, a.duration, 160):
            st = trial.sample(float(t))
            if np.linalg.norm(st.acceleration) > motion.a_max * (1 - 1e-3):
                return False
            if np.linalg.norm(st.velocity) > motion.v_max * (1 - 1e-3):
                return False
        cut = min(float(np.linalg.norm(trial.sample(float(t)).position - corner))
                  for t in np.linspace(t0, a.duration, 64))
        return cut <= motion.blend_max_deviation

    lo, hi = 0.0, max_overlap
    if ok(hi):
        return hi
    for _ in range(16):                      # overlap resolved to max_overlap / 65536
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def build_trajectory(waypoints: Sequence[tuple[ToolPose, Phase, float]], start: ToolPose,
                     motion: MotionConfig) -> Trajectory:
    """Waypoints are (pose, phase, dwell): a move to `pose` in `phase`, or a dwell of `dwell` s there.

    With profile ruckig_blended, consecutive moves (no dwell between them) overlap at their corner.
    """
    segments: list[Segment] = []
    current = start
    for pose, phase, dwell in waypoints:
        if dwell > 0.0:
            segments.append(DwellSegment(current, phase, dwell))
            continue
        seg = make_segment(current, pose, phase, motion)
        if seg.duration > 0.0:
            segments.append(seg)
        current = pose
    starts = []
    t = 0.0
    prev_overlap = 0.0
    for i, seg in enumerate(segments):
        overlap = 0.0
        if motion.profile == "ruckig_blended" and i > 0:
            prev = segments[i - 1]
            if not isinstance(prev, DwellSegment) and not isinstance(seg, DwellSegment):
                limit = min(prev.duration - prev_overlap, seg.duration) * 0.999
                overlap = _blend_overlap(prev, seg, limit, motion)
        t -= overlap
        starts.append(t)
        t += seg.duration
        prev_overlap = overlap
    return Trajectory(segments, starts)


# --- the article's sorting path ----------------------------------------------------------------------
@dataclass(frozen=True)
class PickPath:
    """Corners of one pick in the world frame: A grasp, B above A, C transfer end, D release."""

    a: ToolPose
    b: ToolPose
    c: ToolPose
    d: ToolPose


def pick_path(grasp_point: np.ndarray, grasp_yaw: float, path: PathConfig) -> PickPath:
    """A (the grasp point), B = A + s_ab e_z (lift), C (transfer), D = C - s_cd e_z (lower onto the tray).

    place_mode offset: C = B + s_bc * place_direction (every transfer is s_bc long, the article's case);
    place_mode fixed: C above the tray at place_xy, at B's height.
    """
    a = np.asarray(grasp_point, dtype=float)
    b = a + np.array([0.0, 0.0, path.s_ab])
    if path.place_mode == "offset":
        d = np.asarray(path.place_direction, dtype=float)
        d = d / np.linalg.norm(d)
        c = b + path.s_bc * np.array([d[0], d[1], 0.0])
    else:
        c = np.array([path.place_xy[0], path.place_xy[1], b[2]])
    dd = c - np.array([0.0, 0.0, path.s_cd])
    pose = lambda p: ToolPose(float(p[0]), float(p[1]), float(p[2]), grasp_yaw)  # noqa: E731
    return PickPath(pose(a), pose(b), pose(c), pose(dd))


def pick_trajectory(start: ToolPose, grasp_point: np.ndarray, grasp_yaw: float, path: PathConfig,
                    motion: MotionConfig) -> tuple[Trajectory, PickPath]:
    """One pick cycle from `start` (world frame): approach over B down to A, grasp, lift to B,
    transfer to C, lower to D, release, return to C (METHOD.md section 4, Eq 37's T_DC)."""
    pp = pick_path(grasp_point, grasp_yaw, path)
    waypoints = [
        (pp.b, Phase.APPROACH, 0.0),
        (pp.a, Phase.APPROACH, 0.0),
        (pp.a, Phase.GRASP, motion.grasp_time),
        (pp.b, Phase.LIFT, 0.0),
        (pp.c, Phase.TRANSFER, 0.0),
        (pp.d, Phase.LOWER, 0.0),
        (pp.d, Phase.RELEASE, motion.release_time),
        (pp.c, Phase.RETURN, 0.0),
    ]
    return build_trajectory(waypoints, start, motion), pp


def segment_time_a_to_d(traj: Trajectory) -> float:
    """Time from leaving A (start of LIFT) to arriving at D (end of LOWER): the article's T_total."""
    lift = next(i for i, s in enumerate(traj.segments) if s.phase == Phase.LIFT)
    lower = max(i for i, s in enumerate(traj.segments) if s.phase == Phase.LOWER)
    return traj.starts[lower] + traj.segments[lower].duration - traj.starts[lift]


def eq37_window(traj: Trajectory, release_time: float) -> float:
    """T_BC + T_CD + T_d + T_DC (Eq 37): how long the robot is busy after the lift, for the next evaluation."""
    transfer = next(i for i, s in enumerate(traj.segments) if s.phase == Phase.TRANSFER)
    return traj.duration - traj.starts[transfer]


# --- joint-space sampling -------------------------------------------------------------------------------
@dataclass
class JointTrajectory:
    times: np.ndarray           # (N,) s
    positions: np.ndarray       # (N, 4) rad
    velocities: np.ndarray      # (N, 4) rad/s
    tool: np.ndarray            # (N, 4) world x, y, z, yaw
    phases: list[Phase]


def sample_joint_trajectory(traj: Trajectory, kin: ParallelRobotKinematics, rate: float) -> JointTrajectory:
    """Sample at the control rate and convert by IK; an unreachable sample raises UnreachableError
    with the phase and time in the reason."""
    times = traj.times(rate)
    joints = np.empty((len(times), 4))
    tool = np.empty((len(times), 4))
    phases = []
    for k, t in enumerate(times):
        st = traj.sample(float(t))
        pose = kin.pose_from_world(st.position, st.yaw)
        try:
            joints[k] = kin.joint_angles(pose)
        except UnreachableError as exc:
            raise UnreachableError(f"{st.phase.name} at t = {t:.3f} s, tool at world "
                                   f"({st.position[0]:.3f}, {st.position[1]:.3f}, {st.position[2]:.3f}): "
                                   f"{exc.reason}", exc.chain) from None
        tool[k] = (*st.position, st.yaw)
        phases.append(st.phase)
    if len(times) > 1:
        velocities = np.gradient(joints, times, axis=0)
    else:
        velocities = np.zeros_like(joints)
    return JointTrajectory(times, joints, velocities, tool, phases)

"""Robot, path and cycle configuration: one validated object built from config/robot.yaml.

Why a module of its own: the kinematics, the trajectory generator, the benchmark
and the node all need the same numbers, and a wrong number (an arm too short
for the forearm, a negative acceleration) must be refused where it is read,
with the name of the parameter, not later as a NaN in a joint angle.
The ROS parameter names are the dotted keys of `flat_defaults()`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from grasp_fce_common.gripper import GripperGeometry
from grasp_fce_common.param_spec import ParamError, ParamSpec
from grasp_fce_common.parameter_file import ParameterFileError, load_yaml, node_parameters

PROFILES = ("poly345", "ruckig", "ruckig_blended")
PLACE_MODES = ("offset", "fixed")


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or out of range (the message names it)."""


@dataclass(frozen=True)
class RobotGeometry:
    """Par4 / Quattro-like 4-R(2-SS) geometry (METHOD.md section 5), metres and degrees.

    chain_angles_deg: direction u_i of each actuator from the base centre (about z, from x).
    plate_half_length: distance along x from the tool axis to each sub-platform's centre at yaw 0.
    plate_half_width: distance along y from a sub-platform's centre to a chain's attachment point.
    rotation_ratio: tool yaw (rad) per metre of relative sub-platform travel (rack and pinion: 1/r).
    tool_offset: distance from the plate down to the tool centre point (the stalk grip point).
    base_height: height of the base platform above the belt (world z of robot_base).
    """

    base_radius: float = 0.30
    arm_length: float = 0.85
    forearm_length: float = 1.75
    plate_half_length: float = 0.08
    plate_half_width: float = 0.06
    rotation_ratio: float = 40.0
    tool_offset: float = 0.12
    base_height: float = 2.00
    chain_angles_deg: tuple[float, ...] = (45.0, 135.0, 225.0, 315.0)


@dataclass(frozen=True)
class JointLimits:
    """Actuator, plate and passive-joint limits; a pose beyond any of them is refused with its name."""

    actuator_min_deg: float = -70.0
    actuator_max_deg: float = 105.0
    plate_travel_max: float = 0.06      # |relative sub-platform travel|, m -> yaw limit = ratio * travel
    ball_joint_max_deg: float = 80.0    # forearm angle from the plate normal (-z) the S joints allow
    workspace_radius: float = 1.35      # declared working cylinder (robot_base frame), m
    workspace_z_min: float = -2.00      # m, robot_base frame (below the base is negative)
    workspace_z_max: float = -1.30


@dataclass(frozen=True)
class PathConfig:
    """The article's path A grasp -> B lift -> C transfer -> D lower -> release -> return (section 3)."""

    s_ab: float = 0.4
    s_bc: float = 1.0
    s_cd: float = 0.4
    place_mode: str = "offset"          # offset: C = B + s_bc * place_direction; fixed: C above place_xy
    place_direction: tuple[float, float] = (0.0, -1.0)
    place_xy: tuple[float, float] = (0.0, -1.0)
    home: tuple[float, float, float] = (0.0, 0.0, 0.45)   # world frame, m: where the robot waits


@dataclass(frozen=True)
class MotionConfig:
    """Profile and its limits (Eq 36 for poly345; ruckig for the time-optimal options)."""

    profile: str = "poly345"
    a_max: float = 6.0
    v_max: float = 10.0                 # only ruckig uses it; high enough that the article's case never hits it
    jerk_max: float = 60.0              # m/s^3; 0 = no jerk limit
    yaw_acc_max: float = 20.0          # rad/s^2, peak angular acceleration of the tool yaw
    blend_max_deviation: float = 0.05   # m, how far a blended corner may cut inside the corner
    control_rate: float = 100.0         # Hz, sampling of joint trajectories and state publication
    grasp_time: float = 0.20            # s, closing the fingers at A
    release_time: float = 0.20          # s, T_d of Eq 37


@dataclass(frozen=True)
class CycleConfig:
    """The sorting-line simulation (node level)."""

    time_scale: float = 1.0             # 1 = real time, 0 = as fast as possible
    batches: int = 3                    # 0 = forever
    family: str = "mixed"
    seed: int = 1
    n_clusters: int = 0                 # 0 = the family's own choice
    reevaluate_after_each_pick: bool = True   # closed loop (article Eq 37); False: one evaluation per batch
    conveyor_transport_time: float = 1.0   # s, MOVING: the next batch arrives
    resume_time: float = 0.5            # s, RESUMING: belt accelerating
    target_timeout: float = 10.0        # s to wait for /fce/grasp_targets before the frame is published again
    evaluation_retries: int = 12        # frames published again (evaluator outage) before the batch is given up
    grasp_match_tolerance: float = 0.03 # m, grasp point to the true stalk segment
    match_mode: str = "id"              # id | id_then_nearest | nearest_stalk (docs/robot.md, outcome rule 1)
    max_attempts: int = 5               # grasps per cluster and batch (docs/robot.md, "Retries")
    second_looks: int = 2               # fresh frames of an unchanged pile before the belt resumes (docs/robot.md)
    max_picks_per_batch: int = 0        # per-batch budget of grasps, 0 = no limit
    max_batch_time: float = 0.0         # s (simulated) from the belt stop; no pick starts after it, 0 = no limit
    retry_min_shift: float = 0.005      # m: a retry's grasp point must differ this much from a failed one ...
    retry_min_yaw_deg: float = 10.0     # ... or its yaw this much, unless the pile changed since the failure
    collision_retry_min_shift: float = 0.010   # m: after a finger collision, on the same pile, this much at any yaw
    retry_alternatives: bool = True     # a retry of a failed pose takes the target's first distinct alternative
    retry_same_pose_after_change: bool = True   # after a pick changed the pile a failed pose may be tried as is
    retry_order: str = "fresh_first"    # priority (evaluator's order) | fresh_first (never-failed clusters first)
    pile_order: bool = True             # a target goes after the targets perception sees lying on it (docs/robot.md)
    pile_order_unpublished: bool = True   # ... and targets nothing unpublished lies on go first (docs/robot.md)
    defer_predicted_failures: bool = True    # targets whose planner score says a margin is missed go last
    defer_margin_miss_mm: float = 0.0   # ... when the score is below minus this (mm; 0: any margin missed)
    predicted_failure_attempts: int = 0 # grasps per cluster at poses the planner predicts to fail (0: none)
    predicted_failure_margin_mm: float = 5.0   # ... i.e. whose planner score is below minus this (mm)
    empty_grasp_radius: float = 0.015   # m: no grasp this close to one that closed on no stalk, same pile (0 = off)
    pinned_retry_area_change: float = 0.01   # a pinned cluster whose visible area changed by no more than this
    #                                          share is retried only when nothing else can go (0 = off)


MATCH_TOLERANCE = CycleConfig.grasp_match_tolerance  # the one default of the grasp match tolerance (m)


@dataclass(frozen=True)
class OutcomeConfig:
    """Grasp outcome rules against the world's true geometry (docs/robot.md, 'Outcome model')."""

    collision_radius_scale: float = 1.0 # berry bounding sphere scale for the finger sweep test
    finger_tip_margin_mm: float = 1.0   # fingertips close this far below the stalk's underside
    min_stalk_clearance_mm: float = 3.0 # stalk underside above the belt needed to get the fingertips under it
    min_held_stalk_mm: float = 10.0     # stalk length that must lie between the fingers
    check_own_berries: bool = True      # fingers touching the cluster's own berries: stalk too short
    pin_radius_mm: float = 15.0         # upper cluster's berries this close (xy) above B pin the cluster
    pin_mass_ratio: float = 1.0         # or: mass resting on it > ratio * its own mass


@dataclass(frozen=True)
class RobotConfig:
    geometry: RobotGeometry = field(default_factory=RobotGeometry)
    limits: JointLimits = field(default_factory=JointLimits)
    path: PathConfig = field(default_factory=PathConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    cycle: CycleConfig = field(default_factory=CycleConfig)
    gripper: GripperGeometry = field(default_factory=GripperGeometry)
    outcome: OutcomeConfig = field(default_factory=OutcomeConfig)


_SECTIONS = {"geometry": RobotGeometry, "limits": JointLimits, "path": PathConfig,
             "motion": MotionConfig, "cycle": CycleConfig, "gripper": GripperGeometry, "outcome": OutcomeConfig}
MATCH_MODES = ("id", "id_then_nearest", "nearest_stalk")
RETRY_ORDERS = ("priority", "fresh_first")


def flat_defaults(config: RobotConfig | None = None) -> dict[str, Any]:
    """Dotted parameter names -> values (lists for tuples), the ROS parameter set of the node."""
    config = config or RobotConfig()
    out: dict[str, Any] = {}
    for section in _SECTIONS:
        obj = getattr(config, section)
        for f in fields(obj):
            value = getattr(obj, f.name)
            out[f"{section}.{f.name}"] = list(value) if isinstance(value, tuple) else value
    return out


def _coerce(name: str, default: Any, value: Any) -> Any:
    """The value in the type of its default (the shared ParamSpec check), or ConfigError naming it."""
    length = None if name == "geometry.chain_angles_deg" or not isinstance(default, tuple) else len(default)
    try:
        return ParamSpec(name, default, "", length=length).coerce(value)
    except ParamError as exc:
        raise ConfigError(str(exc)) from None


def config_from_flat(values: dict[str, Any], base: RobotConfig | None = None) -> RobotConfig:
    """Build and validate a config from dotted names (unknown names are refused, missing ones keep defaults)."""
    base = base or RobotConfig()
    defaults = flat_defaults(base)
    unknown = sorted(set(values) - set(defaults))
    if unknown:
        raise ConfigError(f"unknown robot parameter(s): {', '.join(unknown)}")
    parts: dict[str, dict[str, Any]] = {s: {} for s in _SECTIONS}
    for name, value in values.items():
        section, key = name.split(".", 1)
        default = getattr(getattr(base, section), key)
        parts[section][key] = _coerce(name, default, value)
    config = RobotConfig(**{s: replace(getattr(base, s), **parts[s]) for s in _SECTIONS})
    validate(config)
    return config


def _read_params(path: Path, node_name: str) -> dict[str, Any]:
    """Flattened parameters `node_name` gets from a ROS parameter file (grasp_fce_common's rule)."""
    try:
        found = node_parameters(load_yaml(path), node_name.lstrip("/"), where=str(path))
    except ParameterFileError as exc:
        raise ConfigError(str(exc)) from None
    if not found.sections:
        raise ConfigError(f"{path}: no '{node_name}: ros__parameters:' mapping")
    return found.values


def load_robot_config(*paths: str | Path, node_name: str = "/robot_sim_node") -> RobotConfig:
    """Read config/robot.yaml (and e.g. config/gripper.yaml) in ROS param-file form and validate.

    Later files override earlier ones; keys of other sections (world, camera) are ignored; errors name
    the file and the key.
    """
    flat: dict[str, Any] = {}
    for path in paths:
        path = Path(path)
        part = _read_params(path, node_name)
        part = {k: v for k, v in part.items() if k.split(".")[0] in _SECTIONS}
        try:
            config_from_flat(part, RobotConfig())
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
        flat.update(part)
    return config_from_flat(flat)


def _positive(name: str, value: float) -> None:
    if not value > 0.0:
        raise ConfigError(f"{name}: must be > 0, got {value}")


def validate(config: RobotConfig) -> None:
    """Refuse impossible or inconsistent numbers, naming the parameter."""
    g, lim, p, m, c = config.geometry, config.limits, config.path, config.motion, config.cycle
    for name in ("base_radius", "arm_length", "forearm_length", "plate_half_length", "plate_half_width",
                 "rotation_ratio", "base_height"):
        _positive(f"geometry.{name}", getattr(g, name))
    if g.tool_offset < 0.0:
        raise ConfigError(f"geometry.tool_offset: must be >= 0, got {g.tool_offset}")
    if len(g.chain_angles_deg) != 4:
        raise ConfigError(f"geometry.chain_angles_deg: a 4-R(2-SS) robot has 4 chains, got {len(g.chain_angles_deg)}")
    for ang in g.chain_angles_deg:
        cx, cy = math.cos(math.radians(ang)), math.sin(math.radians(ang))
        if abs(cx) < 1e-3 or abs(cy) < 1e-3:
            raise ConfigError(
                f"geometry.chain_angles_deg: {ang} lies on an axis; each chain must point into one quadrant "
                "(it attaches to the sub-platform on its x side, at its y side)")
    quadrants = {(math.cos(math.radians(a)) > 0, math.sin(math.radians(a)) > 0) for a in g.chain_angles_deg}
    if len(quadrants) != 4:
        raise ConfigError("geometry.chain_angles_deg: need one chain per quadrant")
    if g.forearm_length <= g.arm_length:
        raise ConfigError(
            f"geometry.forearm_length ({g.forearm_length}) must exceed geometry.arm_length ({g.arm_length})")
    if lim.actuator_min_deg >= lim.actuator_max_deg:
        raise ConfigError("limits.actuator_min_deg must be < limits.actuator_max_deg")
    if not (lim.actuator_min_deg >= -180.0 and lim.actuator_max_deg <= 180.0):
        raise ConfigError("limits.actuator_*_deg must lie in [-180, 180]")
    _positive("limits.plate_travel_max", lim.plate_travel_max)
    if lim.plate_travel_max >= 2.0 * g.plate_half_length:
        raise ConfigError("limits.plate_travel_max must be < 2 * geometry.plate_half_length (sub-platforms collide)")
    if not 0.0 < lim.ball_joint_max_deg < 90.0:
        raise ConfigError(f"limits.ball_joint_max_deg: must be in (0, 90), got {lim.ball_joint_max_deg}")
    _positive("limits.workspace_radius", lim.workspace_radius)
    if lim.workspace_z_min >= lim.workspace_z_max:
        raise ConfigError("limits.workspace_z_min must be < limits.workspace_z_max")
    if lim.workspace_z_max >= 0.0:
        raise ConfigError("limits.workspace_z_max must be below the base (< 0 in robot_base)")
    for name in ("s_ab", "s_bc", "s_cd"):
        _positive(f"path.{name}", getattr(p, name))
    if p.place_mode not in PLACE_MODES:
        raise ConfigError(f"path.place_mode: must be one of {PLACE_MODES}, got {p.place_mode!r}")
    if math.hypot(*p.place_direction) < 1e-9:
        raise ConfigError("path.place_direction: must be a non-zero xy vector")
    if m.profile not in PROFILES:
        raise ConfigError(f"motion.profile: must be one of {PROFILES}, got {m.profile!r}")
    for name in ("a_max", "v_max", "yaw_acc_max", "control_rate"):
        _positive(f"motion.{name}", getattr(m, name))
    for name in ("jerk_max", "blend_max_deviation", "grasp_time", "release_time"):
        if getattr(m, name) < 0.0:
            raise ConfigError(f"motion.{name}: must be >= 0, got {getattr(m, name)}")
    if c.time_scale < 0.0:
        raise ConfigError(f"cycle.time_scale: must be >= 0 (0 = as fast as possible), got {c.time_scale}")
    for name in ("batches", "seed", "n_clusters", "evaluation_retries", "max_picks_per_batch", "second_looks",
                 "predicted_failure_attempts"):
        if getattr(c, name) < 0:
            raise ConfigError(f"cycle.{name}: must be >= 0, got {getattr(c, name)}")
    for name in ("conveyor_transport_time", "resume_time", "max_batch_time", "retry_min_shift",
                 "retry_min_yaw_deg", "defer_margin_miss_mm", "predicted_failure_margin_mm", "empty_grasp_radius",
                 "collision_retry_min_shift", "pinned_retry_area_change"):
        if getattr(c, name) < 0.0:
            raise ConfigError(f"cycle.{name}: must be >= 0, got {getattr(c, name)}")
    _positive("cycle.target_timeout", c.target_timeout)
    if c.match_mode not in MATCH_MODES:
        raise ConfigError(f"cycle.match_mode: must be one of {MATCH_MODES}, got {c.match_mode!r}")
    if c.retry_order not in RETRY_ORDERS:
        raise ConfigError(f"cycle.retry_order: must be one of {RETRY_ORDERS}, got {c.retry_order!r}")
    if c.max_attempts < 1:
        raise ConfigError(f"cycle.max_attempts: must be >= 1, got {c.max_attempts}")
    gr, oc = config.gripper, config.outcome
    for f in fields(gr):
        _positive(f"gripper.{f.name}", getattr(gr, f.name))
    _positive("outcome.collision_radius_scale", oc.collision_radius_scale)
    for name in ("finger_tip_margin_mm", "min_stalk_clearance_mm", "min_held_stalk_mm", "pin_radius_mm"):
        if getattr(oc, name) < 0.0:
            raise ConfigError(f"outcome.{name}: must be >= 0, got {getattr(oc, name)}")
    _positive("outcome.pin_mass_ratio", oc.pin_mass_ratio)
    _positive("cycle.grasp_match_tolerance", c.grasp_match_tolerance)

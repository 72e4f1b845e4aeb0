"""robot_sim_node's parameter table: every parameter with its default, description, range and choices.

Why one module: the node declares from it (descriptors), its on-set callback checks against
it, and docs/robot.md lists it; the robot's own parameters come from robot_config (their
defaults written once there), the node's own (render, markers, diagnostics, world file) are
written here. The table is grasp_fce_common.ParamSpec, as the other nodes use.
"""

from __future__ import annotations

from grasp_fce_common.param_spec import ParamSpec, spec_table
from grasp_fce_common.parameter_file import flatten
from grasp_fce_robot_sim.robot.robot_config import MATCH_MODES, PLACE_MODES, PROFILES, RETRY_ORDERS, flat_defaults

# Descriptions of the robot parameters (config/robot.yaml holds the same words as comments).
DESCRIPTIONS = {
    "geometry.base_radius": "R_b: actuator axes from the base centre (m)",
    "geometry.arm_length": "L1: actuated arm length (m)",
    "geometry.forearm_length": "L2: parallelogram rod length, spherical-spherical (m)",
    "geometry.plate_half_length": "tool axis to each sub-platform centre along x (m)",
    "geometry.plate_half_width": "sub-platform centre to a chain's attachment along y (m)",
    "geometry.rotation_ratio": "tool yaw per relative sub-platform travel (rad/m)",
    "geometry.tool_offset": "plate down to the tool centre point (m)",
    "geometry.base_height": "robot_base above the belt, world z (m)",
    "geometry.chain_angles_deg": "direction of each chain from the base centre (deg, one per quadrant)",
    "limits.actuator_min_deg": "lowest actuator angle (deg; negative = arm above horizontal)",
    "limits.actuator_max_deg": "highest actuator angle (deg)",
    "limits.plate_travel_max": "largest relative sub-platform travel (m); yaw limit = ratio * travel",
    "limits.ball_joint_max_deg": "largest forearm angle from the plate normal (deg)",
    "limits.workspace_radius": "declared working cylinder radius (m, robot_base)",
    "limits.workspace_z_min": "working cylinder bottom (m, robot_base)",
    "limits.workspace_z_max": "working cylinder top (m, robot_base)",
    "path.s_ab": "lift A -> B (m), article 0.4",
    "path.s_bc": "transfer B -> C (m), article 1.0",
    "path.s_cd": "lower C -> D (m), article 0.4",
    "path.place_mode": "offset: C = B + s_bc * place_direction; fixed: C above place_xy",
    "path.place_direction": "xy direction of the transfer in place_mode offset",
    "path.place_xy": "tray position (world, m) in place_mode fixed",
    "path.home": "where the robot waits (world, m)",
    "motion.profile": "poly345 (Eq 36) | ruckig | ruckig_blended",
    "motion.a_max": "peak acceleration (m/s^2), article 6",
    "motion.v_max": "peak speed (m/s), ruckig profiles",
    "motion.jerk_max": "jerk limit (m/s^3), ruckig profiles; 0 = none",
    "motion.yaw_acc_max": "peak angular acceleration of the tool yaw (rad/s^2)",
    "motion.blend_max_deviation": "largest corner cut of ruckig_blended (m)",
    "motion.control_rate": "trajectory sampling and state publication rate (Hz, simulated time)",
    "motion.grasp_time": "closing the fingers (s)",
    "motion.release_time": "T_d of Eq 37: releasing a cluster (s)",
    "cycle.time_scale": "wall seconds per simulated second: 1 real time, 0 as fast as possible",
    "cycle.batches": "batches to run, 0 = forever",
    "cycle.family": "scene family of the world generator",
    "cycle.seed": "world seed (with the batch id)",
    "cycle.n_clusters": "clusters per batch, 0 = the family's own number",
    "cycle.reevaluate_after_each_pick": "closed loop: re-render and re-rank the pile after every successful pick "
                                        "(article, Eq 37); false: one evaluation per batch",
    "cycle.conveyor_transport_time": "MOVING time until the next batch is at the evaluation position (s)",
    "cycle.resume_time": "RESUMING time (s)",
    "cycle.target_timeout": "wall seconds to wait for targets before the frame is published again",
    "cycle.evaluation_retries": "frames published again while no targets come (evaluator outage) before the "
                                "batch is given up; the outage limit is target_timeout x (retries + 1)",
    "cycle.grasp_match_tolerance": "largest distance from a target's grasp point to the cluster's true stalk (m); "
                                   "also two targets this close grasp the same cluster",
    "cycle.match_mode": "id: target cluster id = world id (+ stalk check); id_then_nearest: else by the "
                        "grasp point; nearest_stalk: by the grasp point only",
    "cycle.max_attempts": "grasps per cluster and batch (a retry needs another pose or a changed pile)",
    "cycle.second_looks": "when no target of the newest frame is acceptable while clusters remain, take up to this "
                          "many fresh frames of the unchanged pile before the belt resumes (reset by every "
                          "successful pick; 0 = resume at once)",
    "cycle.max_picks_per_batch": "per-batch budget of grasps, 0 = no limit",
    "cycle.max_batch_time": "per-batch budget: simulated s from the belt stop after which no pick starts, 0 = none",
    "cycle.retry_min_shift": "a retry's grasp point must lie this far from a failed one (m) ...",
    "cycle.retry_min_yaw_deg": "... or its yaw differ this much (deg), unless a pick changed the pile since",
    "cycle.collision_retry_min_shift": "after a finger collision, a retry on the same pile must move the grasp point "
                                       "this far (m) whatever its yaw (0 = the rule above only)",
    "cycle.pile_order": "each frame's accepted targets: one goes after every accepted target that perception sees "
                        "lying on it (GraspTarget.lying_on_it, higher along their shared border), the evaluator's "
                        "order otherwise (false: the evaluator's order only)",
    "cycle.pile_order_unpublished": "with cycle.pile_order: of the targets no accepted target lies on, those that "
                                    "no unpublished region (a cluster seen without a visible stalk, "
                                    "GraspTarget.unpublished_lying_on_it) lies on go first: taking the others "
                                    "drops that cluster",
    "cycle.retry_alternatives": "a retry of a failed pose takes the target's first published alternative pose that "
                                "differs from every failed one; after a failure that alternative is tried once the "
                                "frame's other targets are used up",
    "cycle.retry_same_pose_after_change": "once a pick has changed the pile, a failed pose may be tried again as it is "
                                          "(false: its alternative is preferred then too)",
    "cycle.defer_predicted_failures": "targets whose published grasp-planner score says the pose misses a margin "
                                      "(by more than defer_margin_miss_mm) are tried after the frame's others",
    "cycle.defer_margin_miss_mm": "planner score (mm) below minus this counts as a predicted failure",
    "cycle.predicted_failure_attempts": "grasps per cluster and batch at poses whose published grasp-planner score "
                                        "is below -predicted_failure_margin_mm (the planner predicts a missed "
                                        "margin); further such poses are refused (max_attempts still applies); "
                                        "0 = such poses are never grasped",
    "cycle.predicted_failure_margin_mm": "planner score (mm) below minus this makes a pose a predicted failure for "
                                         "predicted_failure_attempts (5 mm: above SGBM's ~4.4 mm low bias at "
                                         "berry tops)",
    "cycle.pinned_retry_area_change": "a cluster that failed as pinned (held, not lifted) and is seen after a pick "
                                      "with its visible area (GraspTarget.visible_area_px) within this share of "
                                      "that at the failure is tried only when no other target of the frame can go: "
                                      "a cluster freed from what lay on it is seen larger (0 = retried after any "
                                      "pick; an unknown area, 0, is retried)",
    "cycle.empty_grasp_radius": "no grasp within this distance (m) of one that closed on no stalk "
                                "(FAILED_NOT_FOUND: a stalk perception saw that is not there) until a pick changes "
                                "the pile; 0 = off",
    "cycle.retry_order": "order of a frame's accepted targets: priority (the evaluator's) or fresh_first (clusters "
                         "that have not failed in this batch first, each group in the evaluator's order)",
    "gripper.finger_width_mm": "g: finger width (mm)",
    "gripper.finger_length_mm": "l: finger length along the stalk (mm)",
    "gripper.opening_width_mm": "w: opening between the fingers (mm)",
    "gripper.finger_height_mm": "h: finger height (mm)",
    "outcome.collision_radius_scale": "berry bounding-sphere scale in the finger sweep test",
    "outcome.finger_tip_margin_mm": "fingertips close this far below the stalk's underside (mm)",
    "outcome.min_stalk_clearance_mm": "stalk underside above the belt needed to hold it (mm)",
    "outcome.min_held_stalk_mm": "stalk length that must lie between the fingers (mm)",
    "outcome.check_own_berries": "fingers touching the cluster's own berries count as stalk too short",
    "outcome.pin_radius_mm": "upper berries this close (xy) above B pin the cluster (mm)",
    "outcome.pin_mass_ratio": "mass resting on a cluster above this ratio of its own pins it",
}
READ_ONLY_PREFIXES = ("geometry.", "limits.", "motion.control_rate", "cycle.time_scale")
CHOICES = {"path.place_mode": PLACE_MODES, "motion.profile": PROFILES, "cycle.match_mode": MATCH_MODES,
           "cycle.retry_order": RETRY_ORDERS}

# The node's own parameters (not part of the robot config).
NODE_PARAMS = (
    ParamSpec("render.enabled", True, "render and publish the stereo pair at each evaluation"),
    ParamSpec("render.width", 0, "rendered width (px), 0 = the camera's", 0, 8192),
    ParamSpec("render.height", 0, "rendered height (px), 0 = the camera's", 0, 8192),
    ParamSpec("render.noise", True, "sensor noise in the rendered images"),
    ParamSpec("render.shadows", True, "shadows in the rendered images"),
    ParamSpec("render.image_reliability", "reliable",
              "images and camera_info: reliable (REP-2003: a driver offers reliable, so best-effort and reliable "
              "readers such as RViz both match) or best_effort; large frames need config/fastdds_large_data.xml; "
              "read at start-up",
              choices=("best_effort", "reliable"), read_only=True),
    ParamSpec("render.publish_gap", 0.1, "wall seconds between the left and the right image of a frame", 0.0, 60.0),
    ParamSpec("render.wait_for_subscribers", 30.0,
              "wall seconds a rendered frame waits for its readers (both images or the ground truth) and for a "
              "/fce/grasp_targets publisher to be matched before it is published anyway", 0.0, 3600.0),
    ParamSpec("world_config_file", "", "world.yaml for the scene generator; empty = $GRASP_FCE_ROOT/config/world.yaml "
              "or the installed one if there is one, else the generator's defaults", read_only=True),
    ParamSpec("markers.rate", 10.0, "robot pose markers per wall second on /robot/markers, 0 = off", 0.0, 1000.0),
    ParamSpec("diagnostics.period", 1.0, "wall seconds between /diagnostics reports", 0.0, 3600.0),
)


def _robot_spec(name: str, default: object) -> ParamSpec:
    """Ranges of the robot's parameters: angles +-180 deg, workspace z +-100 m, other numbers >= 0."""
    text = DESCRIPTIONS.get(name, name)
    read_only = name.startswith(READ_ONLY_PREFIXES)
    low = high = None
    if isinstance(default, (bool, list, tuple)):
        pass
    elif isinstance(default, float) and name.startswith("limits.actuator"):
        low, high = -180.0, 180.0
    elif isinstance(default, float) and name.startswith("limits.workspace_z"):
        low, high = -100.0, 100.0
    elif isinstance(default, float):
        low, high = 0.0, 1.0e4
    elif isinstance(default, int):
        low, high = 0, 2**31 - 1
    return ParamSpec(name, default, text, low, high, choices=CHOICES.get(name), read_only=read_only)


def camera_specs() -> dict[str, ParamSpec]:
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel

    flat = flatten(StereoCameraModel.default().to_params(), "camera.")
    return {n: ParamSpec(n, v, "stereo rig (config/camera.yaml), used by the renderer", read_only=True)
            for n, v in flat.items()}


def robot_specs() -> dict[str, ParamSpec]:
    return spec_table(_robot_spec(n, v) for n, v in flat_defaults().items())


NODE_SPECS = spec_table(NODE_PARAMS)

__all__ = ["DESCRIPTIONS", "NODE_SPECS", "READ_ONLY_PREFIXES", "camera_specs", "robot_specs"]

"""robot_sim_node: the simulated sorting line (world, conveyor, 4-R(2-SS) robot) on ROS topics.

Thin glue around grasp_fce_robot_sim.robot.sorting_line.SortingLine: parameters (config/robot.yaml,
gripper.yaml, camera.yaml), a timer that advances simulated time (`cycle.time_scale` wall
seconds per simulated second; 0 = as fast as possible), rendering in a worker thread, and
conversion of events to messages. Topics (docs/interfaces.md, docs/robot.md):

  pub  /conveyor/state (ConveyorState, reliable, transient local)
       /stereo/{left,right}/image_raw, /stereo/{left,right}/camera_info (sensor data QoS)
       /sim/ground_truth (SceneTruth, reliable, transient local; same stamp as the images)
       /robot/state (RobotState), /robot/joint_states (JointState): every control period
       /robot/pick_outcome (PickOutcome), /robot/markers (MarkerArray), /diagnostics
  sub  /fce/grasp_targets (GraspTargetArray)
"""

from __future__ import annotations

import copy
import math
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from grasp_fce_msgs.msg import ConveyorState, GraspTargetArray, PickOutcome, RobotState, SceneTruth
from grasp_fce_common.parameter_file import find_config
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult
from grasp_fce_robot_sim.robot.robot_config import ConfigError, RobotConfig, config_from_flat, flat_defaults
from grasp_fce_robot_sim.robot.sorting_line import (
    BatchDone,
    ConveyorEvent,
    EvaluationRequest,
    LogEvent,
    PickReport,
    RobotSample,
    SortingLine,
)
from grasp_fce_robot_sim.robot.target_queue import Refusal, Target, TargetBatch
from grasp_fce_robot_sim.world.truth_conversion import camera_info_msg, image_msg

JOINT_NAMES = ["chain_1_actuator", "chain_2_actuator", "chain_3_actuator", "chain_4_actuator"]
WORLD_FRAME = "world"
BASE_FRAME = "robot_base"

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
    "cycle.reevaluate_after_each_pick": "re-render and wait for new targets after every successful pick",
    "cycle.conveyor_transport_time": "MOVING time until the next batch is at the evaluation position (s)",
    "cycle.resume_time": "RESUMING time (s)",
    "cycle.target_timeout": "wall seconds to wait for targets before the frame is published again",
    "cycle.evaluation_retries": "frames published again (no targets) before the batch is given up",
    "cycle.grasp_match_tolerance": "largest distance from a target's grasp point to the cluster's true stalk (m)",
    "cycle.match_mode": "id: target cluster id = world id (+ stalk check); id_then_nearest: else by the "
                        "grasp point; nearest_stalk: by the grasp point only",
    "cycle.max_attempts": "grasp attempts per cluster and batch",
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

# Node parameters that are not part of the robot config.
EXTRA_PARAMS: dict[str, tuple[Any, str]] = {
    "render.enabled": (True, "render and publish the stereo pair at each evaluation"),
    "render.width": (0, "rendered width (px), 0 = the camera's"),
    "render.height": (0, "rendered height (px), 0 = the camera's"),
    "render.noise": (True, "sensor noise in the rendered images"),
    "render.shadows": (True, "shadows in the rendered images"),
    "render.image_reliability": ("best_effort", "images and camera_info: best_effort (REP-2003 sensor data; "
                                 "large frames need config/fastdds_large_data.xml) or reliable (serves "
                                 "best-effort and reliable readers); read at start-up"),
    "render.publish_gap": (0.1, "wall seconds between the left and the right image of a frame"),
    "render.wait_for_subscribers": (5.0, "wall seconds a rendered frame waits for an image or ground-truth "
                                    "subscriber before it is published anyway (images are best effort)"),
    "world_config_file": ("", "world.yaml for the scene generator; empty = $GRASP_FCE_ROOT/config/world.yaml "
                          "or the installed one if there is one, else the generator's defaults"),
    "markers.rate": (10.0, "robot pose markers per wall second on /robot/markers, 0 = off"),
    "diagnostics.period": (1.0, "wall seconds between /diagnostics reports"),
}

# Ranges of the node's own parameters (descriptor ranges; the on-set callback checks the same).
EXTRA_RANGES: dict[str, tuple[float, float]] = {
    "render.width": (0, 8192),
    "render.height": (0, 8192),
    "render.publish_gap": (0.0, 60.0),
    "render.wait_for_subscribers": (0.0, 3600.0),
    "markers.rate": (0.0, 1000.0),
    "diagnostics.period": (0.0, 3600.0),
}


def _flat(tree: dict[str, Any], prefix: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, v in flat.items():
        parts = name.split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = v
    return out


def _camera_defaults() -> dict[str, Any]:
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel

    return _flat(StereoCameraModel.default().to_params(), "camera.")


def _float_list(v: Any) -> list[float]:
    return [float(x) for x in v]


class RobotSimNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        """kwargs go to rclpy Node (context, parameter_overrides: how the tests start it in-process)."""
        super().__init__("robot_sim_node", **kwargs)
        self._declaring = True
        self._refused_at_start: list[str] = []
        self._config = RobotConfig()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._declare_all()
        self._declaring = False
        try:
            self._config = config_from_flat({n: self._param(n) for n in flat_defaults()})
        except ConfigError as exc:
            self.get_logger().error(f"invalid robot parameters, using the defaults instead: {exc}")
            self._config = RobotConfig()

        self._camera = self._load_camera()
        self._world_config = self._load_world_config()
        self._renderer = None
        self._render_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="render")
        self._render_job: Future | None = None
        self._render_queue: list[EvaluationRequest] = []
        self._render_done_wall: float | None = None
        self._outbox: list[tuple[float, Any, Any]] = []
        self._outbox_req: tuple[EvaluationRequest, bool] | None = None
        self._warned: set[str] = set()
        # Stamp of the first frame that shows the world as it is now (new batch or after a pick); an
        # array stamped before it answers a world that has changed since (re-evaluation) -> stale.
        self._world_key: tuple[int, tuple[int, ...]] | None = None
        self._world_stamp_ns = 0

        self.line = SortingLine(self._config, self._make_world)

        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Sensor-data history (keep last 5, volatile). Reliable by default: a reliable writer still serves
        # best-effort readers, and reliable readers then get every frame; on this machine best-effort
        # frames above ~256 KB were mostly lost (docs/robot.md).
        image_rel = (ReliabilityPolicy.RELIABLE if self._param("render.image_reliability") == "reliable"
                     else qos_profile_sensor_data.reliability)
        sensor = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=image_rel,
                            durability=qos_profile_sensor_data.durability)
        self.pub_conveyor = self.create_publisher(ConveyorState, "/conveyor/state", latched)
        self.pub_truth = self.create_publisher(SceneTruth, "/sim/ground_truth", latched)
        self.pub_left = self.create_publisher(Image, "/stereo/left/image_raw", sensor)
        self.pub_right = self.create_publisher(Image, "/stereo/right/image_raw", sensor)
        self.pub_left_info = self.create_publisher(CameraInfo, "/stereo/left/camera_info", sensor)
        self.pub_right_info = self.create_publisher(CameraInfo, "/stereo/right/camera_info", sensor)
        self.pub_state = self.create_publisher(RobotState, "/robot/state", reliable)
        self.pub_joints = self.create_publisher(JointState, "/robot/joint_states", reliable)
        self.pub_outcome = self.create_publisher(PickOutcome, "/robot/pick_outcome", reliable)
        self.pub_markers = self.create_publisher(MarkerArray, "/robot/markers", reliable)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", reliable)
        self.create_subscription(GraspTargetArray, "/fce/grasp_targets", self._on_targets, reliable)

        self._counts = {"success": 0, "failed": 0, "refused": 0, "batches": 0}
        self._last_batch: BatchDone | None = None
        self._last_marker_wall = 0.0
        self._last_diag_wall = 0.0
        rate = self._config.motion.control_rate
        scale = self._config.cycle.time_scale
        self._steps_per_tick = 1 if scale > 0 else 5
        period = max(1e-3, scale / rate)
        self._timer = self.create_timer(period, self._on_tick)
        self.get_logger().info(
            f"robot_sim_node: profile {self._config.motion.profile}, a_max {self._config.motion.a_max} m/s^2, "
            f"family {self._config.cycle.family}, seed {self._config.cycle.seed}, batches "
            f"{self._config.cycle.batches or 'forever'}, time_scale {scale}, control rate {rate} Hz")

    # --- parameters ---------------------------------------------------------------------------------
    def _declare_all(self) -> None:
        for name, default in flat_defaults().items():
            desc = ParameterDescriptor(description=DESCRIPTIONS.get(name, name),
                                       read_only=name.startswith(READ_ONLY_PREFIXES))
            if isinstance(default, float) and name.startswith("limits.actuator"):
                desc.floating_point_range = [FloatingPointRange(from_value=-180.0, to_value=180.0, step=0.0)]
            elif isinstance(default, float) and name.startswith("limits.workspace_z"):
                desc.floating_point_range = [FloatingPointRange(from_value=-100.0, to_value=100.0, step=0.0)]
            elif isinstance(default, float) and not name.startswith("geometry.chain"):
                desc.floating_point_range = [FloatingPointRange(from_value=0.0, to_value=1.0e4, step=0.0)]
            elif isinstance(default, int) and not isinstance(default, bool):
                desc.integer_range = [IntegerRange(from_value=0, to_value=2**31 - 1, step=1)]
            self._declare(name, default, desc)
        for name, (default, text) in EXTRA_PARAMS.items():
            desc = ParameterDescriptor(description=text)
            if name in EXTRA_RANGES:
                lo, hi = EXTRA_RANGES[name]
                if isinstance(default, int):
                    desc.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
                else:
                    desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                                    step=0.0)]
            self._declare(name, default, desc)
        for name, default in _camera_defaults().items():
            self._declare(name, default, ParameterDescriptor(
                description="stereo rig (config/camera.yaml), used by the renderer", read_only=True))

    def _declare(self, name: str, default: Any, desc: ParameterDescriptor) -> None:
        """Declare one parameter; a refused override (parameter file, -p) is logged and the default kept.

        rclpy raises when the on-set callback or the descriptor's range refuses an override at
        declaration, which would kill the node with a traceback; a bad value in a parameter file must
        instead name the parameter and let the line run (house rule).
        """
        try:
            self.declare_parameter(name, default, desc)
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            reason = exc.args[0] if exc.args else str(exc)
            self.get_logger().error(f"parameter {name}: refused the value given at start-up ({reason}); "
                                    f"using the default {default!r}")
            self._refused_at_start.append(name)
            self.declare_parameter(name, default, desc, ignore_override=True)

    def _param(self, name: str) -> Any:
        v = self.get_parameter(name).value
        return list(v) if isinstance(v, (list, tuple)) or type(v).__name__ == "array" else v

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        known = set(flat_defaults())
        robot = {p.name: (list(p.value) if not isinstance(p.value, (str, bool, int, float)) else p.value)
                 for p in params if p.name in known}
        for p in params:
            if p.name in EXTRA_PARAMS:
                default = EXTRA_PARAMS[p.name][0]
                if type(p.value) is not type(default) and not (isinstance(default, float)
                                                               and isinstance(p.value, int)):
                    return SetParametersResult(successful=False,
                                               reason=f"{p.name}: expected {type(default).__name__}")
                if p.name == "render.image_reliability" and p.value not in ("reliable", "best_effort"):
                    return SetParametersResult(successful=False,
                                               reason="render.image_reliability: reliable or best_effort")
                if p.name in ("render.width", "render.height") and not 0 <= p.value <= 8192:
                    return SetParametersResult(successful=False, reason=f"{p.name}: must be 0..8192")
                if p.name in ("markers.rate", "diagnostics.period", "render.wait_for_subscribers",
                                                  "render.publish_gap") and p.value < 0:
                    return SetParametersResult(successful=False, reason=f"{p.name}: must be >= 0")
        if not robot:
            return SetParametersResult(successful=True)
        if self._declaring:
            # One value at a time: refuse what is wrong in itself; cross-checks run once all are declared.
            for name, value in robot.items():
                try:
                    config_from_flat({name: value})
                except ConfigError as exc:
                    if str(exc).startswith(name) or "expected" in str(exc):
                        return SetParametersResult(successful=False, reason=str(exc))
            return SetParametersResult(successful=True)
        current = {n: self._param(n) for n in known}
        current.update(robot)
        try:
            new = config_from_flat(current)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._config = new
        self.line.config = new           # used from the next pick / batch on
        self.line.queue.max_attempts = new.cycle.max_attempts
        return SetParametersResult(successful=True)

    # --- world and camera ---------------------------------------------------------------------------
    def _load_camera(self) -> Any:
        from grasp_fce_perception.stereo_camera_model import StereoCameraModel

        flat = {n: self._param(n) for n in _camera_defaults()}
        try:
            return StereoCameraModel.from_params(_nest(flat)["camera"])
        except Exception as exc:  # invalid camera block: keep running with the project rig
            self.get_logger().error(f"camera parameters invalid ({exc}); using the default rig")
            return StereoCameraModel.default()

    def _load_world_config(self) -> Any:
        path = self._param("world_config_file")
        if not path:  # the checkout's file, the installed one, or the generator's defaults
            found = find_config("world.yaml", "grasp_fce_robot_sim")
            path = str(found) if found else ""
        if not path:
            return None
        try:
            from grasp_fce_robot_sim.world.scene_generator import load_world_config

            return load_world_config(path)
        except Exception as exc:
            self.get_logger().error(f"world config {path}: {exc}; using the generator's defaults")
            return None

    def _make_world(self, batch_id: int) -> Any:
        from grasp_fce_robot_sim.world.scene_generator import generate_batch

        c = self._config.cycle
        return generate_batch(c.family, c.seed, batch_id, c.n_clusters or None, config=self._world_config)

    # --- rendering (worker thread) --------------------------------------------------------------------
    def _render(self, req: EvaluationRequest, world: Any, tool_world: np.ndarray, tool_yaw: float) -> tuple:
        """Images (or None) and the SceneTruth of a world snapshot; runs in the worker thread."""
        frame = None
        if self._param("render.enabled"):
            from grasp_fce_robot_sim.world.renderer import RenderOptions, StereoRenderer

            if self._renderer is None:
                w, h = int(self._param("render.width")), int(self._param("render.height"))
                opts = RenderOptions(width=w or None, height=h or None, noise=bool(self._param("render.noise")),
                                     shadows=bool(self._param("render.shadows")))
                self._renderer = StereoRenderer(self._camera, opts)
            frame = self._renderer.render(world, req.frame_index)
        truth = None
        try:
            from grasp_fce_robot_sim.world import true_factors
            from grasp_fce_robot_sim.world.ground_truth import scene_ground_truth
            from grasp_fce_robot_sim.world.truth_conversion import scene_truth_msg

            g = self._config.gripper
            gripper = true_factors.GripperGeometry(g.finger_width_mm, g.finger_length_mm, g.opening_width_mm,
                                                   g.finger_height_mm)
            pose = true_factors.ToolPose(float(tool_world[0]), float(tool_world[1]), float(tool_world[2]),
                                         float(tool_yaw))
            gt = scene_ground_truth(world, gripper, self._camera, frame, pose)
            truth = scene_truth_msg(gt, 0, WORLD_FRAME)
        except ImportError as exc:
            truth = exc
        return frame, truth

    def _start_render(self) -> None:
        if self._render_job is not None or not self._render_queue:
            return
        req = self._render_queue.pop(0)
        snapshot = copy.deepcopy(req.world)
        s = self.line.sample()
        self._render_job = self._render_pool.submit(self._render, req, snapshot, s.position, s.yaw)
        self._render_req = req
        self._render_key = (int(req.batch_id), tuple(getattr(snapshot, "removed", ())))

    def _finish_render(self) -> None:
        job = self._render_job
        if job is None or not job.done():
            return
        req = self._render_req
        if self._render_done_wall is None:
            self._render_done_wall = time.monotonic()
        listeners = (self.pub_left.get_subscription_count() + self.pub_truth.get_subscription_count()
                     + self.pub_left_info.get_subscription_count())
        if not listeners and time.monotonic() - self._render_done_wall < float(
                self._param("render.wait_for_subscribers")):
            return                       # nobody to see it yet (best-effort images are not resent)
        self._render_job = None
        self._render_done_wall = None
        try:
            frame, truth = job.result()
        except Exception as exc:  # a rendering failure must not stop the line
            self.get_logger().error(f"batch {req.batch_id}: rendering failed: {exc!r}")
            frame, truth = None, None
        stamp = self.get_clock().now().to_msg()
        key = self._render_key
        if key != self._world_key:       # a repeated frame of an unchanged world keeps the older stamp
            self._world_key = key
            self._world_stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        now = time.monotonic()
        gap = float(self._param("render.publish_gap"))
        if isinstance(truth, Exception):
            self._warn_once("truth", f"ground truth not published: {truth}")
        elif truth is not None:
            truth.header.stamp = stamp
            truth.family = str(self._config.cycle.family)
            self._outbox.append((now, self.pub_truth, truth))
        if frame is not None:
            cam = frame.camera
            sides = ((self.pub_left, self.pub_left_info, frame.left, cam.left),
                     (self.pub_right, self.pub_right_info, frame.right, cam.right))
            for k, (pub, info_pub, rgb, pin) in enumerate(sides):
                if rgb is None:
                    continue
                info = camera_info_msg(pin, 0, pin.frame_id)
                info.header.stamp = stamp
                img = image_msg(rgb, 0, pin.frame_id)
                img.header.stamp = stamp
                self._outbox.append((now, info_pub, info))
                # The two large best-effort images apart: a busy receiver loses fragments of back-to-back ones.
                self._outbox.append((now + k * gap, pub, img))
        self._outbox_req = (req, frame is not None)
        self._flush_outbox()

    def _flush_outbox(self) -> None:
        now = time.monotonic()
        while self._outbox and self._outbox[0][0] <= now:
            _, pub, msg = self._outbox.pop(0)
            pub.publish(msg)
        if not self._outbox and self._outbox_req is not None:
            req, with_images = self._outbox_req
            self._outbox_req = None
            self.line.evaluation_published(now)
            self.get_logger().info(f"batch {req.batch_id}: {req.reason}: published frame {req.frame_index}"
                                   + (" (images + ground truth)" if with_images else " (ground truth only)"))

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    # --- targets ------------------------------------------------------------------------------------
    def _on_targets(self, msg: GraspTargetArray) -> None:
        if self._stale_frame(msg):
            return
        base_h = self._config.geometry.base_height
        targets = []
        refused = []
        for t in msg.targets:
            p = np.array([t.grasp_point.x, t.grasp_point.y, t.grasp_point.z], dtype=float)
            frame = t.grasp_frame_id or msg.header.frame_id or WORLD_FRAME
            if frame == BASE_FRAME:
                p = p + np.array([0.0, 0.0, base_h])
            elif frame != WORLD_FRAME:
                refused.append(Refusal(Target(int(t.cluster_id), int(t.priority), p, float(t.grasp_yaw)),
                                       PickResult.REFUSED_UNREACHABLE,
                                       f"grasp frame {frame!r} unknown (world or robot_base)"))
                continue
            targets.append(Target(int(t.cluster_id), int(t.priority), p, float(t.grasp_yaw), float(t.score)))
        for r in refused:
            self._publish_outcome(PickReport(int(msg.batch_id), r.target.cluster_id, r.target.priority,
                                             r.result, r.detail))
            self.get_logger().warning(f"target cluster {r.target.cluster_id}: {r.detail}")
        batch = TargetBatch(int(msg.batch_id), tuple(targets), float(msg.evaluation_time), time.monotonic())
        self.line.submit_targets(batch, time.monotonic())
        self._drain()

    def _stale_frame(self, msg: GraspTargetArray) -> bool:
        """Refuse an array of the current batch stamped before the frame of the world as it is now.

        With cycle.reevaluate_after_each_pick a pick changes the world within one batch; targets
        computed from the frame before it name clusters that have moved or gone. The header stamp
        (copied from the images by perception and the evaluator) says which frame an array answers;
        stamp 0 (not set) is not checked, and a repeated frame of an unchanged world keeps the older
        stamp valid.
        """
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if (stamp_ns == 0 or self._world_key is None or int(msg.batch_id) not in (0, self._world_key[0])
                or stamp_ns >= self._world_stamp_ns):
            return False
        why = (f"array stamped {stamp_ns * 1e-9:.3f} s answers an older frame of batch {self._world_key[0]}: "
               f"the world changed (pick) before the frame stamped {self._world_stamp_ns * 1e-9:.3f} s")
        for t in msg.targets:
            self._publish_outcome(PickReport(int(msg.batch_id), int(t.cluster_id), int(t.priority),
                                             PickResult.REFUSED_STALE, why))
        self.get_logger().warning(f"targets refused: {why}")
        return True

    # --- time -----------------------------------------------------------------------------------------
    def _on_tick(self) -> None:
        dt = 1.0 / self._config.motion.control_rate
        wall = time.monotonic()
        for _ in range(self._steps_per_tick):
            self.line.tick(dt, wall)
            self._drain()
            if self._render_queue or self._render_job is not None:
                break
        self._flush_outbox()
        if self._outbox_req is None:
            self._finish_render()
        self._start_render()
        self._publish_state(self.line.sample())
        rate = float(self._param("markers.rate"))
        if rate > 0 and wall - self._last_marker_wall >= 1.0 / rate:
            self._last_marker_wall = wall
            self._publish_markers(self.line.sample())
        period = float(self._param("diagnostics.period"))
        if period > 0 and wall - self._last_diag_wall >= period:
            self._last_diag_wall = wall
            self._publish_diagnostics()

    def _drain(self) -> None:
        events, self.line.events = self.line.events, []
        for ev in events:
            if isinstance(ev, ConveyorEvent):
                self._publish_conveyor(ev)
            elif isinstance(ev, EvaluationRequest):
                self._render_queue.append(ev)
            elif isinstance(ev, PickReport):
                self._publish_outcome(ev)
            elif isinstance(ev, LogEvent):
                self._log(ev)
            elif isinstance(ev, BatchDone):
                self._last_batch = ev
                self._counts["batches"] += 1
                self._publish_diagnostics()
        self._start_render()

    def _log(self, ev: LogEvent) -> None:
        # rclpy wants one severity per call site, hence three calls.
        if ev.level == "error":
            self.get_logger().error(ev.text)
        elif ev.level == "warn":
            self.get_logger().warning(ev.text)
        else:
            self.get_logger().info(ev.text)

    # --- publishing -----------------------------------------------------------------------------------
    def _header(self, frame: str) -> Header:
        return Header(stamp=self.get_clock().now().to_msg(), frame_id=frame)

    def _publish_conveyor(self, ev: ConveyorEvent) -> None:
        m = ConveyorState()
        m.header = self._header(WORLD_FRAME)
        m.state = int(ev.transition.state)
        m.batch_id = int(ev.transition.batch_id)
        m.clusters_remaining = int(ev.clusters_remaining)
        m.detail = ev.transition.detail
        self.pub_conveyor.publish(m)

    def _publish_outcome(self, ev: PickReport) -> None:
        m = PickOutcome()
        m.header = self._header(WORLD_FRAME)
        m.batch_id = int(ev.batch_id)
        m.cluster_id = int(ev.cluster_id)
        m.priority = int(ev.priority)
        m.result = int(ev.result)
        m.success = ev.result == 0
        m.damaged_cluster_ids = [int(i) for i in ev.damaged]
        m.cycle_time = float(ev.cycle_time)
        m.detail = ev.detail
        key = "success" if m.success else ("refused" if 5 <= m.result <= 7 else "failed")
        self._counts[key] += 1
        self.pub_outcome.publish(m)

    def _publish_state(self, s: RobotSample) -> None:
        base_h = self._config.geometry.base_height
        st = RobotState()
        st.header = self._header(BASE_FRAME)
        st.joint_names = list(JOINT_NAMES)
        st.joint_positions = _float_list(s.joints)
        st.joint_velocities = _float_list(s.joint_velocities)
        st.tool_position = Point(x=float(s.position[0]), y=float(s.position[1]), z=float(s.position[2] - base_h))
        st.tool_yaw = float(s.yaw)
        st.phase = int(s.phase)
        st.batch_id = int(s.batch_id)
        st.cluster_id = int(s.cluster_id)
        self.pub_state.publish(st)
        js = JointState()
        js.header = st.header
        js.name = list(JOINT_NAMES)
        js.position = st.joint_positions
        js.velocity = st.joint_velocities
        self.pub_joints.publish(js)

    def _publish_markers(self, s: RobotSample) -> None:
        kin = self.line.kin
        try:
            sol = kin.inverse(kin.pose_from_world(s.position, s.yaw))
        except Exception:  # between valid samples the pose is always reachable; skip rather than fail
            return
        h = np.array([0.0, 0.0, self._config.geometry.base_height])
        header = self._header(WORLD_FRAME)
        arr = MarkerArray()
        arr.markers.append(Marker(header=header, action=Marker.DELETEALL))
        lines = Marker(header=header, ns="robot", id=1, type=Marker.LINE_LIST, action=Marker.ADD)
        lines.scale.x = 0.015
        lines.color = ColorRGBA(r=0.8, g=0.8, b=0.85, a=1.0)
        lines.pose.orientation.w = 1.0
        for a, e, c in zip(kin.actuators + h, sol.elbows + h, sol.attachments + h, strict=True):
            lines.points += [Point(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                             Point(x=float(e[0]), y=float(e[1]), z=float(e[2])),
                             Point(x=float(e[0]), y=float(e[1]), z=float(e[2])),
                             Point(x=float(c[0]), y=float(c[1]), z=float(c[2]))]
        arr.markers.append(lines)
        tool = Marker(header=header, ns="robot", id=2, type=Marker.CYLINDER, action=Marker.ADD)
        tool.pose.position = Point(x=float(s.position[0]), y=float(s.position[1]), z=float(s.position[2]))
        tool.pose.orientation.z = math.sin(s.yaw / 2.0)
        tool.pose.orientation.w = math.cos(s.yaw / 2.0)
        tool.scale.x, tool.scale.y, tool.scale.z = 0.04, 0.02, 0.03
        tool.color = ColorRGBA(r=0.9, g=0.4, b=0.1, a=1.0)
        arr.markers.append(tool)
        self.pub_markers.publish(arr)

    def _publish_diagnostics(self) -> None:
        st = DiagnosticStatus(name="robot_sim_node: sorting line", hardware_id="simulated 4-R(2-SS) robot")
        st.level = DiagnosticStatus.OK
        st.message = f"belt {self.line.conveyor.state.name}, batch {self.line.conveyor.batch_id}"
        values = {
            "sim_time_s": f"{self.line.sim_time:.3f}",
            "batches_done": str(self._counts["batches"]),
            "picks_success": str(self._counts["success"]),
            "picks_failed": str(self._counts["failed"]),
            "targets_refused": str(self._counts["refused"]),
            "profile": self._config.motion.profile,
        }
        if self._last_batch is not None:
            t = self._last_batch.timing
            cycles = t.pick_cycle_times
            values["last_batch"] = t.summary()
            values["mean_cycle_time_s"] = f"{(sum(cycles) / len(cycles)):.3f}" if cycles else "n/a"
            values["last_batch_stop_s"] = f"{t.stop_duration:.3f}"
        check = self.line.last_eq37
        if check is not None:
            values["eq37_t_eval_s"] = f"{check.t_eval:.3f}"
            values["eq37_window_s"] = f"{check.window:.3f}"
            values["eq37"] = check.message()
            if not check.ok:
                st.level = DiagnosticStatus.WARN
                st.message += f"; {check.message()}"
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray(header=self._header(""), status=[st])
        self.pub_diag.publish(arr)

    def destroy_node(self) -> None:
        self._render_pool.shutdown(wait=True, cancel_futures=True)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    try:
        rclpy.init(args=args)
    except RuntimeError as error:  # rclpy's RCLError, e.g. a --params-file that is not valid YAML
        print(f"robot_sim_node: cannot start: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    node = None
    try:
        node = RobotSimNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()

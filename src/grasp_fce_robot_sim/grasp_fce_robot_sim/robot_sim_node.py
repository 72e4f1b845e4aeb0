"""robot_sim_node: the simulated sorting line (world, conveyor, 4-R(2-SS) robot) on ROS topics.

Glue around grasp_fce_robot_sim.robot.sorting_line.SortingLine (everything that decides): the
parameter table (node/parameters.py), a timer that advances simulated time (`cycle.time_scale`
wall seconds per simulated second; 0 = as fast as possible), frames rendered and published by
node/frame_publisher.py, the stale-frame rule (node/frame_stamps.py) and the message
conversions (node/ros_messages.py). Topics (docs/interfaces.md, docs/robot.md):

  pub  /conveyor/state (ConveyorState, reliable, transient local)
       /stereo/{left,right}/image_raw, /stereo/{left,right}/camera_info (sensor data QoS)
       /sim/ground_truth (SceneTruth, reliable, transient local; same stamp as the images)
       /robot/state (RobotState), /robot/joint_states (JointState): every control period
       /robot/pick_outcome (PickOutcome), /robot/markers (MarkerArray), /diagnostics
  sub  /fce/grasp_targets (GraspTargetArray)

A bad start-up value (out of range, wrong type, failing the config check, an unreadable world
or camera configuration) stops the node with the reason and exit status 2, as the other nodes.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from grasp_fce_common.node_main import StartupError, run_node
from grasp_fce_common.parameter_file import find_config, nest
from grasp_fce_common.ros_parameters import descriptor
from grasp_fce_msgs.msg import ConveyorState, GraspTargetArray, PickOutcome, RobotState, SceneTruth
from grasp_fce_robot_sim.node import ros_messages as rm
from grasp_fce_robot_sim.node.frame_publisher import FramePublisher
from grasp_fce_robot_sim.node.frame_stamps import FrameStamps, world_key
from grasp_fce_robot_sim.node.parameters import NODE_SPECS, camera_specs, robot_specs
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult
from grasp_fce_robot_sim.robot.robot_config import ConfigError, config_from_flat
from grasp_fce_robot_sim.robot.sorting_line import (
    BatchDone,
    ConveyorEvent,
    EvaluationRequest,
    LogEvent,
    PickReport,
    SortingLine,
    queue_settings,
)
from grasp_fce_robot_sim.robot.target_queue import TargetBatch
from grasp_fce_robot_sim.world.truth_conversion import camera_info_msg, image_msg

WORLD_FRAME, BASE_FRAME = rm.WORLD_FRAME, rm.BASE_FRAME


class RobotSimNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        """kwargs go to rclpy Node (context, parameter_overrides: how the tests start it in-process).
        Raises StartupError naming every refused start-up value."""
        super().__init__("robot_sim_node", **kwargs)
        self._robot_specs = robot_specs()
        self._declaring = True
        self._refused_at_start: list[str] = []        # names
        self._refusal_reasons: list[str] = []
        self.add_on_set_parameters_callback(self._on_set_parameters)
        for specs in (self._robot_specs, NODE_SPECS, camera_specs()):
            for spec in specs.values():
                self._declare(spec)
        self._declaring = False
        if self._refused_at_start:
            raise StartupError("; ".join(self._refusal_reasons))
        try:
            self._config = config_from_flat({n: self._param(n) for n in self._robot_specs})
        except ConfigError as exc:
            raise StartupError(f"invalid robot parameters: {exc}") from None
        self._camera = self._load_camera()
        self._world_config = self._load_world_config()
        self._renderer = None
        self._stamps = FrameStamps()
        self._frames = FramePublisher(self._render, self._readers_matched, self._frame_messages,
                                      self._frame_published, lambda: float(self._param("render.wait_for_subscribers")))
        self.line = SortingLine(self._config, self._make_world)
        self.line.stale_reason = lambda b: self._stale_reason(b.batch_id, b.stamp_ns)

        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Sensor-data history (keep last 5, volatile), best effort by default (docs/robot.md, image QoS).
        image_rel = (ReliabilityPolicy.RELIABLE if self._param("render.image_reliability") == "reliable"
                     else qos_profile_sensor_data.reliability)
        sensor = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=image_rel,
                            durability=qos_profile_sensor_data.durability)
        self.pub_conveyor = self.create_publisher(ConveyorState, "conveyor/state", latched)
        self.pub_truth = self.create_publisher(SceneTruth, "sim/ground_truth", latched)
        self.pub_left = self.create_publisher(Image, "stereo/left/image_raw", sensor)
        self.pub_right = self.create_publisher(Image, "stereo/right/image_raw", sensor)
        self.pub_left_info = self.create_publisher(CameraInfo, "stereo/left/camera_info", sensor)
        self.pub_right_info = self.create_publisher(CameraInfo, "stereo/right/camera_info", sensor)
        self.pub_state = self.create_publisher(RobotState, "robot/state", reliable)
        self.pub_joints = self.create_publisher(rm.JointState, "robot/joint_states", reliable)
        self.pub_outcome = self.create_publisher(PickOutcome, "robot/pick_outcome", reliable)
        self.pub_markers = self.create_publisher(rm.MarkerArray, "robot/markers", reliable)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", reliable)
        self.sub_targets = self.create_subscription(GraspTargetArray, "fce/grasp_targets", self._on_targets,
                                                    reliable)

        self._counts = {"success": 0, "failed": 0, "refused": 0, "batches": 0}
        self._last_batch: BatchDone | None = None
        self._last_marker_wall = 0.0
        self._last_diag_wall = 0.0
        rate = self._config.motion.control_rate
        scale = self._config.cycle.time_scale
        self._steps_per_tick = 1 if scale > 0 else 5
        self._timer = self.create_timer(max(1e-3, scale / rate), self._on_tick)
        c = self._config.cycle
        self.get_logger().info(
            f"robot_sim_node: {'closed loop' if c.reevaluate_after_each_pick else 'open loop'}, profile "
            f"{self._config.motion.profile}, a_max {self._config.motion.a_max} m/s^2, family {c.family}, seed "
            f"{c.seed}, batches {c.batches or 'forever'}, max_attempts {c.max_attempts}, time_scale {scale}, "
            f"control rate {rate} Hz")

    # --- parameters ---------------------------------------------------------------------------------
    def _declare(self, spec: Any) -> None:
        """Declare one parameter; a refused start-up value is collected (StartupError names them all)."""
        try:
            self.declare_parameter(spec.name, spec.ros_default(), descriptor(spec))
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            reason = exc.args[0] if exc.args else str(exc)
            self._refused_at_start.append(spec.name)
            self._refusal_reasons.append(f"parameter {spec.name}: {reason}")
            self.declare_parameter(spec.name, spec.ros_default(), descriptor(spec), ignore_override=True)

    def _param(self, name: str) -> Any:
        v = self.get_parameter(name).value
        return list(v) if isinstance(v, (list, tuple)) or type(v).__name__ == "array" else v

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        robot = {}
        for p in params:
            value = list(p.value) if not isinstance(p.value, (str, bool, int, float)) else p.value
            spec = self._robot_specs.get(p.name) or NODE_SPECS.get(p.name)
            if spec is not None:
                reason = spec.check(value)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
            if p.name in self._robot_specs:
                robot[p.name] = value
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
        current = {n: self._param(n) for n in self._robot_specs}
        current.update(robot)
        try:
            new = config_from_flat(current)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._config = new
        self.line.config = new           # used from the next pick / batch on
        self.line.queue.configure(**queue_settings(new.cycle))
        return SetParametersResult(successful=True)

    # --- world and camera ---------------------------------------------------------------------------
    def _load_camera(self) -> Any:
        from grasp_fce_perception.stereo_camera_model import StereoCameraModel

        flat = {n: self._param(n) for n in camera_specs()}
        try:
            return StereoCameraModel.from_params(nest(flat)["camera"])
        except Exception as exc:
            raise StartupError(f"camera parameters invalid: {exc}") from None

    def _load_world_config(self) -> Any:
        path = self._param("world_config_file")
        if not path:  # the checkout's file, the installed one, or the generator's defaults
            found = find_config("world.yaml", "grasp_fce_robot_sim")
            path = str(found) if found else ""
        if not path:
            return None
        from grasp_fce_robot_sim.world.scene_generator import load_world_config

        try:
            return load_world_config(path)
        except Exception as exc:
            raise StartupError(f"world config {path}: {exc}") from None

    def _make_world(self, batch_id: int) -> Any:
        from grasp_fce_robot_sim.world.scene_generator import generate_batch

        c = self._config.cycle
        return generate_batch(c.family, c.seed, batch_id, c.n_clusters or None, config=self._world_config)

    # --- frames -----------------------------------------------------------------------------------------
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
        from grasp_fce_robot_sim.world import true_factors
        from grasp_fce_robot_sim.world.ground_truth import scene_ground_truth
        from grasp_fce_robot_sim.world.truth_conversion import scene_truth_msg

        gripper = self._config.gripper     # the one GripperGeometry
        pose = true_factors.ToolPose(float(tool_world[0]), float(tool_world[1]), float(tool_world[2]),
                                     float(tool_yaw))
        gt = scene_ground_truth(world, gripper, self._camera, frame, pose)
        return frame, scene_truth_msg(gt, 0, WORLD_FRAME)

    def _readers_matched(self) -> bool:
        """Both images (perception) or the ground truth have a reader, and the targets a publisher."""
        images = self.pub_left.get_subscription_count() > 0 and self.pub_right.get_subscription_count() > 0
        readers = images or self.pub_truth.get_subscription_count() > 0
        return readers and self.sub_targets.get_publisher_count() > 0

    def _frame_messages(self, req: EvaluationRequest, frame: Any, truth: Any, now: float, key: tuple) -> list:
        stamp = self.get_clock().now().to_msg()
        self._stamps.published(key, stamp.sec * 1_000_000_000 + stamp.nanosec)
        gap = float(self._param("render.publish_gap"))
        out = []
        if truth is not None:
            truth.header.stamp = stamp
            truth.family = str(self._config.cycle.family)
            out.append((now, self.pub_truth, truth))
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
                out.append((now + k * gap, info_pub, info))
                out.append((now + k * gap, pub, img))
        return out

    def _frame_published(self, req: EvaluationRequest, with_images: bool, wall: float) -> None:
        self.line.evaluation_published(wall)
        self.get_logger().info(f"batch {req.batch_id}: {req.reason}: published frame {req.frame_index}"
                               + (" (images + ground truth)" if with_images else " (ground truth only)"))

    # --- targets ------------------------------------------------------------------------------------
    def _stale_reason(self, batch_id: int, stamp_ns: int) -> str | None:
        """Why an array of `batch_id` stamped `stamp_ns` does not answer the pile as it is now, or None."""
        world = self.line.world     # the pile as it is now: an array must answer a frame of it
        current = None if world is None else world_key(self.line.conveyor.batch_id, world)
        return self._stamps.stale_reason(int(batch_id), int(stamp_ns), current)

    def _on_targets(self, msg: GraspTargetArray) -> None:
        why = self._stale_reason(int(msg.batch_id), rm.stamp_ns(msg.header))
        if why:
            for t in msg.targets:
                self._publish_outcome(PickReport(int(msg.batch_id), int(t.cluster_id), int(t.priority),
                                                 PickResult.REFUSED_STALE, why))
            self.get_logger().warning(f"{len(msg.targets)} target(s) refused: {why}")
            return
        targets, refused = rm.targets_from_msg(msg, self._config.geometry.base_height)
        for r in refused:
            self._publish_outcome(PickReport(int(msg.batch_id), r.target.cluster_id, r.target.priority,
                                             r.result, r.detail))
            self.get_logger().warning(f"target cluster {r.target.cluster_id}: {r.detail}")
        batch = TargetBatch(int(msg.batch_id), tuple(targets), float(msg.evaluation_time), time.monotonic(),
                            rm.stamp_ns(msg.header))
        self.line.submit_targets(batch, time.monotonic())
        self._drain()

    # --- time -----------------------------------------------------------------------------------------
    def _on_tick(self) -> None:
        dt = 1.0 / self._config.motion.control_rate
        wall = time.monotonic()
        for _ in range(self._steps_per_tick):
            self.line.tick(dt, wall)
            self._drain()
            if self._frames.busy:
                break
        self._frames.poll(self.get_logger().error)
        s = self.line.sample()
        self._frames.start(s.position, s.yaw)
        base_h = self._config.geometry.base_height
        state, joints = rm.robot_state_msgs(s, base_h, self._header(BASE_FRAME))
        self.pub_state.publish(state)
        self.pub_joints.publish(joints)
        rate = float(self._param("markers.rate"))
        if rate > 0 and wall - self._last_marker_wall >= 1.0 / rate:
            self._last_marker_wall = wall
            markers = rm.markers_msg(self.line.kin, s, base_h, self._header(WORLD_FRAME))
            if markers is not None:
                self.pub_markers.publish(markers)
        period = float(self._param("diagnostics.period"))
        if period > 0 and wall - self._last_diag_wall >= period:
            self._last_diag_wall = wall
            self._publish_diagnostics()

    def _drain(self) -> None:
        events, self.line.events = self.line.events, []
        for ev in events:
            if isinstance(ev, ConveyorEvent):
                self.pub_conveyor.publish(rm.conveyor_msg(ev, self._header(WORLD_FRAME)))
            elif isinstance(ev, EvaluationRequest):
                self._frames.request(ev)
            elif isinstance(ev, PickReport):
                self._publish_outcome(ev)
            elif isinstance(ev, LogEvent):
                self._log(ev)
            elif isinstance(ev, BatchDone):
                self._last_batch = ev
                self._counts["batches"] += 1
                self._publish_diagnostics(ev)
        s = self.line.sample()
        self._frames.start(s.position, s.yaw)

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

    def _publish_outcome(self, ev: PickReport) -> None:
        m = rm.outcome_msg(ev, self._header(WORLD_FRAME))
        key = "success" if m.success else ("refused" if ev.result in rm.REFUSED_RESULTS else "failed")
        self._counts[key] += 1
        self.pub_outcome.publish(m)

    def _publish_diagnostics(self, done: BatchDone | None = None) -> None:
        """The line's status (WARN: Eq 37 violated, or waiting for targets beyond target_timeout), and after
        each batch its report (counts, left-on-belt reasons) as a second status."""
        level = DiagnosticStatus.OK
        message = f"belt {self.line.conveyor.state.name}, batch {self.line.conveyor.batch_id}"
        values = {
            "sim_time_s": f"{self.line.sim_time:.3f}",
            "batches_done": str(self._counts["batches"]),
            "picks_success": str(self._counts["success"]),
            "picks_failed": str(self._counts["failed"]),
            "targets_refused": str(self._counts["refused"]),
            "profile": self._config.motion.profile,
            "loop": "closed" if self._config.cycle.reevaluate_after_each_pick else "open",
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
                level = DiagnosticStatus.WARN
                message += f"; {check.message()}"
        since = self.line.waiting_since
        c = self._config.cycle
        if since is not None and time.monotonic() - since > c.target_timeout:
            waited = time.monotonic() - since
            limit = c.target_timeout * (c.evaluation_retries + 1)
            level = DiagnosticStatus.WARN
            values["waiting_for_targets_s"] = f"{waited:.1f}"
            message += (f"; no targets for {waited:.1f} s (evaluator or perception down?): the batch waits, "
                        f"given up after {limit:.0f} s")
        if self._frames.waiting_for_readers:
            values["waiting_for_readers"] = "true"
            message += "; frame rendered, waiting for perception/evaluator to be matched"
        statuses = [rm.status(rm.LINE_STATUS, level, message, values)]
        if done is not None and done.report is not None:
            statuses.append(rm.batch_report_status(done.report))
        self.pub_diag.publish(DiagnosticArray(header=self._header(""), status=statuses))

    def destroy_node(self) -> None:
        frames = getattr(self, "_frames", None)
        if frames is not None:
            frames.shutdown()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node("robot_sim_node", RobotSimNode, args)


if __name__ == "__main__":
    main()

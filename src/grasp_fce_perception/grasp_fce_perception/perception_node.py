"""perception_node: stereo images in, per-cluster factors out (thin ROS glue around pipeline.py).

Subscribes the left/right images and camera infos (sensor-data QoS), pairs them
by stamp (stereo_sync.py), runs the pure pipeline, and publishes
/fce/cluster_factors, the annotated /perception/debug_image and /diagnostics.
/robot/state gives the current tool pose for e211, /conveyor/state the batch id.
Bad input is reported with the topic and the problem, and the frame is skipped.

Frames are processed in a worker thread on the newest complete stereo set: the
executor keeps draining the subscriptions while a frame is processed, and a set
that a newer one replaces before it was processed is counted as superseded.
The service ~/learn_belt learns the belt's colour from the next
belt.learn_frames sets (the empty belt the line shows between batches).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Point32
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image, RegionOfInterest
from std_srvs.srv import Trigger

from grasp_fce_common.node_main import run_node
from grasp_fce_common.ros_parameters import descriptor
from grasp_fce_msgs.msg import ClusterFactorArray, ClusterFactors, ConveyorState, GraspTargetArray, RobotState
from grasp_fce_perception.belt_model import BeltModel, learn_belt_model
from grasp_fce_perception.debug_drawing import RankedTarget, annotate, annotate_order
from grasp_fce_perception.factors import FACTOR_NAMES, ToolPose
from grasp_fce_perception.image_conversion import (
    ImageFormatError,
    camera_from_info,
    colour_problem,
    fill_image,
    image_to_rgb,
)
from grasp_fce_perception.perception_params import (
    PARAMS,
    SPECS,
    check_params,
    gripper_geometry,
    home_tool_pose,
    perception_config,
)
from grasp_fce_perception.pipeline import ClusterObservation, PipelineResult, run_pipeline
from grasp_fce_perception.stereo_camera_model import CameraModelError, StereoCameraModel, rotation_from_rpy
from grasp_fce_perception.stereo_sync import StereoSet, StereoSynchronizer

TOPICS = {
    "left_image": "stereo/left/image_raw",
    "right_image": "stereo/right/image_raw",
    "left_info": "stereo/left/camera_info",
    "right_info": "stereo/right/camera_info",
}


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _point(p: np.ndarray) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


class PerceptionNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("perception_node", **kwargs)
        self._values: dict[str, Any] = {p.name: p.default for p in PARAMS}
        self._cfg = perception_config(self._values)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        for spec in PARAMS:
            self.declare_parameter(spec.name, spec.ros_default(), descriptor(spec))
        self._values = {p.name: self.get_parameter(p.name).value for p in PARAMS}
        self._values = {k: (list(v) if isinstance(v, list | tuple | np.ndarray) else v)
                        for k, v in self._values.items()}
        self._cfg = perception_config(self._values)
        self._sync = self._make_sync()
        self._tool: ToolPose | None = None
        self._batch_id = 0
        self._stereo_cache: tuple[tuple, StereoCameraModel] | None = None
        self._last_rx: dict[str, float] = {}
        self._last_set_time: float | None = None
        self._start = time.monotonic()
        self._stalled_warned = False
        self._missing_warned: set[str] = set()
        self.frames_processed = 0
        self.frames_bad_input = 0
        self.sets_superseded = 0          # complete sets replaced by a newer one before processing
        self.sets_repeated = 0            # sets with the stamp of the set processed just before
        self.last_seen_not_graspable = 0
        self._last_stamp_ns: int | None = None
        self._belt: BeltModel | None = None
        self._belt_frames: list[np.ndarray] | None = None   # collecting empty-belt frames when not None
        self._pending: StereoSet | None = None
        self._pending_lock = threading.Lock()
        self._wake = threading.Event()
        self._stopping = False
        self.last_clusters = 0
        self.last_time_ms = float("nan")
        self.last_problem = ""

        self._topics: dict[str, str] = {}   # stream -> resolved name (relative names follow the namespace)
        for stream, topic in TOPICS.items():
            mtype = Image if stream.endswith("image") else CameraInfo
            sub = self.create_subscription(mtype, topic, lambda msg, s=stream: self._on_stereo_msg(s, msg),
                                           qos_profile_sensor_data)
            self._topics[stream] = sub.topic_name
        reliable = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE,
                             durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(RobotState, "robot/state", self._on_robot_state, reliable)
        self.create_subscription(ConveyorState, "conveyor/state", self._on_conveyor_state, latched)
        self._pub_factors = self.create_publisher(ClusterFactorArray, "fce/cluster_factors", reliable)
        # Pictures for people (RViz, Foxglove): reliable like a driver (REP-2003), one frame deep.
        pictures = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE)
        self._pub_debug = self.create_publisher(Image, "perception/debug_image", pictures)
        self._pub_order = self.create_publisher(Image, "perception/grasp_order_image", pictures)
        self._order_frame: tuple[int, np.ndarray, StereoCameraModel] | None = None
        self.create_subscription(GraspTargetArray, "fce/grasp_targets", self._on_targets, reliable)
        self._pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", reliable)
        self.create_service(Trigger, "~/learn_belt", self._on_learn_belt)
        self.create_timer(1.0, self._on_watchdog)
        self._worker = threading.Thread(target=self._work, name="perception_worker", daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"perception_node ready: {', '.join(self._topics.values())} -> {self._pub_factors.topic_name} "
            f"(sync {self._values['sync.mode']}, queue {self._values['sync.queue_size']})")

    # ---- parameters ------------------------------------------------------------------------

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        candidate = dict(self._values)
        for p in params:
            if p.name not in SPECS:
                continue
            v = p.value
            candidate[p.name] = list(v) if isinstance(v, list | tuple | np.ndarray) else v
        errors = check_params({p.name: candidate[p.name] for p in params if p.name in SPECS})
        if not errors:
            try:
                cfg = perception_config(candidate)
                gripper_geometry(candidate)
                self._transform(candidate)
            except (ValueError, CameraModelError) as exc:
                errors = [str(exc)]
        if errors:
            return SetParametersResult(successful=False, reason="; ".join(errors))
        sync_changed = any(p.name.startswith("sync.") for p in params)
        self._values = candidate
        self._cfg = cfg
        if sync_changed and hasattr(self, "_sync"):
            self._sync = self._make_sync()
        self._stereo_cache = None
        return SetParametersResult(successful=True)

    def _make_sync(self) -> StereoSynchronizer:
        v = self._values
        return StereoSynchronizer(v["sync.mode"], float(v["sync.slop_s"]), int(v["sync.queue_size"]))

    @staticmethod
    def _transform(values: dict[str, Any]) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = rotation_from_rpy(*[float(x) for x in values["camera.world_from_left_optical.rotation_rpy"]])
        T[:3, 3] = [float(x) for x in values["camera.world_from_left_optical.translation"]]
        return T

    # ---- inputs ----------------------------------------------------------------------------
    def _on_robot_state(self, msg: RobotState) -> None:
        p = msg.tool_position
        z = float(p.z)
        if msg.header.frame_id in ("robot_base", "base", "base_link"):
            z += float(self._values["robot.base_height_m"])
        vals = [float(p.x), float(p.y), z, float(msg.tool_yaw)]
        if not all(math.isfinite(v) for v in vals):
            self.get_logger().warning("robot/state: tool pose is not finite; keeping the previous pose")
            return
        self._tool = ToolPose(*vals)

    def _on_targets(self, msg: GraspTargetArray) -> None:
        """The evaluator's order for the frame last processed, drawn on its left image."""
        frame = self._order_frame
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        if frame is None or stamp != frame[0] or not self._values["output.publish_debug_image"]:
            return
        _, left, stereo, header = frame
        ranked = []
        for t in msg.targets:
            p = np.array([[t.grasp_point.x, t.grasp_point.y, t.grasp_point.z]])
            ahead = p + 0.01 * np.array([[math.cos(t.grasp_yaw), math.sin(t.grasp_yaw), 0.0]])
            uv = stereo.project_left(np.vstack([p, ahead]))
            if not np.all(np.isfinite(uv)):
                continue
            d = uv[1] - uv[0]
            norm = float(np.hypot(*d)) or 1.0
            ranked.append(RankedTarget(int(t.priority), float(t.score), int(t.grade), (float(uv[0][0]),
                                       float(uv[0][1])), (float(d[0] / norm), float(d[1] / norm))))
        img = fill_image(Image(), annotate_order(left, ranked))
        img.header = header
        self._pub_order.publish(img)

    def _on_conveyor_state(self, msg: ConveyorState) -> None:
        self._batch_id = int(msg.batch_id)

    def _on_stereo_msg(self, stream: str, msg: Any) -> None:
        self._last_rx[stream] = time.monotonic()
        try:
            out = self._sync.add(stream, _stamp_ns(msg.header), msg)
        except Exception as exc:
            self._skip(self._topics[stream], f"cannot be queued ({exc})")
            return
        if out is not None:
            self._last_set_time = time.monotonic()
            with self._pending_lock:
                if self._pending is not None:
                    self.sets_superseded += 1
                self._pending = out
            self._wake.set()

    def _work(self) -> None:
        """Worker thread: process the newest pending stereo set, until the node is destroyed."""
        while not self._stopping:
            if not self._wake.wait(timeout=0.2):
                continue
            with self._pending_lock:
                s, self._pending = self._pending, None
                self._wake.clear()
            if s is None:
                continue
            try:
                self._process(s)
            except Exception as exc:  # a frame must never take the node down
                self._skip(self._topics["left_image"], f"processing failed: {type(exc).__name__}: {exc}")

    def destroy_node(self) -> None:
        self._stopping = True
        self._wake.set()
        if getattr(self, "_worker", None) is not None and self._worker.is_alive():
            self._worker.join(timeout=5.0)
        super().destroy_node()

    def _on_learn_belt(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        n = int(self._values["belt.learn_frames"])
        self._belt_frames = []
        response.success = True
        response.message = f"learning the belt from the next {n} stereo set(s): keep the belt empty"
        self.get_logger().info(response.message)
        return response

    def _collect_belt_frame(self, left: np.ndarray) -> None:
        frames = self._belt_frames
        if frames is None:
            return
        frames.append(left)
        if len(frames) < int(self._values["belt.learn_frames"]):
            return
        self._belt_frames = None
        try:
            self._belt = learn_belt_model(frames, int(self._values["segmentation.min_value"]))
        except ValueError as exc:
            self.get_logger().warning(f"belt not learned: {exc}")
            return
        rgb = ", ".join(f"{c:.0f}" for c in self._belt.rgb)
        self.get_logger().info(f"belt learned from {len(frames)} frame(s): colour {rgb} "
                               f"(covering {self._belt.share:.0%} of the image)")

    # ---- processing ------------------------------------------------------------------------
    def _skip(self, topic: str, problem: str) -> None:
        self.frames_bad_input += 1
        self.last_problem = f"{topic}: {problem}"
        self.get_logger().warning(f"{topic}: {problem}; frame skipped")
        self._publish_diagnostics(DiagnosticStatus.WARN, self.last_problem)

    def _stereo_model(self, left_info: CameraInfo, right_info: CameraInfo) -> StereoCameraModel:
        key = (tuple(left_info.k), tuple(left_info.p), tuple(left_info.d), tuple(left_info.r),
               tuple(right_info.k), tuple(right_info.p), tuple(right_info.d), tuple(right_info.r),
               left_info.width, left_info.height, right_info.width, right_info.height)
        if self._stereo_cache is not None and self._stereo_cache[0] == key:
            return self._stereo_cache[1]
        model = StereoCameraModel(camera_from_info(left_info), camera_from_info(right_info),
                                  self._transform(self._values))
        self._stereo_cache = (key, model)
        return model

    def _process(self, s: StereoSet) -> None:
        if self._last_stamp_ns is not None and s.stamp_ns == self._last_stamp_ns:
            self.sets_repeated += 1
            return self._skip(self._topics["left_image"], f"stereo set with stamp {s.stamp_ns} ns again (the same "
                              "set published twice is processed once)")
        for side in ("left_image", "right_image"):
            problem = colour_problem(getattr(s, side))
            if problem:
                return self._skip(self._topics[side], problem)
        try:
            left = image_to_rgb(s.left_image)
        except ImageFormatError as exc:
            return self._skip(self._topics["left_image"], str(exc))
        try:
            right = image_to_rgb(s.right_image)
        except ImageFormatError as exc:
            return self._skip(self._topics["right_image"], str(exc))
        if left.shape != right.shape:
            return self._skip(self._topics["right_image"], f"size {right.shape[1]}x{right.shape[0]} differs from "
                              f"the left image's {left.shape[1]}x{left.shape[0]}")
        for side, info in (("left_info", s.left_info), ("right_info", s.right_info)):
            try:
                camera_from_info(info)
            except ImageFormatError as exc:
                return self._skip(self._topics[side], str(exc))
            if (int(info.width), int(info.height)) != (left.shape[1], left.shape[0]):
                return self._skip(self._topics[side], f"camera info is for {info.width}x{info.height} but the images "
                                  f"are {left.shape[1]}x{left.shape[0]}")
        try:
            stereo = self._stereo_model(s.left_info, s.right_info)
        except (CameraModelError, ImageFormatError, ValueError) as exc:
            return self._skip(self._topics["right_info"], f"stereo calibration unusable: {exc}")
        tool = self._tool or home_tool_pose(self._values)
        self._last_stamp_ns = s.stamp_ns
        self._collect_belt_frame(left)
        t0 = time.perf_counter()
        try:
            result = run_pipeline(left, right, stereo, gripper_geometry(self._values), tool, self._cfg,
                                  belt=self._belt)
        except Exception as exc:
            return self._skip(self._topics["left_image"], f"perception failed: {type(exc).__name__}: {exc}")
        elapsed = time.perf_counter() - t0
        self.frames_processed += 1
        self.last_clusters = len(result.observations)
        self.last_seen_not_graspable = sum(r.seen_not_graspable for r in result.rejected)
        self.last_time_ms = elapsed * 1000.0
        self._pub_factors.publish(self._factor_msg(s.left_image.header, result.observations))
        if self._values["output.publish_debug_image"]:
            dbg = fill_image(Image(), annotate(left, result))
            dbg.header = s.left_image.header
            self._pub_debug.publish(dbg)
            self._order_frame = (s.stamp_ns, left, stereo, s.left_image.header)
        self.last_problem = ""
        self._publish_diagnostics(DiagnosticStatus.OK, f"{len(result.observations)} cluster(s) in "
                                  f"{elapsed * 1000:.0f} ms", result)

    def _factor_msg(self, header: Any, observations: list[ClusterObservation]) -> ClusterFactorArray:
        msg = ClusterFactorArray()
        msg.header = header
        msg.batch_id = self._batch_id
        msg.factor_names = list(FACTOR_NAMES)
        frame = str(self._values["output.grasp_frame_id"])
        for o in observations:
            c = ClusterFactors()
            c.id = int(o.id)
            c.values = [float(v) for v in o.values]
            c.grasp_frame_id = frame
            c.grasp_point = _point(o.grasp_point)
            c.grasp_yaw = float(o.grasp_yaw)
            c.stalk_a, c.stalk_b, c.stalk_e = _point(o.stalk_a), _point(o.stalk_b), _point(o.stalk_e)
            c.has_node = bool(o.has_node)
            c.stalk_category = int(o.category)
            c.centroid_u, c.centroid_v = float(o.centroid_px[0]), float(o.centroid_px[1])
            x, y, w, h = o.bbox
            c.bbox = RegionOfInterest(x_offset=int(x), y_offset=int(y), width=int(w), height=int(h))
            poly = cv2.approxPolyDP(o.contour.reshape(-1, 1, 2).astype(np.int32), 1.0, True).reshape(-1, 2)
            c.contour = [Point32(x=float(u), y=float(v), z=0.0) for u, v in poly]
            c.grasp_score = float(o.grasp_score)
            alternatives = tuple(o.alternatives)
            c.alternative_grasp_points = [_point(a.point) for a in alternatives]
            c.alternative_grasp_yaws = [float(a.yaw) for a in alternatives]
            c.alternative_grasp_scores = [float(a.score) for a in alternatives]
            c.lying_on_it = [int(i) for i in o.lying_on_it]
            c.unpublished_lying_on_it = int(o.unpublished_lying_on_it)
            area = float(o.visible_area_px)
            c.visible_area_px = round(area) if math.isfinite(area) and area > 0 else 0
            msg.clusters.append(c)
        return msg

    # ---- health ----------------------------------------------------------------------------
    def _publish_diagnostics(self, level: bytes, message: str, result: PipelineResult | None = None) -> None:
        st = DiagnosticStatus()
        st.level = level
        st.name = "perception_node: stereo cluster factors"
        st.hardware_id = "stereo"
        st.message = message
        vals = {
            "clusters_found": str(self.last_clusters),
            "processing_time_ms": f"{self.last_time_ms:.1f}",
            "frames_processed": str(self.frames_processed),
            "frames_dropped_sync": str(self._sync.dropped),
            "stereo_sets_superseded": str(self.sets_superseded),
            "stereo_sets_repeated": str(self.sets_repeated),
            "clusters_seen_not_graspable": str(self.last_seen_not_graspable),
            "frames_skipped_bad_input": str(self.frames_bad_input),
            "sync_mode": str(self._values["sync.mode"]),
            "batch_id": str(self._batch_id),
        }
        if result is not None:
            vals["regions_rejected"] = str(len(result.rejected))
            belt = result.belt
            vals["belt_model"] = ("neutral (plain S)" if belt is None else
                                  f"{belt.source}: {', '.join(f'{c:.0f}' for c in belt.rgb)}")
            for k, v in result.timings.items():
                vals[f"time_{k}_ms"] = f"{v * 1000:.1f}"
        if self.last_problem:
            vals["last_problem"] = self.last_problem
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self._pub_diag.publish(arr)

    def _on_watchdog(self) -> None:
        now = time.monotonic()
        limit = float(self._values["watchdog.no_image_warn_s"])
        last = self._last_set_time if self._last_set_time is not None else self._start
        if now - last < limit:
            if self._stalled_warned:
                self.get_logger().info("stereo sets arrive again")
            self._stalled_warned = False
            self._missing_warned.clear()
            return
        silent = [self._topics[s] for s in TOPICS if now - self._last_rx.get(s, self._start) >= limit]
        heard = [self._topics[s] for s in TOPICS if self._topics[s] not in silent]
        if not heard:
            problem = (f"no stereo images or camera info received for {now - last:.0f} s on {', '.join(silent)} "
                       "(is a camera or bag publishing images? a bag without image topics gives none)")
        elif silent:
            problem = (f"receiving {', '.join(heard)} but nothing on {', '.join(silent)} for {now - last:.0f} s: "
                       "no complete stereo set, nothing to process")
        else:
            problem = (f"all four stereo topics arrive but no stamps pair up for {now - last:.0f} s "
                       f"(sync mode {self._values['sync.mode']}, slop {self._values['sync.slop_s']} s)")
        key = "|".join(silent) or "unpaired"
        if not self._stalled_warned or key not in self._missing_warned:
            self.get_logger().warning(problem)
            self._missing_warned.add(key)
        self._stalled_warned = True
        self.last_problem = problem
        self._publish_diagnostics(DiagnosticStatus.WARN, problem)


def main(args: list[str] | None = None) -> None:
    run_node("perception_node", PerceptionNode, args)


if __name__ == "__main__":
    main()

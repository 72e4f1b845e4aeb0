"""perception_node through real DDS topics: stereo images + camera info in, ClusterFactorArray out.

Synthetic stereo pairs (src/grasp_fce_perception/test/synthetic_scene.py) keep it fast: two
clusters lying 50 mm above the belt, the right image the left shifted by the disparity.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "grasp_fce_perception" / "test"))
from message_factory import stereo_messages

pytestmark = pytest.mark.ros

FX, BASE, CAM_H, W, H = 1000.0, 0.09, 0.80, 640, 400


def _scene_pair() -> tuple[np.ndarray, np.ndarray]:
    from synthetic_scene import SynthCluster, render

    clusters = [SynthCluster((260, 200), (70, 45), -30, stalk_length=70),
                SynthCluster((470, 210), (60, 40), 100, stalk_length=60)]
    left = render(clusters, size=(W, H))
    d = round(FX * BASE / (CAM_H - 0.05))
    right = np.empty_like(left)
    right[:] = left[:, :1].mean(axis=0, keepdims=True).astype(np.uint8)
    right[:, : W - d] = left[:, d:]
    return left, right


def _rig():
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel

    return StereoCameraModel.from_intrinsics(W, H, FX, FX, W / 2 - 0.5, H / 2 - 0.5, BASE, height_m=CAM_H)


def _overrides():
    from rclpy.parameter import Parameter

    rig = _rig()
    t = rig.world_from_left_optical[:3, 3]
    return [
        Parameter("camera.world_from_left_optical.translation", value=[float(v) for v in t]),
        Parameter("camera.world_from_left_optical.rotation_rpy", value=[3.141592653589793, 0.0, 0.0]),
        Parameter("berries.min_diameter_mm", value=8.0), Parameter("berries.max_diameter_mm", value=24.0),
        Parameter("clusters.min_area_mm2", value=600.0), Parameter("stalk.max_width_mm", value=9.0),
        Parameter("watchdog.no_image_warn_s", value=0.6),
    ]


def _messages(left: np.ndarray, right: np.ndarray, sec: int):
    """Left image, left info, right image, right info of the test rig."""
    return stereo_messages(left, right, _rig(), sec)


class _Harness:
    def __init__(self, ros_context):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, QoSReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image

        from grasp_fce_msgs.msg import ClusterFactorArray
        from grasp_fce_perception.perception_node import PerceptionNode

        self.node = PerceptionNode(context=ros_context, parameter_overrides=_overrides())
        self.io = rclpy.create_node("perception_test_io", context=ros_context)
        self.pubs = [self.io.create_publisher(t, n, qos_profile_sensor_data) for t, n in (
            (Image, "/stereo/left/image_raw"), (CameraInfo, "/stereo/left/camera_info"),
            (Image, "/stereo/right/image_raw"), (CameraInfo, "/stereo/right/camera_info"))]
        reliable = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE)
        self.factors: list = []
        self.diags: list = []
        self.debug: list = []
        self.io.create_subscription(ClusterFactorArray, "/fce/cluster_factors", self.factors.append, reliable)
        self.io.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, reliable)
        self.io.create_subscription(Image, "/perception/debug_image", self.debug.append, qos_profile_sensor_data)
        self.ex = SingleThreadedExecutor(context=ros_context)
        self.ex.add_node(self.node)
        self.ex.add_node(self.io)

    def publish(self, msgs, only=(0, 1, 2, 3)):
        for i in only:
            self.pubs[i].publish(msgs[i])
        # A camera sends ~30 sets/s. A loop that sends sets back to back keeps the GIL so busy that the
        # node's processing thread waits ~5 ms for it after every numpy/OpenCV call (convoy effect) and
        # never finishes a frame; the pause keeps the test's rate like a camera's.
        time.sleep(0.03)

    def warned(self, text: str) -> bool:
        return any(s.level == b"\x01" and text in s.message for a in self.diags for s in a.status)

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.io.destroy_node()


def test_stereo_in_factors_out_and_bad_image_skipped(ros_context, spin):
    h = _Harness(ros_context)
    try:
        left, right = _scene_pair()
        # 1) a malformed left image (step and data disagree): a warning naming the topic, no factors
        bad = _messages(left, right, sec=10)
        bad[0].data = bytes(bad[0].data)[: len(bad[0].data) // 2]

        def publish_bad():
            h.publish(bad)
            return h.warned("/stereo/left/image_raw")

        assert spin(h.ex, publish_bad, timeout=15.0), "no warning for the malformed image"
        assert h.factors == []
        assert any("step * height" in s.message for a in h.diags for s in a.status)
        # 2) the next good frame is answered
        good = _messages(left, right, sec=11)

        def publish_good():
            if not h.factors:
                h.publish(good)
            return bool(h.factors)

        assert spin(h.ex, publish_good, timeout=20.0), "no ClusterFactorArray for a good frame"
        msg = h.factors[-1]
        assert msg.header.stamp.sec == 11 and msg.header.frame_id == "stereo_left_optical"
        assert list(msg.factor_names) == ["e21", "e22", "e23", "e24", "e25", "e26", "e27", "e28", "e29",
                                          "x210", "y210", "z210", "x211", "y211", "z211", "theta211"]
        assert len(msg.clusters) == 2
        for c in msg.clusters:
            assert len(c.values) == 16 and all(np.isfinite(c.values))
            assert c.grasp_frame_id == "world"
            assert c.stalk_a.z == pytest.approx(0.05, abs=0.005)
            assert c.values[2] == pytest.approx(50.0 - 15.0, abs=5.0)     # e23 with h = 30 mm
            assert len(c.contour) > 10 and c.bbox.width > 0
        assert len({c.id for c in msg.clusters}) == 2
        assert spin(h.ex, lambda: bool(h.debug), timeout=5.0)
        assert h.debug[-1].header.stamp.sec == 11 and h.debug[-1].encoding == "rgb8"
        ok = [s for a in h.diags for s in a.status if s.level == b"\x00"]
        assert ok and {kv.key for kv in ok[-1].values} >= {"clusters_found", "processing_time_ms",
                                                           "frames_dropped_sync"}
        assert dict((kv.key, kv.value) for kv in ok[-1].values)["clusters_found"] == "2"
    finally:
        h.close()


def test_missing_camera_info_and_size_mismatch_are_reported(ros_context, spin):
    h = _Harness(ros_context)
    try:
        left, right = _scene_pair()
        msgs = _messages(left, right, sec=20)

        def images_only():
            h.publish(msgs, only=(0, 2))
            return h.warned("/stereo/left/camera_info")

        assert spin(h.ex, images_only, timeout=15.0), "missing camera info was not reported"
        small = _messages(left, right[:, :-8].copy(), sec=21)

        def mismatch():
            h.publish(small)
            return h.warned("differs from the left")

        assert spin(h.ex, mismatch, timeout=15.0)
        assert h.factors == []
    finally:
        h.close()


def test_invalid_parameters_are_refused_with_the_reason(ros_context):
    from rclpy.parameter import Parameter

    from grasp_fce_perception.perception_node import PerceptionNode

    node = PerceptionNode(context=ros_context)
    try:
        res = node.set_parameters([Parameter("sync.mode", value="nearest")])
        assert not res[0].successful and "sync.mode" in res[0].reason
        res = node.set_parameters([Parameter("berries.min_diameter_mm", value=40.0)])
        assert not res[0].successful and "smaller" in res[0].reason
        res = node.set_parameters([Parameter("sync.mode", value="approximate")])
        assert res[0].successful
        assert node.get_parameter("sync.mode").value == "approximate"
    finally:
        node.destroy_node()


def test_parameter_file_is_valid_and_typos_are_refused(tmp_path):
    from grasp_fce_perception.perception_params import load_param_file

    root = Path(__file__).resolve().parents[1]
    values = load_param_file(root / "config" / "perception.yaml")
    assert values["sync.mode"] == "exact"
    bad = tmp_path / "p.yaml"
    bad.write_text("/perception_node:\n  ros__parameters:\n    sync:\n      mdoe: exact\n")
    with pytest.raises(ValueError, match=r"sync\.mdoe"):
        load_param_file(bad)
    bad.write_text("/perception_node:\n  ros__parameters:\n    berries:\n      mean_weight_g: -1.0\n")
    with pytest.raises(ValueError, match="mean_weight_g"):
        load_param_file(bad)


@pytest.mark.slow
def test_rendered_stereo_frame_through_topics(ros_context, spin):
    """A pair rendered by the simulated world: one ClusterFactors per separated cluster."""
    render = pytest.importorskip("grasp_fce_robot_sim.world.renderer")
    from rclpy.parameter import Parameter

    from grasp_fce_perception.stereo_camera_model import StereoCameraModel
    from grasp_fce_robot_sim.world.scene_generator import generate_batch

    root = Path(__file__).resolve().parents[1]
    cam = StereoCameraModel.load(root / "config" / "camera.yaml")
    world = generate_batch("stalk_features", 11, 1)
    frame = render.StereoRenderer(cam).render(world)
    h = _Harness(ros_context)
    try:
        results = h.node.set_parameters([
            Parameter("camera.world_from_left_optical.translation",
                      value=[float(v) for v in cam.world_from_left_optical[:3, 3]]),
            Parameter("berries.min_diameter_mm", value=12.0), Parameter("berries.max_diameter_mm", value=32.0),
            Parameter("clusters.min_area_mm2", value=2500.0), Parameter("stalk.max_width_mm", value=10.0)])
        assert all(r.successful for r in results)
        msgs = stereo_messages(frame.left, frame.right, cam, 30)

        def publish():
            if not h.factors:
                h.publish(msgs)
            return bool(h.factors)

        assert spin(h.ex, publish, timeout=30.0)
        got = h.factors[-1]
        assert got.header.stamp.sec == 30
        assert len(got.clusters) == len(world.clusters) == 4
        for c in got.clusters:
            # each grasp point lies on a true stalk (within 15 mm of its A-B or B-E segment)
            p = np.array([c.grasp_point.x, c.grasp_point.y, c.grasp_point.z])
            dists = []
            for cl in world.clusters.values():
                b = cl.stalk_b
                for a in (cl.stalk_a, cl.stalk_e if cl.stalk_e is not None else cl.stalk_a):
                    t = np.clip((p - b) @ (a - b) / max((a - b) @ (a - b), 1e-12), 0, 1)
                    dists.append(np.linalg.norm(p - (b + t * (a - b))))
            assert min(dists) < 0.015
    finally:
        h.close()


def test_robot_state_sets_the_tool_pose_of_e211(ros_context, spin):
    import math

    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    from grasp_fce_msgs.msg import ConveyorState, RobotState

    h = _Harness(ros_context)
    try:
        reliable = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE,
                             durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        pub_state = h.io.create_publisher(RobotState, "/robot/state", reliable)
        pub_conv = h.io.create_publisher(ConveyorState, "/conveyor/state", latched)
        st = RobotState()
        st.header.frame_id = "robot_base"                 # z in robot_base: world z - 2.0 m
        st.tool_position.x, st.tool_position.y, st.tool_position.z = 0.10, -0.05, 0.40 - 2.0
        st.tool_yaw = 0.5
        conv = ConveyorState(state=ConveyorState.STOPPED_AT_EVALUATION, batch_id=7)
        pub_conv.publish(conv)

        def state_known():
            pub_state.publish(st)
            return h.node._tool is not None and h.node._batch_id == 7

        assert spin(h.ex, state_known, timeout=10.0)
        left, right = _scene_pair()
        good = _messages(left, right, sec=40)

        def publish_good():
            if not h.factors:
                h.publish(good)
            return bool(h.factors)

        assert spin(h.ex, publish_good, timeout=20.0)
        msg = h.factors[-1]
        assert msg.batch_id == 7
        for c in msg.clusters:
            g = c.grasp_point
            assert c.values[12] == pytest.approx((0.10 - g.x) * 1000.0, abs=1e-6)
            assert c.values[13] == pytest.approx((-0.05 - g.y) * 1000.0, abs=1e-6)
            assert c.values[14] == pytest.approx((0.40 - g.z) * 1000.0, abs=1e-6)
            dth = (math.degrees(0.5 - c.grasp_yaw) + 180.0) % 360.0 - 180.0
            assert c.values[15] == pytest.approx(dth, abs=1e-6)
    finally:
        h.close()


def _diag_value(h, key: str) -> str | None:
    """The latest value of `key` in the node's diagnostics."""
    for a in reversed(h.diags):
        for s in a.status:
            for kv in s.values:
                if kv.key == key:
                    return kv.value
    return None


def test_bad_input_that_used_to_pass_silently_is_reported(ros_context, spin):
    """Issue 10 item 5: a NaN in CameraInfo D, mono8 images and the same stereo set published twice."""
    import math

    h = _Harness(ros_context)
    try:
        left, right = _scene_pair()
        nan_d = _messages(left, right, sec=40)
        nan_d[1].d = [0.0, float("nan"), 0.0, 0.0, 0.0]

        def nan_reported():
            h.publish(nan_d)
            return h.warned("D[1] is nan")

        assert spin(h.ex, nan_reported, timeout=15.0), "a NaN in CameraInfo D was not reported"
        assert h.factors == []

        grey = np.repeat(left[:, :, :1], 3, axis=2)
        mono = _messages(grey, np.repeat(right[:, :, :1], 3, axis=2), sec=41)
        for i in (0, 2):
            mono[i].encoding = "mono8"
            mono[i].step = W
            mono[i].data = grey[:, :, 0].tobytes() if i == 0 else right[:, :, 0].tobytes()

        def mono_reported():
            h.publish(mono)
            return h.warned("mono8 image has no colour")

        assert spin(h.ex, mono_reported, timeout=15.0), "mono8 input gave no warning"
        assert h.factors == []

        good = _messages(left, right, sec=42)
        h.publish(good)
        assert spin(h.ex, lambda: len(h.factors) >= 1, timeout=20.0)
        h.publish(good)              # the very same set again
        assert spin(h.ex, lambda: h.warned("again"), timeout=15.0), "a repeated stereo set was not reported"
        assert len(h.factors) == 1, "the same stereo set was processed twice"
        assert _diag_value(h, "stereo_sets_repeated") == "1"
        assert not math.isnan(float(_diag_value(h, "processing_time_ms")))
    finally:
        h.close()


def test_learn_belt_service_learns_the_belt_colour(ros_context, spin):
    """~/learn_belt: the next belt.learn_frames sets are the empty belt; its colour is then used."""
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    h = _Harness(ros_context)
    try:
        h.node.set_parameters([Parameter("belt.learn_frames", value=2)])
        client = h.io.create_client(Trigger, "/perception_node/learn_belt")
        assert spin(h.ex, client.service_is_ready, timeout=10.0)
        future = client.call_async(Trigger.Request())
        assert spin(h.ex, future.done, timeout=10.0)
        assert future.result().success
        belt = np.zeros((H, W, 3), np.uint8)
        belt[:] = (40, 110, 60)                       # a green belt, no clusters
        rng = np.random.default_rng(3)
        for sec in (50, 51):
            noisy = np.clip(belt + rng.normal(0, 3, belt.shape), 0, 255).astype(np.uint8)
            h.publish(_messages(noisy, noisy, sec=sec))
            assert spin(h.ex, lambda n=sec - 49: int(_diag_value(h, "frames_processed") or 0) >= n, timeout=15.0)
        assert spin(h.ex, lambda: h.node._belt is not None, timeout=10.0), "no belt model after the frames"
        assert np.allclose(h.node._belt.rgb, (40, 110, 60), atol=3.0)
        assert h.node._belt.source == "learned"
        left, right = _scene_pair()
        h.publish(_messages(left, right, sec=52))
        assert spin(h.ex, lambda: (_diag_value(h, "belt_model") or "").startswith("learned"), timeout=20.0)
    finally:
        h.close()


def test_every_stereo_set_is_processed_or_counted(ros_context, spin):
    """Issue 10 item 4: sets arriving faster than frames are processed: the newest is processed, and
    every set replaced before processing is counted (processed + superseded = sets sent)."""
    import time

    h = _Harness(ros_context)
    try:
        left, right = _scene_pair()
        sets = [_messages(left, right, sec=60 + i) for i in range(6)]
        h.publish(sets[0])
        assert spin(h.ex, lambda: len(h.factors) >= 1, timeout=20.0)
        for msgs in sets[1:]:
            h.publish(msgs)
            time.sleep(0.02)                  # faster than a frame is processed
        n = len(sets)

        def settled():
            return h.node.frames_processed + h.node.sets_superseded >= n and h.node._pending is None

        assert spin(h.ex, settled, timeout=30.0), (h.node.frames_processed, h.node.sets_superseded)
        assert h.node.frames_processed + h.node.sets_superseded == n
        assert h.node.sets_superseded >= 1, "sets sent faster than processed were all processed"
        # the counters move when a set is processed; its factors may still be on their way: wait for all of them
        assert spin(h.ex, lambda: len(h.factors) >= h.node.frames_processed, timeout=10.0), (
            len(h.factors), h.node.frames_processed)
        assert h.factors[-1].header.stamp.sec == 65, "the newest set was not the last one processed"
        assert spin(h.ex, lambda: _diag_value(h, "stereo_sets_superseded") == str(h.node.sets_superseded),
                    timeout=5.0)
    finally:
        h.close()

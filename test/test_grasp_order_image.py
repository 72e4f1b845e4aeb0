"""perception/grasp_order_image: the evaluator's order drawn on the frame it ranked (rank, score, grade at
each planned grasp point, the jaw line at the planned yaw), so a person sees which cluster goes first."""

from __future__ import annotations

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.qos import QoSProfile, QoSReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from test_perception_topics import _Harness, _messages, _rig, _scene_pair  # noqa: E402

from grasp_fce_msgs.msg import GraspTarget, GraspTargetArray  # noqa: E402
from grasp_fce_perception.debug_drawing import RankedTarget, annotate_order  # noqa: E402
from grasp_fce_perception.image_conversion import image_to_rgb  # noqa: E402

pytestmark = pytest.mark.ros


def test_annotate_order_draws_at_the_grasp_points_only():
    base = np.full((240, 320, 3), 90, np.uint8)
    out = annotate_order(base, [RankedTarget(1, 0.87, 1, (80.0, 120.0), (1.0, 0.0)),
                                RankedTarget(2, 0.40, 3, (240.0, 60.0), (0.0, 1.0))])
    changed = np.any(out != base, axis=2)
    assert changed[120, 70:90].all()                 # rank 1's jaw line runs along x through (80, 120)
    assert changed[50:70, 240].all()                 # rank 2's along y through (240, 60)
    assert not changed[200:, :40].any()              # nothing far from both
    assert tuple(out[120, 66]) == (0, 230, 0)        # rank 1 is green


def test_targets_for_the_processed_frame_give_a_grasp_order_image(ros_context, spin):
    h = _Harness(ros_context)
    try:
        order: list[Image] = []
        reliable = QoSProfile(depth=2, reliability=QoSReliabilityPolicy.RELIABLE)
        h.io.create_subscription(Image, "/perception/grasp_order_image", order.append, reliable)
        targets_pub = h.io.create_publisher(GraspTargetArray, "/fce/grasp_targets", reliable)
        left, right = _scene_pair()
        msgs = _messages(left, right, sec=41)
        for _ in range(20):
            h.publish(msgs)
            if spin(h.ex, lambda: bool(h.factors), timeout=1.0):
                break
        assert h.factors, "no factors for the synthetic frame"
        factors = h.factors[-1]
        out = GraspTargetArray(header=factors.header, method="test")
        for prio, c in enumerate(factors.clusters, start=1):
            out.targets.append(GraspTarget(cluster_id=c.id, priority=prio, grade=prio, score=1.0 / prio,
                                           grasp_frame_id="world", grasp_point=c.grasp_point, grasp_yaw=c.grasp_yaw))
        stale = GraspTargetArray(method="test", targets=out.targets)
        stale.header.frame_id = factors.header.frame_id
        stale.header.stamp.sec = 7            # an order for another frame is not drawn
        for _ in range(10):
            targets_pub.publish(stale)
            targets_pub.publish(out)
            if spin(h.ex, lambda: bool(order), timeout=1.0):
                break
        assert order, "no grasp order image"
        assert order[0].header.stamp.sec == 41 and len(order) >= 1
        img = image_to_rgb(order[0])
        first = factors.clusters[0].grasp_point
        u, v = _rig().project_left(np.array([[first.x, first.y, first.z]]))[0]
        patch = img[int(v) - 3:int(v) + 4, int(u) - 12:int(u) + 13]
        assert np.any(np.all(patch == (0, 230, 0), axis=-1)), "rank 1's mark is not at its grasp point"
        assert not np.any(np.all(left == (0, 230, 0), axis=-1))
    finally:
        h.close()

"""An evaluator stand-in as a process of its own (so a test can kill it with SIGKILL): answers every
/sim/ground_truth frame with targets at the truth's grasp poses in cluster-id order, stamped with the
frame's stamp (as evaluator_node copies it from the images). Run by test_robot_closed_loop_topics.py."""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from grasp_fce_msgs.msg import GraspTarget, GraspTargetArray, SceneTruth


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("fake_evaluator")
    latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(GraspTargetArray, "/fce/grasp_targets",
                                QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))

    def answer(truth: SceneTruth) -> None:
        out = GraspTargetArray(header=truth.header, batch_id=truth.batch_id, method="fake")
        for prio, c in enumerate(sorted(truth.clusters, key=lambda c: c.id), start=1):
            out.targets.append(GraspTarget(cluster_id=c.id, priority=prio, grasp_frame_id="world",
                                           grasp_point=c.grasp_point, grasp_yaw=c.grasp_yaw))
        pub.publish(out)
        print(f"answered frame of batch {truth.batch_id} with {len(out.targets)} target(s)", flush=True)

    node.create_subscription(SceneTruth, "/sim/ground_truth", answer, latched)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()

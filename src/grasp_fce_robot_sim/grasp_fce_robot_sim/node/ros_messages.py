"""robot_sim_node's conversions between the pure line's events and ROS messages.

Why apart: the node file stays glue (as evaluator_node with its ros_messages.py), and each
conversion is tested on its own. Frames: targets in `world` or `robot_base` (z + base height);
RobotState in robot_base; markers and outcomes in world.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from grasp_fce_msgs.msg import ConveyorState, GraspTargetArray, PickOutcome, RobotState
from grasp_fce_robot_sim.robot.batch_report import BatchReport
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult
from grasp_fce_robot_sim.robot.sorting_line import ConveyorEvent, PickReport, RobotSample
from grasp_fce_robot_sim.robot.target_queue import Refusal, Target

JOINT_NAMES = ["chain_1_actuator", "chain_2_actuator", "chain_3_actuator", "chain_4_actuator"]
WORLD_FRAME = "world"
BASE_FRAME = "robot_base"
BATCH_REPORT_STATUS = "robot_sim_node: batch report"
LINE_STATUS = "robot_sim_node: sorting line"
REFUSED_RESULTS = (PickResult.REFUSED_STALE, PickResult.REFUSED_UNREACHABLE, PickResult.REFUSED_DUPLICATE)


def stamp_ns(header: Header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def targets_from_msg(msg: GraspTargetArray, base_height: float) -> tuple[list[Target], list[Refusal]]:
    """World-frame targets of an array (with their alternative retry poses, in the same frame as the grasp
    point; points and yaws are paired up to the shorter array), and the targets refused for an unknown frame."""
    targets, refused = [], []
    for t in msg.targets:
        p = np.array([t.grasp_point.x, t.grasp_point.y, t.grasp_point.z], dtype=float)
        frame = t.grasp_frame_id or msg.header.frame_id or WORLD_FRAME
        if frame == BASE_FRAME:
            p = p + np.array([0.0, 0.0, base_height])
        elif frame != WORLD_FRAME:
            refused.append(Refusal(Target(int(t.cluster_id), int(t.priority), p, float(t.grasp_yaw)),
                                   PickResult.REFUSED_UNREACHABLE,
                                   f"grasp frame {frame!r} unknown (world or robot_base)"))
            continue
        lift = np.array([0.0, 0.0, base_height]) if frame == BASE_FRAME else np.zeros(3)
        scores = list(t.alternative_grasp_scores)
        alternatives = tuple(
            (np.array([q.x, q.y, q.z], dtype=float) + lift, float(yaw),
             float(scores[k]) if k < len(scores) else math.nan)
            for k, (q, yaw) in enumerate(zip(t.alternative_grasp_points, t.alternative_grasp_yaws, strict=False)))
        targets.append(Target(int(t.cluster_id), int(t.priority), p, float(t.grasp_yaw), float(t.score),
                              alternatives=alternatives, plan_score=float(t.grasp_score),
                              lying_on=tuple(int(i) for i in t.lying_on_it),
                              unpublished_on=int(t.unpublished_lying_on_it),
                              visible_area_px=int(t.visible_area_px)))
    return targets, refused


def conveyor_msg(ev: ConveyorEvent, header: Header) -> ConveyorState:
    m = ConveyorState(header=header, state=int(ev.transition.state), batch_id=int(ev.transition.batch_id),
                      clusters_remaining=int(ev.clusters_remaining), detail=ev.transition.detail)
    return m


def outcome_msg(ev: PickReport, header: Header) -> PickOutcome:
    m = PickOutcome(header=header)
    m.batch_id = int(ev.batch_id)
    m.cluster_id = int(ev.cluster_id)
    m.priority = int(ev.priority)
    m.result = int(ev.result)
    m.success = ev.result == PickResult.SUCCESS
    m.damaged_cluster_ids = [int(i) for i in ev.damaged]
    m.cycle_time = float(ev.cycle_time)
    m.detail = ev.detail
    return m


def robot_state_msgs(s: RobotSample, base_height: float, header: Header) -> tuple[RobotState, JointState]:
    st = RobotState(header=header)
    st.joint_names = list(JOINT_NAMES)
    st.joint_positions = [float(x) for x in s.joints]
    st.joint_velocities = [float(x) for x in s.joint_velocities]
    st.tool_position = Point(x=float(s.position[0]), y=float(s.position[1]), z=float(s.position[2] - base_height))
    st.tool_yaw = float(s.yaw)
    st.phase = int(s.phase)
    st.batch_id = int(s.batch_id)
    st.cluster_id = int(s.cluster_id)
    js = JointState(header=header, name=list(JOINT_NAMES), position=st.joint_positions,
                    velocity=st.joint_velocities)
    return st, js


def markers_msg(kin: Any, s: RobotSample, base_height: float, header: Header) -> MarkerArray | None:
    """DELETEALL, the arms and forearms as one LINE_LIST, the tool as a cylinder (world frame)."""
    try:
        sol = kin.inverse(kin.pose_from_world(s.position, s.yaw))
    except Exception:  # between valid samples the pose is always reachable; skip rather than fail
        return None
    h = np.array([0.0, 0.0, base_height])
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
    return arr


def status(name: str, level: bytes, message: str, values: dict[str, str]) -> DiagnosticStatus:
    st = DiagnosticStatus(name=name, hardware_id="simulated 4-R(2-SS) robot", level=level, message=message)
    st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    return st


def batch_report_status(report: BatchReport) -> DiagnosticStatus:
    """One batch's counts (BatchReport.to_values) as a status; WARN when clusters were left for a fault."""
    faulty = report.resume_reason.startswith(("no targets within", "budget"))
    level = DiagnosticStatus.WARN if faulty else DiagnosticStatus.OK
    return status(BATCH_REPORT_STATUS, level, report.summary(), report.to_values())


def batch_report_from_status(st: DiagnosticStatus) -> BatchReport | None:
    """The BatchReport of a batch-report status (None for any other status)."""
    if st.name != BATCH_REPORT_STATUS:
        return None
    return BatchReport.from_values({kv.key: kv.value for kv in st.values})

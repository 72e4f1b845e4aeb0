"""robot_sim_node's glue modules on their own: the parameter table, the stale-frame rule, the batch-report
status round trip and the target conversion (messages only, no node)."""

from __future__ import annotations

import math

import pytest

from grasp_fce_robot_sim.node.frame_stamps import FrameStamps
from grasp_fce_robot_sim.node.parameters import DESCRIPTIONS, NODE_SPECS, robot_specs
from grasp_fce_robot_sim.robot.batch_report import BatchReport
from grasp_fce_robot_sim.robot.robot_config import flat_defaults


def test_every_parameter_is_described_with_a_range_or_choices():
    specs = robot_specs()
    assert set(specs) == set(flat_defaults())
    for name, spec in {**specs, **NODE_SPECS}.items():
        assert spec.description and spec.description != name, name
        if spec.kind in ("int", "float"):
            assert spec.low is not None and spec.high is not None, name
    assert set(DESCRIPTIONS) == set(flat_defaults())
    assert specs["path.place_mode"].check("catapult") and not specs["path.place_mode"].check("fixed")
    assert specs["cycle.max_attempts"].check(-1) and specs["motion.a_max"].check(math.inf)
    assert specs["geometry.arm_length"].read_only and not specs["cycle.max_attempts"].read_only


def test_stale_frame_rule():
    fs = FrameStamps()
    assert fs.stale_reason(1, 5) is None                      # no frame published yet
    fs.published((1, ()), 100)
    fs.published((1, ()), 200)                                 # the same world again: the first stamp stays valid
    assert fs.stale_reason(1, 100) is None and fs.stale_reason(0, 150) is None
    fs.published((1, (3,)), 300)                               # a pick changed the world
    why = fs.stale_reason(1, 200)
    assert why and "older frame of batch 1" in why and "changed" in why
    assert fs.stale_reason(1, 300) is None and fs.stale_reason(1, 0) is None   # current frame; stamp unset
    assert fs.stale_reason(2, 200) is None                     # another batch: the batch rule decides


def test_an_array_arriving_between_a_pick_and_the_next_frame_is_stale():
    """The late answer to a frame published again (same world) must not pass for the re-evaluation's answer."""
    fs = FrameStamps()
    fs.published((1, ()), 100)
    fs.published((1, ()), 200)                                 # published again after a timeout
    assert fs.stale_reason(1, 200, current_key=(1, ())) is None
    why = fs.stale_reason(1, 200, current_key=(1, (4,)))       # cluster 4 picked, next frame not out yet
    assert why and "before the last pick" in why
    assert fs.stale_reason(1, 0, current_key=(1, (4,))) is None      # stamp unset: not checked
    fs.published((1, (4,)), 300)
    assert fs.stale_reason(1, 300, current_key=(1, (4,))) is None
    assert "older frame" in fs.stale_reason(1, 200, current_key=(1, (4,)))
    assert fs.stale_reason(2, 200, current_key=(2, ())) is None     # another batch: the batch rule decides


def test_batch_report_status_round_trip():
    msgs = pytest.importorskip("grasp_fce_robot_sim.node.ros_messages")
    from diagnostic_msgs.msg import DiagnosticStatus

    r = BatchReport(2, 5, 3, 1, 4, 1, {"attempts_used": 1, "never_seen": 1}, ("cluster 4: attempts used up",),
                    3, 3, 18.5, 40.0, "no acceptable target left")
    st = msgs.batch_report_status(r)
    assert st.level == DiagnosticStatus.OK and "sorted 3" in st.message
    back = msgs.batch_report_from_status(st)
    assert (back.batch_id, back.sorted, back.left["attempts_used"], back.left_detail) == (2, 3, 1, r.left_detail)
    late = BatchReport(3, 5, 0, 0, 0, 0, {}, (), 0, 0, 0.0, 130.0, "no targets within the timeout (outage)")
    assert msgs.batch_report_status(late).level == DiagnosticStatus.WARN
    assert msgs.batch_report_from_status(DiagnosticStatus(name="other")) is None


def test_targets_in_robot_base_and_unknown_frames():
    msgs = pytest.importorskip("grasp_fce_robot_sim.node.ros_messages")
    from grasp_fce_msgs.msg import GraspTarget, GraspTargetArray

    arr = GraspTargetArray(batch_id=1)
    arr.targets.append(GraspTarget(cluster_id=1, priority=1, grasp_frame_id="robot_base"))
    arr.targets[0].grasp_point.z = -1.95
    arr.targets.append(GraspTarget(cluster_id=2, priority=2, grasp_frame_id="camera"))
    from geometry_msgs.msg import Point

    arr.targets[0].alternative_grasp_points = [Point(x=0.01, y=0.0, z=-1.96), Point(x=0.02, y=0.0, z=-1.97)]
    arr.targets[0].alternative_grasp_yaws = [0.3, 0.6, 0.9]          # one more yaw than points: paired up
    arr.targets[0].alternative_grasp_scores = [4.0]                  # a missing score is nan
    arr.targets[0].grasp_score = -3.0
    targets, refused = msgs.targets_from_msg(arr, base_height=2.0)
    assert len(targets) == 1 and targets[0].grasp_point[2] == pytest.approx(0.05)
    assert [r.target.cluster_id for r in refused] == [2] and "unknown" in refused[0].detail
    alts = targets[0].alternatives
    assert len(alts) == 2 and targets[0].plan_score == -3.0
    assert alts[0][0] == pytest.approx([0.01, 0.0, 0.04]) and alts[1][0][2] == pytest.approx(0.03)   # world frame
    assert (alts[0][1], alts[0][2], alts[1][1]) == (0.3, 4.0, 0.6) and math.isnan(alts[1][2])

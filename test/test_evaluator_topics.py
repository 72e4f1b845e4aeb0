"""The evaluator node over real DDS topics: factor arrays in, ranked targets, markers and
diagnostics out; bad frames; the ~/evaluate service; a refused parameter change."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Point  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from reference_data import PAPER_TABLE1  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from grasp_fce_evaluator.evaluator import FceEvaluator  # noqa: E402
from grasp_fce_evaluator.evaluator_node import EvaluatorNode  # noqa: E402
from grasp_fce_evaluator.model_config import load_parameter_file  # noqa: E402
from grasp_fce_evaluator.settings import settings_from_mapping  # noqa: E402
from grasp_fce_msgs.msg import ClusterFactorArray, ClusterFactors, GraspTargetArray  # noqa: E402
from grasp_fce_msgs.srv import EvaluateFactors  # noqa: E402

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = PAPER_TABLE1
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def table1_message(batch_id: int = 7) -> ClusterFactorArray:
    document = json.loads(TABLE1.read_text())
    msg = ClusterFactorArray()
    msg.header.frame_id = "stereo_left_optical"
    msg.batch_id = batch_id
    msg.factor_names = list(document["factor_order"])  # spells t211
    for index, cluster in enumerate(document["clusters"]):
        c = ClusterFactors()
        c.id = 100 + index
        c.values = [float(cluster["absolute"][k]) for k in document["factor_order"]]
        c.grasp_frame_id = "world"
        c.grasp_point = Point(x=0.1 * index, y=-0.05, z=0.02 + 0.01 * index)
        c.grasp_yaw = 0.25 * index
        msg.clusters.append(c)
    return msg


@pytest.fixture
def rig(ros_context):
    if not TABLE1.is_file():
        pytest.skip("paper_table1.json not available")
    node = EvaluatorNode(context=ros_context)
    probe = rclpy.create_node("evaluator_probe", context=ros_context)
    received = {"targets": [], "markers": [], "diagnostics": []}
    probe.create_subscription(GraspTargetArray, "/fce/grasp_targets", received["targets"].append, QOS)
    probe.create_subscription(MarkerArray, "/fce/markers", received["markers"].append, QOS)
    probe.create_subscription(DiagnosticArray, "/diagnostics", received["diagnostics"].append, QOS)
    publisher = probe.create_publisher(ClusterFactorArray, "/fce/cluster_factors", QOS)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    try:
        yield node, probe, publisher, received, executor
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()


def publish_until(spin, executor, publisher, msg, received, key="targets", count=1):
    """Publish (again while discovery completes) until `count` new messages arrive on `key`."""
    start = len(received[key])
    for _ in range(20):
        publisher.publish(msg)
        if spin(executor, lambda: len(received[key]) >= start + count, timeout=1.0):
            return received[key][start]
    raise AssertionError(f"no message on {key}")


def test_round_trip_ranked_targets_markers_diagnostics(rig, spin):
    node, _probe, publisher, received, executor = rig
    msg = table1_message()
    targets = publish_until(spin, executor, publisher, msg, received)
    flat = load_parameter_file(ROOT / "config" / "evaluator.yaml")
    expected = FceEvaluator.from_parameters(flat, settings_from_mapping(flat)).evaluate(
        np.array([c.values for c in msg.clusters])
    )
    assert targets.batch_id == 7 and targets.method == "improved_fce"
    assert targets.header.frame_id == "stereo_left_optical"
    assert [t.cluster_id for t in targets.targets] == [100 + i for i in expected.order]
    assert [t.priority for t in targets.targets] == [1, 2, 3, 4, 5]
    assert targets.evaluation_time > 0
    for t in targets.targets:
        source = msg.clusters[t.cluster_id - 100]
        assert (t.grasp_point.x, t.grasp_point.z, t.grasp_yaw) == (source.grasp_point.x, source.grasp_point.z,
                                                                    source.grasp_yaw)
        assert t.grasp_frame_id == "world"
        assert t.explanation.startswith(f"#{t.priority} ")
        assert math.isclose(sum(t.membership), 1.0, abs_tol=1e-9)
        assert len(t.contributions) == len(t.contribution_names) == 4 + 16
    assert np.all(np.diff([t.score for t in targets.targets]) <= 0)

    assert spin(executor, lambda: len(received["markers"]) >= 1, timeout=5.0)
    markers = received["markers"][-1].markers
    assert markers[0].action == Marker.DELETEALL
    labels = markers[1:]
    assert [m.type for m in labels] == [Marker.TEXT_VIEW_FACING] * 5
    first = targets.targets[0]
    assert labels[0].text == f"#1 {first.score:.2f}" and labels[0].header.frame_id == "world"
    assert labels[0].pose.position.x == pytest.approx(first.grasp_point.x)

    assert spin(executor, lambda: len(received["diagnostics"]) >= 1, timeout=5.0)
    status = received["diagnostics"][-1].status[0]
    keys = {kv.key: kv.value for kv in status.values}
    assert "e12 saaty_cr" in keys and "e12 calibrated_threshold" in keys and float(keys["evaluation_time_ms"]) > 0
    assert node.evaluator.settings.method == "improved_fce"


def test_bad_frames_give_partial_or_empty_results(rig, spin):
    _node, _probe, publisher, received, executor = rig
    msg = table1_message(batch_id=8)
    msg.clusters[2].values[4] = float("nan")
    msg.clusters[3].values = msg.clusters[3].values[:10]
    targets = publish_until(spin, executor, publisher, msg, received)
    assert sorted(t.cluster_id for t in targets.targets) == [100, 101, 104]
    assert [t.priority for t in targets.targets] == [1, 2, 3]

    wrong = table1_message(batch_id=9)
    wrong.factor_names = [n.replace("e23", "e99") for n in wrong.factor_names]
    assert publish_until(spin, executor, publisher, wrong, received).targets == []

    empty = ClusterFactorArray(batch_id=10)
    out = publish_until(spin, executor, publisher, empty, received)
    assert out.batch_id == 10 and out.targets == []
    assert spin(executor, lambda: any(d.status[0].level == b"\x01" for d in received["diagnostics"]), 5.0)
    # the warnings name the cluster and the factor (or what is wrong with the names)
    messages = lambda: " | ".join(d.status[0].message for d in received["diagnostics"])  # noqa: E731
    assert spin(executor, lambda: "cluster 102: factor e25 is nan; dropped" in messages(), 5.0), messages()
    assert "cluster 103: 10 values for 16 factor names; dropped" in messages()
    assert spin(executor, lambda: "frame has no clusters" in messages(), 5.0), messages()
    assert "factor_names lacks e23" in messages()


def test_evaluate_service_with_method_override(rig, spin):
    _node, probe, _publisher, _received, executor = rig
    client = probe.create_client(EvaluateFactors, "/evaluator_node/evaluate")
    assert spin(executor, client.service_is_ready, timeout=10.0)
    request = EvaluateFactors.Request(factors=table1_message(), method="existing_fce")
    future = client.call_async(request)
    assert spin(executor, future.done, timeout=10.0)
    response = future.result()
    assert response.success and response.targets.method == "existing_fce"
    assert sorted(t.priority for t in response.targets.targets) == [1, 2, 3, 4, 5]
    future = client.call_async(EvaluateFactors.Request(factors=table1_message(), method="bogus"))
    assert spin(executor, future.done, timeout=10.0)
    assert not future.result().success and "bogus" in future.result().message


def _set(spin, executor, client, name, value, kind):
    value_msg = ParameterValue(type=kind)
    if kind == ParameterType.PARAMETER_DOUBLE:
        value_msg.double_value = value
    elif kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
        value_msg.double_array_value = value
    else:
        value_msg.string_value = value
    future = client.call_async(SetParameters.Request(parameters=[ParameterMsg(name=name, value=value_msg)]))
    assert spin(executor, future.done, timeout=10.0)
    return future.result().results[0]


def test_refused_parameter_change_keeps_old_model(rig, spin):
    node, probe, publisher, received, executor = rig
    client = probe.create_client(SetParameters, "/evaluator_node/set_parameters")
    assert spin(executor, client.service_is_ready, timeout=10.0)
    before = node.evaluator
    result = _set(spin, executor, client, "sigma", 0.05, ParameterType.PARAMETER_DOUBLE)
    assert not result.successful
    assert "e12" in result.reason and "inconsistent" in result.reason and "order 4" in result.reason
    assert node.evaluator is before and node.get_parameter("sigma").value == 0.5
    inconsistent = [1.0, 9.0, 0.2, 0.111111, 1.0, 7.0, 5.0, 0.142857, 1.0]
    result = _set(spin, executor, client, "model.e11.matrix", inconsistent, ParameterType.PARAMETER_DOUBLE_ARRAY)
    assert not result.successful and "subtree 'e11' (order 3) is inconsistent" in result.reason
    result = _set(spin, executor, client, "model.e11.matrix", [1.0, 2.0], ParameterType.PARAMETER_DOUBLE_ARRAY)
    assert not result.successful and "2 entries but its 3 children" in result.reason
    assert node.evaluator is before
    result = _set(spin, executor, client, "operator", "no_such_operator", ParameterType.PARAMETER_STRING)
    assert not result.successful and "operator" in result.reason
    # a valid change is applied, and the node keeps ranking with it
    result = _set(spin, executor, client, "ordering", "max_membership", ParameterType.PARAMETER_STRING)
    assert result.successful and node.evaluator.settings.ordering == "max_membership"
    targets = publish_until(spin, executor, publisher, table1_message(batch_id=11), received)
    assert targets.ordering == "max_membership" and len(targets.targets) == 5


def test_nan_in_a_parameter_is_refused_over_the_service(rig, spin):
    node, probe, _publisher, _received, executor = rig
    client = probe.create_client(SetParameters, "/evaluator_node/set_parameters")
    assert spin(executor, client.service_is_ready, timeout=10.0)
    before = node.evaluator
    result = _set(spin, executor, client, "sigma", float("nan"), ParameterType.PARAMETER_DOUBLE)
    assert not result.successful and "sigma" in result.reason
    matrix = [1.0, float("nan"), 2.0, 1.0, 1.0, 2.0, 0.5, 0.5, 1.0]
    result = _set(spin, executor, client, "model.e11.matrix", matrix, ParameterType.PARAMETER_DOUBLE_ARRAY)
    assert not result.successful and "subtree 'e11': matrix has a non-finite entry" in result.reason
    assert node.evaluator is before and node.get_parameter("sigma").value == 0.5


SPECIFIED = {"method": "choices", "sigma": "float", "operator": "choices", "membership": "choices",
             "ordering": "choices", "grades": "int", "weight_method": "choices", "consistency_rule": "choices",
             "calibration_quantile": "float", "degenerate_value": "float"}


def test_parameters_have_descriptions_and_ranges(rig):
    """Method, sigma, operator, membership and ordering (and the other options) say what they are and
    which values they take; rclpy's own range check refuses a value outside it."""
    node = rig[0]
    for name, kind in SPECIFIED.items():
        descriptor = node.describe_parameter(name)
        assert len(descriptor.description) > 20, name
        if kind == "choices":
            choices = descriptor.additional_constraints.removeprefix("one of: ").split(", ")
            assert node.get_parameter(name).value in choices and len(choices) >= 2, name
        elif kind == "float":
            (span,) = descriptor.floating_point_range
            assert span.from_value < node.get_parameter(name).value <= span.to_value, name
        else:
            (span,) = descriptor.integer_range
            assert span.from_value <= node.get_parameter(name).value < span.to_value, name
    assert node.describe_parameter("sigma").floating_point_range[0].from_value > 0.0
    for name, meaning in (("model.e11.matrix", "comparison matrix of the children of e11, row-major"),
                          ("model.e11.children", "children of e11 in matrix order"),
                          ("model.leaves", "factor order of the messages"),
                          ("baseline.e13.leaves", "compared under criterion e13"),
                          ("baseline.range_low", "fixed range per leaf")):
        description = node.describe_parameter(name).description
        assert meaning in description and "validated as a whole" in description, (name, description)
    result = node.set_parameters([rclpy.parameter.Parameter("sigma", value=2.5)])[0]
    assert not result.successful and "out of range" in result.reason


def test_misspelt_parameter_is_reported_not_silently_dropped(ros_context):
    from rclpy.parameter import Parameter

    node = EvaluatorNode(context=ros_context, parameter_overrides=[
        Parameter("sigm", value=0.3), Parameter("model.e11.matrixx", value=[1.0]), Parameter("sigma", value=0.6)])
    try:
        assert node.ignored_parameters == ["model.e11.matrixx", "sigm"]
        assert node.get_parameter("sigma").value == 0.6
    finally:
        node.destroy_node()

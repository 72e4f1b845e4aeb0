"""evaluator_node: ranks the clusters of every factor frame and publishes the grasp order.

Thin glue around FceEvaluator. Subscribes /fce/cluster_factors, publishes
/fce/grasp_targets, /fce/markers and /diagnostics, serves ~/evaluate. Options
and the whole model are parameters (config/evaluator.yaml); any change that
would make the model invalid or inconsistent is refused with the reason and the
evaluator in force stays.
"""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from grasp_fce_common.node_main import run_node
from grasp_fce_common.ros_parameters import descriptor
from grasp_fce_evaluator.evaluator import FceEvaluator, FrameError
from grasp_fce_evaluator.hierarchy import ModelError
from grasp_fce_evaluator.model_config import default_config_path, load_parameter_file
from grasp_fce_evaluator.ros_messages import (
    Frame,
    diagnostic_status,
    frame_from_message,
    markers_message,
    targets_message,
)
from grasp_fce_evaluator.settings import METHODS, OPTION_SPECS, SettingsError, check_option, settings_from_mapping
from grasp_fce_msgs.msg import ClusterFactorArray, GraspTargetArray
from grasp_fce_msgs.srv import EvaluateFactors

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
MODEL_PREFIXES = ("model.", "baseline.")
MODEL_DESCRIPTION = "part of the evaluation model (validated as a whole, see docs/fce.md)"
MODEL_KEY_MEANING = {
    "model.root": "root factor of the hierarchy",
    "model.leaves": "leaf order, the factor order of the messages",
    "model.effects": "+1 / -1 per leaf (Eq 5's PN)",
    "model.subtrees": "internal factors; each has .children, .matrix and .rationale",
    "model.resolution": "per leaf (leaf order), a span over the frame at or below it counts as equal in Eq 4",
    "baseline.criteria": "criteria layer of the existing FCE",
    "baseline.criteria_matrix": "comparison matrix of the baseline criteria, row-major",
    "baseline.criteria_rationale": "why these criteria judgements",
    "baseline.range_low": "lower end of the fixed range per leaf (leaf order), existing FCE",
    "baseline.range_high": "upper end of the fixed range per leaf (leaf order), existing FCE",
}
PER_FACTOR_MEANING = {
    "children": "children of {0} in matrix order",
    "leaves": "scheme factors compared under criterion {0}",
    "matrix": "pairwise comparison matrix of the children of {0}, row-major",
    "rationale": "why these judgements for {0}",
}


def model_parameter_description(name: str) -> str:
    """What a model.* / baseline.* parameter holds, for its descriptor."""
    meaning = MODEL_KEY_MEANING.get(name)
    if meaning is None:
        prefix, factor, key = name.split(".", 2) if name.count(".") >= 2 else ("", name, "")
        if prefix == "baseline" and key == "matrix":
            meaning = f"comparison matrix of the scheme factors under criterion {factor}, row-major"
        else:
            meaning = PER_FACTOR_MEANING.get(key, "").format(factor)
    return f"{meaning}; {MODEL_DESCRIPTION}" if meaning else MODEL_DESCRIPTION


class EvaluatorNode(Node):
    """ROS face of the FCE evaluator."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("evaluator_node", **kwargs)
        self._ready = False
        self._model_names: list[str] = []
        self._last_time: float | None = None
        self._last_clusters = 0
        self._last_warnings: list[str] = []
        try:
            self._shipped = load_parameter_file(default_config_path())
        except ModelError as error:
            self.get_logger().warning(f"no shipped configuration to default to: {error}")
            self._shipped = {}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        for spec in OPTION_SPECS:
            default = self._shipped.get(spec.name, spec.default)
            if isinstance(default, tuple):
                default = list(default)
            self.declare_parameter(spec.name, default, descriptor(spec))
        self._declare_model_parameters()
        # A misspelt key in the parameter file would otherwise be dropped without a word.
        overrides = getattr(self, "_parameter_overrides", {})  # rclpy keeps no public list of them
        self.ignored_parameters = sorted(name for name in overrides if not self.has_parameter(name))
        if self.ignored_parameters:
            self.get_logger().warning(
                "parameters given for this node but not known to it (misspelt?), ignored: "
                + ", ".join(self.ignored_parameters)
            )
        flat = self._current_flat()
        self.evaluator = self._build(flat)  # raises on an invalid start-up configuration
        self._ready = True

        self.targets_pub = self.create_publisher(GraspTargetArray, "fce/grasp_targets", RELIABLE)
        self.markers_pub = self.create_publisher(MarkerArray, "fce/markers", RELIABLE)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        self.create_subscription(ClusterFactorArray, "fce/cluster_factors", self._on_factors, RELIABLE)
        self.create_service(EvaluateFactors, "~/evaluate", self._on_evaluate)
        self.create_timer(1.0, self._publish_diagnostics)
        s = self.evaluator.settings
        self.get_logger().info(
            f"evaluator ready: {s.method}, {len(self.evaluator.leaves)} leaves, operator {s.operator}, "
            f"ordering {s.ordering}, sigma {s.sigma:g}, consistency rule {s.consistency_rule}"
        )

    # ----- parameters -------------------------------------------------------------
    def _declare_one(self, name: str, kind: Parameter.Type) -> None:
        default = self._shipped.get(name)
        descriptor = ParameterDescriptor(description=model_parameter_description(name))
        if default is None:
            self.declare_parameter(name, kind, descriptor)
        else:
            self.declare_parameter(name, default, descriptor)
        self._model_names.append(name)

    def _value(self, name: str) -> Any:
        try:
            parameter = self.get_parameter(name)
        except ParameterUninitializedException:  # declared by type only, absent from the file (model.resolution)
            return None
        return None if parameter.type_ == Parameter.Type.NOT_SET else parameter.value

    def _declare_model_parameters(self) -> None:
        """Lists first (they name what else exists), then each subtree's and criterion's keys."""
        S, SA, DA, IA = (Parameter.Type.STRING, Parameter.Type.STRING_ARRAY, Parameter.Type.DOUBLE_ARRAY,
                         Parameter.Type.INTEGER_ARRAY)
        for name, kind in (("model.root", S), ("model.leaves", SA), ("model.effects", IA), ("model.subtrees", SA),
                           ("model.resolution", DA),
                           ("baseline.criteria", SA), ("baseline.criteria_matrix", DA),
                           ("baseline.criteria_rationale", S), ("baseline.range_low", DA),
                           ("baseline.range_high", DA)):
            self._declare_one(name, kind)
        for subtree in self._value("model.subtrees") or []:
            for key, kind in (("children", SA), ("matrix", DA), ("rationale", S)):
                self._declare_one(f"model.{subtree}.{key}", kind)
        for criterion in self._value("baseline.criteria") or []:
            for key, kind in (("leaves", SA), ("matrix", DA), ("rationale", S)):
                self._declare_one(f"baseline.{criterion}.{key}", kind)

    def _current_flat(self, changes: dict[str, Any] | None = None) -> dict[str, Any]:
        flat: dict[str, Any] = {}
        for name in [spec.name for spec in OPTION_SPECS] + self._model_names:
            value = self._value(name)
            if value is not None:
                flat[name] = list(value) if isinstance(value, (list, tuple)) or hasattr(value, "tolist") else value
        flat.update(changes or {})
        return flat

    def _build(self, flat: dict[str, Any]) -> FceEvaluator:
        settings = settings_from_mapping(flat)
        if settings.model_file:
            from_file = load_parameter_file(settings.model_file)
            flat = {k: v for k, v in flat.items() if not k.startswith(MODEL_PREFIXES)}
            flat.update({k: v for k, v in from_file.items() if k.startswith(MODEL_PREFIXES)})
        return FceEvaluator.from_parameters(flat, settings)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        changes = {}
        for p in parameters:
            value = p.value
            changes[p.name] = list(value) if hasattr(value, "tolist") or isinstance(value, tuple) else value
        try:
            for name, value in changes.items():
                spec = next((s for s in OPTION_SPECS if s.name == name), None)
                if spec is not None:
                    check_option(spec, value)
            if not self._ready:
                return SetParametersResult(successful=True)
            candidate = self._build(self._current_flat(changes))
        except (ModelError, SettingsError, FrameError, ValueError) as error:
            reason = f"refused {', '.join(changes)}: {error}"
            if self._ready:
                self.get_logger().warning(reason + " (previous model stays in force)")
            return SetParametersResult(successful=False, reason=reason)
        self.evaluator = candidate
        self.get_logger().info(f"parameters {', '.join(changes)} accepted; model rebuilt")
        return SetParametersResult(successful=True)

    # ----- evaluation ---------------------------------------------------------------
    def _rank(self, msg: ClusterFactorArray, evaluator: FceEvaluator) -> tuple[GraspTargetArray, Frame]:
        start = time.perf_counter()
        frame = frame_from_message(msg, evaluator.leaves)
        result = None
        if len(frame.clusters):
            try:
                result = evaluator.evaluate(frame.values)
            except FrameError as error:
                frame.warnings.append(str(error))
        elapsed = time.perf_counter() - start
        targets = targets_message(msg, frame, result, elapsed, evaluator.settings.method)
        self._last_time, self._last_clusters, self._last_warnings = elapsed, len(targets.targets), frame.warnings
        for warning in frame.warnings:
            self.get_logger().warning(f"batch {msg.batch_id}: {warning}")
        return targets, frame

    def _on_factors(self, msg: ClusterFactorArray) -> None:
        try:
            targets, _ = self._rank(msg, self.evaluator)
        except Exception as error:  # never let one frame kill the node
            self.get_logger().error(f"batch {msg.batch_id}: evaluation failed: {error!r}")
            return
        self.targets_pub.publish(targets)
        self.markers_pub.publish(markers_message(targets, msg.header.frame_id))
        self._publish_diagnostics()

    def _on_evaluate(
        self, request: EvaluateFactors.Request, response: EvaluateFactors.Response
    ) -> EvaluateFactors.Response:
        evaluator = self.evaluator
        if request.method and request.method != evaluator.settings.method:
            if request.method not in METHODS:
                response.success = False
                response.message = f"unknown method {request.method!r}; expected one of {list(METHODS)} or ''"
                return response
            try:
                evaluator = evaluator.with_settings(evaluator.settings.replace(method=request.method))
            except (ModelError, SettingsError) as error:
                response.success = False
                response.message = str(error)
                return response
        try:
            targets, frame = self._rank(request.factors, evaluator)
        except Exception as error:
            response.success = False
            response.message = f"evaluation failed: {error!r}"
            return response
        response.targets = targets
        response.success = bool(targets.targets)
        response.message = "; ".join(frame.warnings) if frame.warnings else f"{len(targets.targets)} clusters ranked"
        return response

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [
            diagnostic_status(
                f"{self.get_name()}: fce", self.evaluator.settings.method, self.evaluator.all_consistency,
                self._last_time, self._last_clusters, self._last_warnings,
            )
        ]
        self.diagnostics_pub.publish(array)


def main(args: list[str] | None = None) -> None:
    # an option out of range or of the wrong type in the parameter file, or an invalid model: exit 2
    run_node("evaluator_node", EvaluatorNode, args, refusals=(ModelError, SettingsError))


if __name__ == "__main__":
    main()

"""Conversion between grasp_fce_msgs and the pure evaluator (no rclpy here, only message types).

Bad input never raises out of here: `frame_from_message` returns the usable
clusters plus one warning per problem (cluster dropped, names wrong), so the
node can rank the rest and say what it dropped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from grasp_fce_evaluator.consistency import ConsistencyReport
from grasp_fce_evaluator.evaluator import EvaluationResult
from grasp_fce_evaluator.model_config import canonical_leaf_name
from grasp_fce_msgs.msg import ClusterFactorArray, GraspTarget, GraspTargetArray

LABEL_HEIGHT = 0.03  # m above the grasp point
LABEL_SIZE = 0.02  # m text height


@dataclass
class Frame:
    """The clusters of one message that can be evaluated, in model leaf order."""

    values: np.ndarray
    clusters: list  # the ClusterFactors messages kept, same order as values rows
    warnings: list[str] = field(default_factory=list)


def column_map(factor_names: Sequence[str], leaves: Sequence[str], width: int) -> tuple[list[int] | None, str]:
    """Column of every model leaf in the message's values, or (None, reason)."""
    if not factor_names:
        if width == len(leaves):
            return list(range(len(leaves))), ""
        return None, f"factor_names is empty and clusters carry {width} values, the model has {len(leaves)} leaves"
    names = [canonical_leaf_name(n) for n in factor_names]
    missing = [leaf for leaf in leaves if leaf not in names]
    if missing:
        return None, f"factor_names lacks {', '.join(missing)} (model leaves: {' '.join(leaves)})"
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        return None, f"factor_names lists {duplicated[0]} twice"
    return [names.index(leaf) for leaf in leaves], ""


def frame_from_message(msg: ClusterFactorArray, leaves: Sequence[str]) -> Frame:
    """Usable clusters of `msg`; clusters with a wrong value count or a non-finite value are dropped."""
    warnings: list[str] = []
    if not msg.clusters:
        return Frame(np.zeros((0, len(leaves))), [], ["frame has no clusters"])
    width = len(msg.factor_names) if msg.factor_names else len(msg.clusters[0].values)
    columns, reason = column_map(list(msg.factor_names), leaves, width)
    if columns is None:
        return Frame(np.zeros((0, len(leaves))), [], [reason + "; frame not evaluated"])
    rows, kept = [], []
    for cluster in msg.clusters:
        values = list(cluster.values)
        if len(values) != width:
            warnings.append(f"cluster {cluster.id}: {len(values)} values for {width} factor names; dropped")
            continue
        row = [values[c] for c in columns]
        bad = [(leaves[i], v) for i, v in enumerate(row) if not math.isfinite(v)]
        if bad:
            warnings.append(f"cluster {cluster.id}: factor {bad[0][0]} is {bad[0][1]}; dropped")
            continue
        rows.append(row)
        kept.append(cluster)
    ids = [c.id for c in kept]
    repeated = sorted({i for i in ids if ids.count(i) > 1})
    if repeated:   # two targets under one id would make the robot's choice ambiguous: refuse the frame
        return Frame(np.zeros((0, len(leaves))), [], [*warnings, f"cluster id {repeated[0]} appears "
                                                      f"{ids.count(repeated[0])} times; frame not evaluated"])
    array = np.array(rows, dtype=float) if rows else np.zeros((0, len(leaves)))
    return Frame(array, kept, warnings)


def targets_message(
    msg: ClusterFactorArray, frame: Frame, result: EvaluationResult | None, evaluation_time: float, method: str
) -> GraspTargetArray:
    """GraspTargetArray, first grasp first; empty when nothing could be evaluated."""
    out = GraspTargetArray()
    out.header = msg.header
    out.batch_id = msg.batch_id
    out.method = method
    out.evaluation_time = float(evaluation_time)
    if result is None:
        out.ordering = ""
        return out
    out.ordering = result.ordering
    priorities = result.priorities
    for index in result.order:
        cluster = frame.clusters[index]
        target = GraspTarget()
        target.cluster_id = cluster.id
        target.priority = int(priorities[index])
        target.grade = int(result.grades[index])
        target.membership = [float(x) for x in result.membership[index]]
        target.score = float(result.scores[index])
        target.grasp_frame_id = cluster.grasp_frame_id
        target.grasp_point = cluster.grasp_point
        target.grasp_yaw = float(cluster.grasp_yaw)
        target.grasp_score = float(cluster.grasp_score)
        target.alternative_grasp_points = list(cluster.alternative_grasp_points)
        target.alternative_grasp_yaws = [float(y) for y in cluster.alternative_grasp_yaws]
        target.alternative_grasp_scores = [float(x) for x in cluster.alternative_grasp_scores]
        target.lying_on_it = [int(i) for i in cluster.lying_on_it]
        target.unpublished_lying_on_it = int(cluster.unpublished_lying_on_it)
        target.visible_area_px = int(cluster.visible_area_px)
        target.explanation = result.explanations[index]
        target.contribution_names = list(result.contribution_names)
        target.contributions = [float(x) for x in result.contributions[index]]
        out.targets.append(target)
    return out


def markers_message(targets: GraspTargetArray, fallback_frame: str) -> MarkerArray:
    """DELETEALL, then one TEXT_VIEW_FACING label "#<priority> <score>" above each grasp point."""
    frame_id = next((t.grasp_frame_id for t in targets.targets if t.grasp_frame_id), fallback_frame)
    clear = Marker()
    clear.header.frame_id = frame_id
    clear.header.stamp = targets.header.stamp
    clear.action = Marker.DELETEALL
    array = MarkerArray(markers=[clear])
    for target in targets.targets:
        label = Marker()
        label.header.frame_id = target.grasp_frame_id or frame_id
        label.header.stamp = targets.header.stamp
        label.ns = "fce_rank"
        label.id = int(target.priority)
        label.type = Marker.TEXT_VIEW_FACING
        label.action = Marker.ADD
        label.pose.position = Point(
            x=target.grasp_point.x, y=target.grasp_point.y, z=target.grasp_point.z + LABEL_HEIGHT
        )
        label.pose.orientation.w = 1.0
        label.scale.z = LABEL_SIZE
        first = target.priority == 1
        rgba = (0.1, 1.0, 0.1, 1.0) if first else (1.0, 1.0, 1.0, 1.0)
        label.color.r, label.color.g, label.color.b, label.color.a = rgba
        label.text = f"#{target.priority} {target.score:.2f}"
        array.markers.append(label)
    return array


def diagnostic_status(
    name: str,
    method: str,
    reports: Sequence[ConsistencyReport],
    evaluation_time: float | None,
    clusters: int,
    warnings: Sequence[str],
) -> DiagnosticStatus:
    """Consistency figures of every matrix in force and the last evaluation's time and problems."""
    status = DiagnosticStatus()
    status.name = name
    status.hardware_id = "grasp_fce_evaluator"
    status.level = DiagnosticStatus.WARN if warnings else DiagnosticStatus.OK
    status.message = "; ".join(warnings) if warnings else f"{method}: {clusters} clusters ranked"
    values = [
        KeyValue(key="method", value=method),
        KeyValue(key="clusters", value=str(clusters)),
        KeyValue(key="evaluation_time_ms", value="" if evaluation_time is None else f"{1000 * evaluation_time:.3f}"),
    ]
    for r in reports:
        values += [
            KeyValue(key=f"{r.subtree} order", value=str(r.order)),
            KeyValue(key=f"{r.subtree} saaty_cr", value=f"{r.saaty_cr:.5f}"),
            KeyValue(key=f"{r.subtree} mu", value=f"{r.mu:.5f}"),
            KeyValue(key=f"{r.subtree} article_threshold", value=f"{r.article_threshold:.5f}"),
            KeyValue(key=f"{r.subtree} calibrated_threshold", value=f"{r.calibrated_threshold:.5f}"),
            KeyValue(key=f"{r.subtree} accepted", value=str(r.accepted)),
        ]
    status.values = values
    return status

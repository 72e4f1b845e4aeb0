"""Ground truth of a rendered batch, per cluster, from the world (not from images).

Why: tests, benchmarks and the recorded bags need one record that says, for
each cluster, what perception should have found: areas in the left image
(from the label render), who rests on whom, berries, stalk A/B/E, node flag,
category, length, direction and the 16 true factor values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grasp_fce_perception.stereo_camera_model import StereoCameraModel
from grasp_fce_robot_sim.world.renderer import StereoFrame
from grasp_fce_robot_sim.world.true_factors import (
    FACTOR_NAMES,
    GripperGeometry,
    ToolPose,
    cluster_true_factors,
    stalk_truth,
)
from grasp_fce_robot_sim.world.world import World

__all__ = ["ClusterGroundTruth", "SceneGroundTruth", "scene_ground_truth"]


@dataclass
class ClusterGroundTruth:
    id: int
    visible_area_px: float
    total_area_px: float
    resting_on: list[int]
    supporting: list[int]
    berry_count: int
    berry_centres: np.ndarray  # (n, 3) world, m
    stalk_a: np.ndarray
    stalk_b: np.ndarray
    stalk_e: np.ndarray | None
    has_node: bool
    stalk_category: int
    stalk_length: float  # m
    stalk_direction: np.ndarray
    grasp_point: np.ndarray
    grasp_yaw: float
    factor_values: np.ndarray  # FACTOR_NAMES order, NaN where undefined
    stalk_a_px: np.ndarray | None = None  # left image
    stalk_b_px: np.ndarray | None = None
    centroid_px: np.ndarray | None = None
    bbox_px: tuple[int, int, int, int] | None = None  # x, y, w, h of the visible label region

    @property
    def factors(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(FACTOR_NAMES, self.factor_values, strict=True)}


@dataclass
class SceneGroundTruth:
    batch_id: int
    family: str
    seed: int
    factor_names: tuple[str, ...] = FACTOR_NAMES
    clusters: list[ClusterGroundTruth] = field(default_factory=list)

    def by_id(self) -> dict[int, ClusterGroundTruth]:
        return {c.id: c for c in self.clusters}


def scene_ground_truth(
    world: World,
    gripper: GripperGeometry,
    camera: StereoCameraModel | None = None,
    frame: StereoFrame | None = None,
    tool_pose: ToolPose | None = None,
) -> SceneGroundTruth:
    """Ground truth of the present clusters; areas need the rendered `frame` (its label image)."""
    cam = frame.camera if frame is not None and frame.camera is not None else camera
    out = SceneGroundTruth(batch_id=world.batch_id, family=world.family, seed=world.seed)
    rests = world.rests_on_map()
    for cid in sorted(world.clusters):
        cl = world.clusters[cid]
        st = stalk_truth(cl, gripper)
        vis = tot = float("nan")
        bbox = None
        if frame is not None:
            vis = float(frame.visible_area_px.get(cid, 0))
            tot = float(frame.total_area_px.get(cid, 0))
            vs, us = np.nonzero(frame.label_left == cid)
            if len(vs):
                bbox = (int(us.min()), int(vs.min()), int(us.max() - us.min() + 1), int(vs.max() - vs.min() + 1))
        values = cluster_true_factors(world, cid, gripper, cam, None if frame is None else vis,
                                      None if frame is None else tot, tool_pose)
        a_px = b_px = cen = None
        if cam is not None:
            a_px, b_px = cam.project_left(np.vstack([st.a, st.b]))
            cen = cam.project_left(cl.berry_centres).mean(axis=0)
        out.clusters.append(ClusterGroundTruth(
            id=cid, visible_area_px=vis, total_area_px=tot, resting_on=sorted(rests.get(cid, set())),
            supporting=sorted(world.supported_by_me(cid)), berry_count=cl.berry_count,
            berry_centres=cl.berry_centres.copy(), stalk_a=st.a, stalk_b=st.b, stalk_e=st.e,
            has_node=st.has_node, stalk_category=st.category, stalk_length=st.length,
            stalk_direction=st.direction, grasp_point=st.grasp_point, grasp_yaw=st.grasp_yaw,
            factor_values=values, stalk_a_px=a_px, stalk_b_px=b_px, centroid_px=cen, bbox_px=bbox,
        ))
    return out

"""True values of the 16 factors of each cluster, from the world (not from images).

Why: this is what perception's measured factors are scored against. Each value
follows the same equation perception uses (grasp_fce_perception.factors, Eq
18'-30), fed with the world's exact geometry instead of image measurements:

- grasp segment: A-B for stalk categories 1-4, E-B for 5-6 (Eq 28); the grasp
  point is its midpoint, the gripper yaw across it (perception's convention).
- e21/e22 (Eq 18'-21): free distances from the grasp point across / along the
  stalk to the OTHER clusters' outlines seen from above (berry discs, stalks),
  with the left image's border as the outer limit, as the article does.
- e23 (Eq 22): mean true height of A and B minus h/2.
- e24: the true visible fraction of the cluster in the left image,
  100 * visible / total area (Eq 23 estimates this from the two halves).
- e25 (Eq 24): berry centres (all, hidden ones too) projected into the left
  image; the centroid is their mean.
- e26: the cluster's true mass (Eq 26 estimates it as n * k_a).
- e27: the Q grey value (YIQ, perception's 0-255 mapping) of the stalk's albedo.
- e28-e210 (Eq 28-30) from A, B, E; e211 from the current tool pose (NaN without one).

Pure module: numpy and the perception factor equations, no ROS.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_fce_common.gripper import GripperGeometry
from grasp_fce_common.parameter_file import parameter_block
from grasp_fce_perception import factors as fx
from grasp_fce_perception.factors import FACTOR_NAMES, ToolPose
from grasp_fce_perception.stereo_camera_model import StereoCameraModel
from grasp_fce_robot_sim.world.scene_generator import stalk_colour_srgb
from grasp_fce_robot_sim.world.world import Cluster, World

__all__ = [
    "FACTOR_NAMES",
    "GripperGeometry",
    "StalkTruth",
    "ToolPose",
    "cluster_true_factors",
    "load_gripper",
    "q_grey_of_srgb",
    "stalk_truth",
    "view_border_xy",
]


def load_gripper(path: str | Path | None = None) -> GripperGeometry:
    """GripperGeometry from config/gripper.yaml (`/**: ros__parameters: gripper: ...`)."""
    if path is None:
        return GripperGeometry()
    block = parameter_block(path, "gripper")
    if not isinstance(block, dict):
        raise ValueError(f"{path}: no 'gripper' parameter block")
    return GripperGeometry.from_mapping(block)


def q_grey_of_srgb(rgb: np.ndarray) -> float:
    """YIQ Q of an sRGB colour (0-255) on perception's grey scale: 127.5 (1 + Q / (0.523 * 255))."""
    r, g, b = (float(x) for x in np.asarray(rgb, dtype=float).reshape(3))
    q = 0.211 * r - 0.523 * g + 0.312 * b
    return 127.5 * (1.0 + q / (0.523 * 255.0))


@dataclass
class StalkTruth:
    """Stalk quantities of Eq 28-30 and the grasp they imply (world, m)."""

    a: np.ndarray
    b: np.ndarray
    e: np.ndarray | None
    has_node: bool
    l_ab_xy: float  # m, projected on the world XY plane
    l_eb_xy: float | None
    category: int  # Eq 28
    length: float  # m, Eq 29
    direction: np.ndarray  # unit, Eq 30
    grasp_point: np.ndarray
    grasp_yaw: float  # rad
    segment_dir_xy: np.ndarray
    segment_length: float  # m, XY length of the grasp segment (l_p)


def stalk_truth(cluster: Cluster, gripper: GripperGeometry) -> StalkTruth:
    """Eq 28-30 on the world's A, B, E, and the grasp point on the graspable segment."""
    a, b, e = cluster.stalk_a, cluster.stalk_b, cluster.stalk_e
    a_mm, b_mm = a * 1000.0, b * 1000.0
    l_ab = fx.xy_length(a_mm, b_mm)
    l_eb = fx.xy_length(e * 1000.0, b_mm) if e is not None else None
    category = fx.e28_category(l_ab, cluster.has_node, l_eb, gripper)
    length_mm, direction = fx.stalk_length_direction(a_mm, b_mm, None if e is None else e * 1000.0, category)
    if category in (5, 6) and e is not None:
        grasp = 0.5 * (b + e)
        seg = (b - e)[:2]
    else:
        grasp = 0.5 * (a + b)
        seg = (a - b)[:2]
    return StalkTruth(
        a=a, b=b, e=e, has_node=cluster.has_node, l_ab_xy=l_ab / 1000.0,
        l_eb_xy=None if l_eb is None else l_eb / 1000.0, category=int(category), length=length_mm / 1000.0,
        direction=direction, grasp_point=grasp, grasp_yaw=fx.grasp_yaw(seg), segment_dir_xy=seg,
        segment_length=float(np.linalg.norm(seg)),
    )


def view_border_xy(camera: StereoCameraModel, z: float, samples_per_side: int = 200) -> np.ndarray:
    """Points (m) of the left image's border where its rays meet the plane z (the article's image border)."""
    W, H = camera.width, camera.height
    s = np.linspace(0.0, 1.0, samples_per_side)
    border = np.vstack([
        np.column_stack([s * (W - 1), np.zeros_like(s)]),
        np.column_stack([s * (W - 1), np.full_like(s, H - 1)]),
        np.column_stack([np.zeros_like(s), s * (H - 1)]),
        np.column_stack([np.full_like(s, W - 1), s * (H - 1)]),
    ])
    return camera.ray_plane_world(border, z)[:, :2]


def _outline_points_xy(cluster: Cluster, per_berry: int = 16) -> np.ndarray:
    """A cluster's outline seen from above: berry disc boundaries and stalk/branch centre lines (m)."""
    c, r = cluster.xy_footprint_discs()
    ang = np.linspace(0.0, 2.0 * math.pi, per_berry, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    pts = (c[:, None, :] + r[:, None, None] * ring[None, :, :]).reshape(-1, 2)
    stems = [cluster.stalk.points[:, :2], *[br[:, :2] for br in cluster.stalk.branches]]
    dense = []
    for poly in stems:
        for p, q in itertools.pairwise(poly):
            m = max(2, int(np.linalg.norm(q - p) / 0.002) + 1)
            t = np.linspace(0.0, 1.0, m)[:, None]
            dense.append(p * (1 - t) + q * t)
    return np.vstack([pts, *dense]) if dense else pts


def cluster_true_factors(
    world: World,
    cluster_id: int,
    gripper: GripperGeometry,
    camera: StereoCameraModel | None = None,
    visible_area_px: float | None = None,
    total_area_px: float | None = None,
    tool_pose: ToolPose | None = None,
) -> np.ndarray:
    """The 16 true factor values (FACTOR_NAMES order, article units); NaN where undefined.

    e21/e22 and e25 need the camera (image border, projection); e24 needs the
    areas from the label render; e211 needs the current tool pose.
    """
    clusters = world.clusters
    if cluster_id not in clusters:
        raise KeyError(f"cluster {cluster_id} is not in batch {world.batch_id}; present: {sorted(clusters)}")
    cl = clusters[cluster_id]
    st = stalk_truth(cl, gripper)
    nan = float("nan")
    values = np.full(len(FACTOR_NAMES), nan)

    # e21, e22: free distances around the grasp point (Eq 18'-21).
    if camera is not None:
        others = [_outline_points_xy(o) for oid, o in clusters.items() if oid != cluster_id]
        obstacles = np.vstack([view_border_xy(camera, float(st.grasp_point[2])), *others]) * 1000.0
        if st.segment_length > 1e-6:
            d_mx, d_my = fx.free_distances(st.grasp_point[:2] * 1000.0, st.segment_dir_xy, obstacles, gripper,
                                           st.segment_length * 1000.0)
            values[0] = fx.e21_x_constraint(d_mx, gripper)
            values[1] = fx.e22_y_constraint(d_my, gripper)
    # e23 (Eq 22).
    values[2] = fx.e23_z_constraint(st.a[2] * 1000.0, st.b[2] * 1000.0, gripper)
    # e24: true visible percentage.
    if visible_area_px is not None and total_area_px:
        values[3] = 100.0 * float(visible_area_px) / float(total_area_px)
    # e25 (Eq 24) on the projected true berry centres.
    if camera is not None:
        uv = camera.project_left(cl.berry_centres)
        values[4] = fx.e25_compactness(uv, uv.mean(axis=0))
    values[5] = cl.mass_g
    values[6] = q_grey_of_srgb(stalk_colour_srgb(cl.freshness))
    values[7] = float(st.category)
    values[8] = st.length * 1000.0
    values[9:12] = st.direction
    if tool_pose is not None:
        values[12:16] = fx.e211_pose_change(tool_pose, st.grasp_point, st.grasp_yaw)
    return values

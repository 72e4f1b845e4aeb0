"""SceneGroundTruth <-> grasp_fce_msgs/SceneTruth, and camera models -> sensor_msgs.

Why a module of its own: the recorder, the simulator node and the tests fill
the same messages; this glue imports message types only (no rclpy), so it
runs in pure tests and offline tools.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Vector3
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from grasp_fce_msgs.msg import ClusterTruth, SceneTruth
from grasp_fce_perception.stereo_camera_model import PinholeCamera
from grasp_fce_robot_sim.world.ground_truth import ClusterGroundTruth, SceneGroundTruth

__all__ = [
    "camera_info_msg",
    "cluster_truth_msg",
    "image_msg",
    "scene_truth_from_msg",
    "scene_truth_msg",
    "stamp_from_ns",
]

WORLD_FRAME = "world"


def stamp_from_ns(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _point(p: Any) -> Point:
    if p is None:
        return Point(x=math.nan, y=math.nan, z=math.nan)
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _arr(p: Point) -> np.ndarray:
    return np.array([p.x, p.y, p.z], dtype=float)


def cluster_truth_msg(c: ClusterGroundTruth) -> ClusterTruth:
    """One cluster; stalk_e is NaN for stalks without a node."""
    m = ClusterTruth()
    m.id = int(c.id)
    m.visible_area_px = float(c.visible_area_px)
    m.total_area_px = float(c.total_area_px)
    m.resting_on = [int(i) for i in c.resting_on]
    m.berry_count = int(c.berry_count)
    m.berry_centres = [_point(p) for p in c.berry_centres]
    m.stalk_a = _point(c.stalk_a)
    m.stalk_b = _point(c.stalk_b)
    m.stalk_e = _point(c.stalk_e)
    m.has_node = bool(c.has_node)
    m.stalk_category = int(c.stalk_category)
    m.stalk_length = float(c.stalk_length)
    d = c.stalk_direction
    m.stalk_direction = Vector3(x=float(d[0]), y=float(d[1]), z=float(d[2]))
    m.factor_values = [float(v) for v in c.factor_values]
    m.grasp_point = _point(c.grasp_point)
    m.grasp_yaw = float(c.grasp_yaw)
    m.supporting = [int(i) for i in c.supporting]
    m.mass_g = float(c.factor_values[5])
    return m


def scene_truth_msg(gt: SceneGroundTruth, stamp_ns: int = 0, frame_id: str = WORLD_FRAME) -> SceneTruth:
    m = SceneTruth()
    m.header = Header(stamp=stamp_from_ns(stamp_ns), frame_id=frame_id)
    m.batch_id = int(gt.batch_id)
    m.family = str(gt.family)
    m.seed = int(gt.seed) & 0xFFFFFFFF
    m.factor_names = list(gt.factor_names)
    m.clusters = [cluster_truth_msg(c) for c in gt.clusters]
    return m


def scene_truth_from_msg(m: SceneTruth) -> SceneGroundTruth:
    """Back from a message (areas, relations, stalk and factors; pixel extras are not carried)."""
    gt = SceneGroundTruth(batch_id=int(m.batch_id), family=m.family, seed=int(m.seed),
                          factor_names=tuple(m.factor_names))
    for c in m.clusters:
        e = _arr(c.stalk_e)
        gt.clusters.append(ClusterGroundTruth(
            id=int(c.id), visible_area_px=c.visible_area_px, total_area_px=c.total_area_px,
            resting_on=[int(i) for i in c.resting_on], supporting=[int(i) for i in c.supporting],
            berry_count=int(c.berry_count), berry_centres=np.array([_arr(p) for p in c.berry_centres]).reshape(-1, 3),
            stalk_a=_arr(c.stalk_a), stalk_b=_arr(c.stalk_b), stalk_e=None if np.isnan(e).any() else e,
            has_node=bool(c.has_node), stalk_category=int(c.stalk_category), stalk_length=float(c.stalk_length),
            stalk_direction=np.array([c.stalk_direction.x, c.stalk_direction.y, c.stalk_direction.z]),
            grasp_point=_arr(c.grasp_point), grasp_yaw=float(c.grasp_yaw),
            factor_values=np.array(c.factor_values, dtype=float),
        ))
    return gt


def camera_info_msg(cam: PinholeCamera, stamp_ns: int = 0, frame_id: str | None = None) -> CameraInfo:
    d = cam.to_camera_info_dict()
    m = CameraInfo()
    m.header = Header(stamp=stamp_from_ns(stamp_ns), frame_id=frame_id or cam.frame_id)
    m.width = int(d["width"])
    m.height = int(d["height"])
    m.distortion_model = d["distortion_model"]
    m.d = [float(x) for x in d["d"]]
    m.k = [float(x) for x in d["k"]]
    m.r = [float(x) for x in d["r"]]
    m.p = [float(x) for x in d["p"]]
    return m


def image_msg(rgb: np.ndarray, stamp_ns: int = 0, frame_id: str = "stereo_left_optical") -> Image:
    """sensor_msgs/Image rgb8 from an H x W x 3 uint8 array."""
    arr = np.ascontiguousarray(rgb)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"image_msg: expected H x W x 3 uint8, got {arr.dtype} {arr.shape}")
    m = Image()
    m.header = Header(stamp=stamp_from_ns(stamp_ns), frame_id=frame_id)
    m.height, m.width = int(arr.shape[0]), int(arr.shape[1])
    m.encoding = "rgb8"
    m.is_bigendian = 0
    m.step = int(arr.shape[1] * 3)
    m.data = arr.tobytes()
    return m

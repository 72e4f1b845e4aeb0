"""The 16 absolute factor values of one cluster (article section 2.3.3, Eq 18'-30).

Everything here is geometry on already-measured quantities (stalk points in
the world frame, regions and berries in the image), so each factor can be
checked against its equation alone. Units are the article's (docs/interfaces.md):
mm, percent, px, g, Q grey value, category, unit vector, degrees.
"""

from __future__ import annotations

import math

import numpy as np

from grasp_fce_common.gripper import GripperGeometry
from grasp_fce_common.pose import ToolPose

FACTOR_NAMES: tuple[str, ...] = (
    "e21", "e22", "e23", "e24", "e25", "e26", "e27", "e28", "e29",
    "x210", "y210", "z210", "x211", "y211", "z211", "theta211",
)


# ---- Eq 18'-21: grasping position constraints on X and Y ---------------------------------------

def calculation_areas(gripper: GripperGeometry, stalk_length_mm: float) -> dict[str, float]:
    """Eq 20-21: g1 = 2g + w, l1 = 2l, g2 = 4g + w, l2 = l if l_p <= l else l_p (mm)."""
    g, fl, w = gripper.g, gripper.l, gripper.w
    return {"g1": 2 * g + w, "l1": 2 * fl, "g2": 4 * g + w,
            "l2": fl if stalk_length_mm <= fl else stalk_length_mm}


def free_distances(grasp_xy: np.ndarray, direction_xy: np.ndarray, obstacles_xy: np.ndarray,
                   gripper: GripperGeometry, stalk_length_mm: float) -> tuple[float, float]:
    """d_mx, d_my (mm): nearest obstacle across / along the stalk line from the grasp point.

    d_mx: across the stalk, among obstacle points within the band |s| <= l2/2 along it.
    d_my: along the stalk, among obstacle points within the band |r| <= g1/2 across it.
    `obstacles_xy` holds the other regions' contour points and the image border (the
    article extends an empty calculation area to the image border), in mm.
    """
    t = np.asarray(direction_xy, float)
    t = t / max(np.linalg.norm(t), 1e-12)
    n = np.array([-t[1], t[0]])
    rel = np.asarray(obstacles_xy, float).reshape(-1, 2) - np.asarray(grasp_xy, float)
    s, r = rel @ t, rel @ n
    areas = calculation_areas(gripper, stalk_length_mm)
    band_x = np.abs(s) <= areas["l2"] / 2.0
    band_y = np.abs(r) <= areas["g1"] / 2.0
    d_mx = float(np.abs(r[band_x]).min()) if band_x.any() else float("inf")
    d_my = float(np.abs(s[band_y]).min()) if band_y.any() else float("inf")
    return d_mx, d_my


def e21_x_constraint(d_mx: float, gripper: GripperGeometry) -> float:
    """Eq 18': e21 = 2 d_mx - 2 g - w."""
    return 2.0 * d_mx - 2.0 * gripper.g - gripper.w


def e22_y_constraint(d_my: float, gripper: GripperGeometry) -> float:
    """Eq 19: e22 = d_my - l."""
    return d_my - gripper.l


def e23_z_constraint(d_a_mm: float, d_b_mm: float, gripper: GripperGeometry) -> float:
    """Eq 22: e23 = (d_a + d_b)/2 - h/2, d_a, d_b heights of A and B above the belt."""
    return 0.5 * (d_a_mm + d_b_mm) - 0.5 * gripper.h


# ---- Eq 23-27: cluster features ---------------------------------------------------------------

def split_areas(body_mask: np.ndarray, offset: tuple[int, int], p_line: np.ndarray,
                direction: np.ndarray) -> tuple[float, float]:
    """Visible areas (px) of the two halves of the body on either side of the stalk line."""
    vs, us = np.nonzero(body_mask)
    if len(vs) == 0:
        return 0.0, 0.0
    du = us + offset[0] - p_line[0]
    dv = vs + offset[1] - p_line[1]
    side = du * direction[1] - dv * direction[0]
    left = float((side > 0).sum())
    right = float((side < 0).sum()) + 0.5 * float((side == 0).sum())
    left += 0.5 * float((side == 0).sum())
    return left, right


def e24_occlusion(area_1: float, area_2: float) -> float:
    """Eq 23: e24 = (a1 + a2) / (2 a1) in percent; a1 the larger half (taken as unoccluded)."""
    a1, a2 = max(area_1, area_2), min(area_1, area_2)
    if a1 <= 0:
        return float("nan")
    return 100.0 * (a1 + a2) / (2.0 * a1)


def weighted_centroid(mask: np.ndarray, weights: np.ndarray, offset: tuple[int, int]) -> np.ndarray:
    """Eq 25: x_o = sum x f / sum f over the region's points, f the grey value."""
    vs, us = np.nonzero(mask)
    f = weights[vs, us].astype(np.float64)
    if f.sum() <= 0:
        f = np.ones_like(f)
    return np.array([(us * f).sum() / f.sum() + offset[0], (vs * f).sum() / f.sum() + offset[1]])


def e25_compactness(berry_centres: np.ndarray, cluster_centroid: np.ndarray) -> float:
    """Eq 24: e25 = sum_i d_oi / n^2 (px), d_oi berry centroid to cluster centroid."""
    c = np.asarray(berry_centres, float).reshape(-1, 2)
    n = len(c)
    if n == 0:
        return float("nan")
    return float(np.linalg.norm(c - np.asarray(cluster_centroid, float), axis=1).sum() / n**2)


def e26_weight(berry_count: int, mean_berry_weight_g: float) -> float:
    """Eq 26: e26 = n k_a (g)."""
    return float(berry_count) * float(mean_berry_weight_g)


def e27_freshness(q_values: np.ndarray, statistic: str = "mean") -> float:
    """Eq 27: e27 = sum f(x,y) / n_R, mean Q grey value of the stalk region.

    statistic "lit": the 10th percentile of Q - 127.5 instead of the mean: shading pulls
    a pixel's chroma towards neutral, the lit side keeps the stalk's own colour.
    """
    q = np.asarray(q_values, float).ravel()
    if not q.size:
        return float("nan")
    if statistic == "lit":
        return float(127.5 + np.percentile(q - 127.5, 10.0))
    return float(q.mean())


# ---- Eq 28-30: stalk features -----------------------------------------------------------------

def xy_length(p: np.ndarray, q: np.ndarray) -> float:
    d = np.asarray(p, float)[:2] - np.asarray(q, float)[:2]
    return float(np.hypot(d[0], d[1]))


def e28_category(l_ab_mm: float, has_node: bool, l_eb_mm: float | None, gripper: GripperGeometry) -> int:
    """Eq 28: stalk category 1..6 from the XY-projected lengths l_AB, l_EB and the node flag."""
    fl = gripper.l
    if not has_node:
        return 1 if l_ab_mm >= fl else 2
    if l_ab_mm >= fl:
        return 3
    if l_ab_mm >= fl / 2.0:
        return 4
    if l_eb_mm is not None and l_eb_mm >= fl:
        return 5
    return 6


def stalk_length_direction(a_mm: np.ndarray, b_mm: np.ndarray, e_mm: np.ndarray | None,
                           category: int) -> tuple[float, np.ndarray]:
    """Eq 29-30: e29 = |AB| (categories 1-4) or |BE| (5-6); e210 = (A - B)/e29 or (B - E)/e29."""
    a, b = np.asarray(a_mm, float), np.asarray(b_mm, float)
    if category in (5, 6) and e_mm is not None:
        vec = b - np.asarray(e_mm, float)
    else:
        vec = a - b
    length = float(np.linalg.norm(vec))
    if length <= 0:
        return 0.0, np.full(3, np.nan)
    return length, vec / length


def point_e(b_xy: np.ndarray, branch_ends_xy: list[np.ndarray], body_contour_xy: np.ndarray) -> np.ndarray | None:
    """E of Eq 28: the bisector r2 of angle DBC meets the tangent r1 at the cluster's outermost point.

    The outermost contour point is taken as the body point furthest back along the
    bisector (the cluster shoulder the branches embrace); the tangent there is
    perpendicular to the bisector, so E = B + b ((P_out - B) . b). Returns None
    without two branch arms.
    """
    if len(branch_ends_xy) < 2 or len(body_contour_xy) == 0:
        return None
    b = np.asarray(b_xy, float)
    u1 = np.asarray(branch_ends_xy[0], float) - b
    u2 = np.asarray(branch_ends_xy[1], float) - b
    bis = u1 / max(np.linalg.norm(u1), 1e-12) + u2 / max(np.linalg.norm(u2), 1e-12)
    if np.linalg.norm(bis) < 1e-9:
        return None
    bis /= np.linalg.norm(bis)
    proj = (np.asarray(body_contour_xy, float) - b) @ bis
    ahead = proj[proj > 0]
    if ahead.size == 0:
        return None
    return b + bis * float(ahead.min())


# ---- e211: robot pose change ------------------------------------------------------------------

def grasp_yaw(direction_xy: np.ndarray) -> float:
    """Gripper yaw (rad) for a stalk along `direction_xy`: fingers close across it.

    The two-finger gripper is symmetric, so the yaw is the stalk's heading wrapped
    to (-pi/2, pi/2].
    """
    yaw = math.atan2(float(direction_xy[1]), float(direction_xy[0]))
    while yaw <= -math.pi / 2:
        yaw += math.pi
    while yaw > math.pi / 2:
        yaw -= math.pi
    return yaw


def e211_pose_change(tool: ToolPose, grasp_m: np.ndarray, grasp_yaw_rad: float) -> np.ndarray:
    """e211 = (x_g - x_p, y_g - y_p, z_g - z_p) in mm and theta_g - theta_p in degrees (wrapped to +-180)."""
    p = np.asarray(grasp_m, float)
    dth = math.degrees(tool.yaw - grasp_yaw_rad)
    dth = (dth + 180.0) % 360.0 - 180.0
    return np.array([(tool.x - p[0]) * 1000.0, (tool.y - p[1]) * 1000.0, (tool.z - p[2]) * 1000.0, dth])

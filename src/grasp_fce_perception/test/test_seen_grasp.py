"""Perception's inputs to the grasp planner: berry spheres from ellipses and heights, outlines, neighbours."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from grasp_fce_perception.berry_detection import BerryFit
from grasp_fce_perception.factors import GripperGeometry
from grasp_fce_perception.grasp_planner import GraspPlannerConfig
from grasp_fce_perception.seen_grasp import (
    RegionBerries,
    berry_spheres,
    plan_seen_grasp,
    seen_stalk_line,
    stalk_centreline_px,
)
from grasp_fce_perception.stereo_camera_model import StereoCameraModel

CAM = StereoCameraModel.default()


def _fit(centre_world: np.ndarray, radius: float) -> BerryFit:
    """The ellipse a sphere's top projects to: centre pixel of its top, diameter in px at that height."""
    top = centre_world + np.array([0.0, 0.0, radius])
    uv = CAM.project_left(top[None])[0]
    edge = CAM.project_left((top + np.array([radius, 0.0, 0.0]))[None])[0]
    d = 2.0 * float(np.linalg.norm(edge - uv))
    return BerryFit(centre=uv, axes=(d, d), angle_deg=0.0)


def _height_map(top_z_mm: float) -> np.ndarray:
    return np.full((CAM.height, CAM.width), top_z_mm, np.float32)


def test_berry_sphere_is_recovered_from_its_ellipse_and_the_stereo_height():
    centre = np.array([0.03, -0.02, 0.040])            # a berry lying on another cluster
    fit = _fit(centre, 0.010)
    c, r = berry_spheres([fit], CAM, _height_map(50.0))
    assert r[0] == pytest.approx(0.010, abs=2e-4)
    assert c[0] == pytest.approx(centre, abs=5e-4)
    # no height: the berry is taken to rest on the belt (top = 2 r)
    c0, r0 = berry_spheres([_fit(np.array([0.0, 0.0, 0.010]), 0.010)], CAM, None)
    assert c0[0] == pytest.approx([0.0, 0.0, 0.010], abs=5e-4) and r0[0] == pytest.approx(0.010, abs=3e-4)
    # unmatched pixels (NaN) fall back the same way
    c1, _ = berry_spheres([_fit(np.array([0.0, 0.0, 0.010]), 0.010)], CAM, _height_map(np.nan))
    assert c1[0][2] == pytest.approx(0.010, abs=5e-4)


def _region(label: int, contour_world: np.ndarray, z: float = 0.0) -> SimpleNamespace:
    uv = CAM.project_left(np.column_stack([contour_world, np.full(len(contour_world), z)]))
    x0, y0 = np.floor(uv.min(axis=0)).astype(int)
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int)
    return SimpleNamespace(label=label, contour=np.rint(uv).astype(int), x=int(x0), y=int(y0),
                           w=int(x1 - x0 + 1), h=int(y1 - y0 + 1))


def test_a_neighbour_without_berries_is_its_outline_at_its_height_and_blocks_the_jaw():
    # own stalk A (0) .. B (40 mm) along x at 15 mm; own berry at B. A stalk-less neighbour 26 mm beside A.
    line = seen_stalk_line(np.array([0.0, 0.0, 0.015]), np.array([0.045, 0.0, 0.015]), None, False)
    own = _region(1, np.array([[0.05, -0.01], [0.07, -0.01], [0.07, 0.01], [0.05, 0.01]]))
    ring = np.array([0.0, 0.026]) + 0.008 * np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 40)])
    nb = _region(2, ring, z=0.020)
    own_fit = _fit(np.array([0.055, 0.0, 0.010]), 0.010)
    edge = _height_map(20.0)
    berries = RegionBerries(lambda r: [own_fit] if r.label == 1 else None, CAM, None, edge)
    c, r = berries.spheres(nb)
    assert np.all(r == 0.0) and c[:, 2] == pytest.approx(0.020, abs=1e-6)
    stalk_px = CAM.project_left(line)
    px_per_mm = float(np.linalg.norm(CAM.project_left(np.array([[0.001, 0.0, 0.0]]))
                                     - CAM.project_left(np.array([[0.0, 0.0, 0.0]]))))
    mid = 0.5 * (line[0] + line[1])
    g = GripperGeometry()
    point, yaw, plan = plan_seen_grasp(GraspPlannerConfig(), g, line, stalk_px, own, [own, nb], berries,
                                       px_per_mm, mid, 0.0)
    assert plan is not None and plan.acceptable, plan.reason
    assert plan.margins.neighbour_clearance_mm >= 2.0 and plan.margins.own_clearance_mm >= 2.0
    # without the neighbour the same stalk is planned differently: it was taken into account
    _, _, alone = plan_seen_grasp(GraspPlannerConfig(), g, line, stalk_px, own, [own], berries, px_per_mm, mid, 0.0)
    assert alone.margins.neighbour_clearance_mm == np.inf
    assert np.linalg.norm(alone.point - point) > 1e-4 or abs(alone.yaw - yaw) > 1e-6
    # alternatives for a retry: distinct from the published pose; with the midpoint fallback, from the midpoint
    assert plan.alternatives and all(np.linalg.norm(a.point - point) > 0.006 or abs(a.yaw - yaw) > 0.19
                                     for a in plan.alternatives)
    tight = GraspPlannerConfig(held_safety_mm=100.0, fallback="midpoint")      # no pose is acceptable
    p, y, fb = plan_seen_grasp(tight, g, line, stalk_px, own, [own, nb], berries, px_per_mm, mid, 0.0)
    assert not fb.acceptable and np.array_equal(p, mid)
    assert fb.alternatives and all(np.linalg.norm(a.point - mid) > 0.006 or abs(a.yaw) > 0.19
                                   for a in fb.alternatives)
    # method midpoint: the article's point, no plan
    p, y, none = plan_seen_grasp(GraspPlannerConfig(method="midpoint"), g, line, stalk_px, own, [own, nb], berries,
                                 px_per_mm, mid, 0.3)
    assert none is None and np.array_equal(p, mid) and y == 0.3


def _fill_world_rect(img: np.ndarray, x: tuple[float, float], y: tuple[float, float], z: float, value: float) -> None:
    corners = np.array([[x[0], y[0], z], [x[1], y[0], z], [x[1], y[1], z], [x[0], y[1], z]])
    uv = CAM.project_left(corners)
    u0, v0 = np.floor(uv.min(axis=0)).astype(int)
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int)
    img[v0:v1 + 1, u0:u1 + 1] = value


def test_the_height_map_under_the_jaw_keeps_the_fingers_off_a_stalkless_cluster_the_stalk_lies_on():
    # own stalk A (0) .. B (45 mm) along x at 40 mm height, lying on a large stalk-less cluster whose outline is
    # far from the jaw; one of its berries rises to 45 mm beside the stalk near A (x 0..10, y 14..24 mm).
    # The regions model sees only the outline and plans at the stalk's middle, over that berry; the height
    # map model sees the berry and moves the jaw towards B.
    line = seen_stalk_line(np.array([0.0, 0.0, 0.040]), np.array([0.045, 0.0, 0.040]), None, False)
    own = _region(1, np.array([[0.06, -0.012], [0.09, -0.012], [0.09, 0.012], [0.06, 0.012]]), z=0.03)
    own.mask = np.ones((own.h, own.w), bool)
    disc = np.array([0.02, 0.0]) + 0.09 * np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 60)])
    nb = _region(2, disc, z=0.020)
    own_fit = _fit(np.array([0.075, 0.0, 0.030]), 0.010)
    heights = _height_map(20.0)                          # the lower cluster's surface, below the fingertips
    _fill_world_rect(heights, (0.0, 0.010), (0.014, 0.024), 0.045, 45.0)       # its berry beside the stalk
    _fill_world_rect(heights, (0.075 - 0.01, 0.075 + 0.01), (-0.01, 0.01), 0.04, 40.0)   # own berry
    stalk_px = CAM.project_left(line)
    dense = np.rint(stalk_px[0] + np.linspace(0.0, 1.0, 200)[:, None] * (stalk_px[1] - stalk_px[0])).astype(int)
    for u, v in dense:                                   # the stalk itself: taken out by the stalk band
        heights[v - 2:v + 3, u - 2:u + 3] = 42.0
    berries = RegionBerries(lambda r: [own_fit] if r.label == 1 else None, CAM, heights, _height_map(20.0))
    px_per_mm = float(np.linalg.norm(CAM.project_left(np.array([[0.001, 0.0, 0.0]]))
                                     - CAM.project_left(np.array([[0.0, 0.0, 0.0]]))))
    mid = 0.5 * (line[0] + line[1])
    g = GripperGeometry()
    cfg = GraspPlannerConfig(obstacle_model="height_map")
    point, _, plan = plan_seen_grasp(cfg, g, line, stalk_px[:2], own, [own, nb], berries, px_per_mm, mid, 0.0,
                                     stalk_pixels=dense)
    assert plan.acceptable, plan.reason
    assert plan.margins.neighbour_clearance_mm >= 2.0
    # the jaw (half-length 20 mm) ends beyond the berry's x = 10 mm by the berry safety
    assert point[0] - 0.020 * abs(np.cos(plan.yaw)) >= 0.010, (point, plan.yaw)
    regions = GraspPlannerConfig(obstacle_model="regions")
    p_reg, _, plan_reg = plan_seen_grasp(regions, g, line, stalk_px[:2], own, [own, nb], berries, px_per_mm, mid, 0.0,
                                         stalk_pixels=dense)
    assert p_reg[0] - 0.020 < 0.010 and plan_reg.margins.neighbour_clearance_mm > 10.0   # it did not see the berry
    # without the stalk band the stalk's own heights block every pose
    no_band = GraspPlannerConfig(obstacle_model="height_map", surface_stalk_band_mm=0.0)
    _, _, blocked = plan_seen_grasp(no_band, g, line, stalk_px[:2], own, [own, nb], berries, px_per_mm, mid, 0.0,
                                    stalk_pixels=dense)
    assert not blocked.acceptable and blocked.margins.neighbour_clearance_mm <= 0.0


def test_stalk_line_keeps_e_only_for_a_node():
    a, b, e = np.zeros(3), np.array([0.03, 0.0, 0.0]), np.array([0.05, 0.01, 0.0])
    assert len(seen_stalk_line(a, b, e, True)) == 3
    assert len(seen_stalk_line(a, b, e, False)) == 2
    assert len(seen_stalk_line(a, b, b.copy(), True)) == 2


def _arc_pixels(radius: float, a0: float, a1: float, width: float = 3.0) -> np.ndarray:
    """Pixels (u, v) of a stalk drawn as an arc of `radius` px round (200, 200) from angle a0 to a1 (rad)."""
    vs, us = np.mgrid[0:400, 0:400]
    r = np.hypot(us - 200.0, vs - 200.0)
    ang = np.arctan2(vs - 200.0, us - 200.0)
    m = (np.abs(r - radius) <= width / 2) & (ang >= min(a0, a1)) & (ang <= max(a0, a1))
    return np.column_stack([us[m], vs[m]])


def test_the_centreline_follows_a_bent_stalk_and_its_heading_at_a():
    a0, a1 = 0.0, 1.2                                    # a 69 deg arc of radius 80 px
    px = _arc_pixels(80.0, a0, a1)
    p_a = np.array([200.0 + 80.0 * np.cos(a0), 200.0 + 80.0 * np.sin(a0)])
    p_b = np.array([200.0 + 80.0 * np.cos(a1), 200.0 + 80.0 * np.sin(a1)])
    line = stalk_centreline_px(px, p_a, p_b, step_px=6.0)
    assert len(line) > 8
    assert np.allclose(line[0], p_a) and np.allclose(line[-1], p_b)
    # every point lies on the arc (within the stalk's half width), in order from A to B
    r = np.hypot(line[:, 0] - 200.0, line[:, 1] - 200.0)
    assert np.abs(r[1:-1] - 80.0).max() < 2.0
    ang = np.arctan2(line[:, 1] - 200.0, line[:, 0] - 200.0)
    assert np.all(np.diff(ang) > 0)
    # the heading leaving A is the arc's tangent (90 deg), not the chord's (124.4 deg)
    d = line[2] - line[0]
    heading = np.degrees(np.arctan2(d[1], d[0]))
    assert abs(heading - 90.0) < 12.0
    chord = np.degrees(np.arctan2(*(p_b - p_a)[::-1]))
    assert abs(chord - heading) > 20.0


def test_the_centreline_is_the_chord_without_pixels_or_for_a_stalk_shorter_than_two_steps():
    a, b = np.array([10.0, 10.0]), np.array([40.0, 10.0])
    assert np.allclose(stalk_centreline_px(np.zeros((0, 2)), a, b, 5.0), [a, b])
    assert np.allclose(stalk_centreline_px(np.array([[20, 10], [25, 10], [30, 10]]), a, b, 20.0), [a, b])
    assert np.allclose(stalk_centreline_px(np.array([[20, 10]]), a, b, 0.0), [a, b])

"""Factor equations (Eq 18'-30, e211) on hand-computed numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grasp_fce_perception import factors as fx

G = fx.GripperGeometry(finger_width_mm=8.0, finger_length_mm=40.0, opening_width_mm=24.0, finger_height_mm=30.0)


def test_factor_names_are_the_model_order():
    assert fx.FACTOR_NAMES == ("e21", "e22", "e23", "e24", "e25", "e26", "e27", "e28", "e29",
                               "x210", "y210", "z210", "x211", "y211", "z211", "theta211")


def test_gripper_rejects_non_positive():
    with pytest.raises(ValueError, match="finger_width_mm"):
        fx.GripperGeometry(finger_width_mm=0.0)
    assert fx.GripperGeometry.from_mapping({"finger_length_mm": 50}).l == 50.0


def test_calculation_areas_eq20_21():
    a = fx.calculation_areas(G, 30.0)
    assert a == {"g1": 2 * 8 + 24, "l1": 80.0, "g2": 4 * 8 + 24, "l2": 40.0}
    assert fx.calculation_areas(G, 65.0)["l2"] == 65.0


def test_e21_e22_e23_eq18_19_22():
    assert fx.e21_x_constraint(30.0, G) == pytest.approx(2 * 30 - 2 * 8 - 24)
    assert fx.e22_y_constraint(100.0, G) == pytest.approx(60.0)
    assert fx.e23_z_constraint(40.0, 20.0, G) == pytest.approx(30.0 - 15.0)


def test_free_distances_across_and_along_the_stalk():
    # stalk along +x through the origin, grasp point at the origin, l_p = 60 mm -> l2 = 60
    obstacles = np.array([
        [10.0, 35.0],    # across, inside the band |s| <= 30: d_mx candidate 35
        [10.0, -25.0],   # across on the other side: 25 (the minimum)
        [50.0, 5.0],     # outside the across band (s = 50 > 30), inside the along band (|r| <= 20): d_my 50
        [-70.0, 0.0],    # along, other direction: 70
        [20.0, 60.0],    # in the across band but farther
        [5.0, 22.0],     # |r| = 22 > g1/2 = 20: not along; across 22 -> new d_mx
    ])
    d_mx, d_my = fx.free_distances(np.zeros(2), np.array([1.0, 0.0]), obstacles, G, 60.0)
    assert d_mx == pytest.approx(22.0)
    assert d_my == pytest.approx(50.0)
    # rotating the whole layout does not change the distances
    th = 0.7
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    d2 = fx.free_distances(np.zeros(2), R @ np.array([1.0, 0.0]), obstacles @ R.T, G, 60.0)
    assert d2 == pytest.approx((22.0, 50.0))


def test_e24_occlusion_eq23_percent():
    assert fx.e24_occlusion(1000.0, 600.0) == pytest.approx(80.0)
    assert fx.e24_occlusion(600.0, 1000.0) == pytest.approx(80.0)
    assert fx.e24_occlusion(500.0, 500.0) == pytest.approx(100.0)


def test_split_areas_by_stalk_line():
    m = np.zeros((10, 20), bool)
    m[:, :15] = True                      # 150 px, split by the vertical line u = 10
    a, b = fx.split_areas(m, (0, 0), np.array([10.0, 0.0]), np.array([0.0, 1.0]))
    assert sorted([a, b]) == pytest.approx([50.0, 100.0], abs=10.0)
    assert a + b == pytest.approx(150.0)


def test_e25_compactness_eq24():
    centres = np.array([[3.0, 0.0], [0.0, 4.0], [-5.0, 0.0]])
    assert fx.e25_compactness(centres, np.zeros(2)) == pytest.approx((3 + 4 + 5) / 9)
    assert math.isnan(fx.e25_compactness(np.zeros((0, 2)), np.zeros(2)))


def test_weighted_centroid_eq25():
    m = np.zeros((5, 5), bool)
    m[2, 1] = m[2, 3] = True
    w = np.zeros((5, 5))
    w[2, 1], w[2, 3] = 1.0, 3.0
    c = fx.weighted_centroid(m, w, (10, 20))
    assert c == pytest.approx([10 + (1 * 1 + 3 * 3) / 4, 22.0])


def test_e26_e27():
    assert fx.e26_weight(85, 7.5) == pytest.approx(637.5)
    assert fx.e27_freshness(np.array([80.0, 90.0, 100.0])) == pytest.approx(90.0)
    q = np.linspace(90.0, 110.0, 101)
    assert fx.e27_freshness(q, "lit") == pytest.approx(92.0)


@pytest.mark.parametrize(("l_ab", "node", "l_eb", "cat"), [
    (45.0, False, None, 1), (40.0, False, None, 1), (39.9, False, None, 2),
    (40.0, True, None, 3), (25.0, True, None, 4), (20.0, True, None, 4),
    (19.0, True, 45.0, 5), (19.0, True, 30.0, 6), (19.0, True, None, 6),
])
def test_e28_category_eq28(l_ab, node, l_eb, cat):
    assert fx.e28_category(l_ab, node, l_eb, G) == cat


def test_e29_e210_eq29_30():
    A, B, E = np.array([30.0, 40.0, 0.0]), np.zeros(3), np.array([0.0, -10.0, 0.0])
    length, d = fx.stalk_length_direction(A, B, E, 1)
    assert length == pytest.approx(50.0)
    assert d == pytest.approx([0.6, 0.8, 0.0])
    length, d = fx.stalk_length_direction(A, B, E, 5)
    assert length == pytest.approx(10.0)
    assert d == pytest.approx([0.0, 1.0, 0.0])


def test_point_e_on_bisector_at_the_tangent():
    B = np.array([0.0, 0.0])
    D, C = np.array([10.0, 10.0]), np.array([10.0, -10.0])   # bisector +x
    contour = np.array([[25.0, 0.0], [30.0, 8.0], [40.0, -12.0], [60.0, 0.0]])
    E = fx.point_e(B, [D, C], contour)
    assert np.allclose(E, [25.0, 0.0])
    assert fx.point_e(B, [D], contour) is None


def test_grasp_yaw_and_e211():
    assert fx.grasp_yaw(np.array([1.0, 1.0])) == pytest.approx(math.pi / 4)
    assert fx.grasp_yaw(np.array([-1.0, -1.0])) == pytest.approx(math.pi / 4)   # symmetric gripper
    assert fx.grasp_yaw(np.array([0.0, 1.0])) == pytest.approx(math.pi / 2)
    tool = fx.ToolPose(0.1, -0.05, 0.3, math.radians(30))
    e = fx.e211_pose_change(tool, np.array([0.2, 0.05, 0.04]), math.radians(-20))
    assert e == pytest.approx([-100.0, -100.0, 260.0, 50.0])
    e = fx.e211_pose_change(fx.ToolPose(yaw=math.radians(170)), np.zeros(3), math.radians(-170))
    assert e[3] == pytest.approx(-20.0)

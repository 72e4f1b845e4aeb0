"""True factors from the world: Eq 22, 28-30, e211, e24, e21/e22 against hand numbers."""

import math

import numpy as np
import pytest

from grasp_fce_common.parameter_file import find_config
from grasp_fce_perception.stereo_camera_model import StereoCameraModel
from grasp_fce_robot_sim.world.ground_truth import scene_ground_truth
from grasp_fce_robot_sim.world.scene_generator import FAMILIES, WorldConfig, generate_batch, make_cluster
from grasp_fce_robot_sim.world.true_factors import (
    FACTOR_NAMES,
    GripperGeometry,
    ToolPose,
    cluster_true_factors,
    load_gripper,
    q_grey_of_srgb,
    stalk_truth,
)
from grasp_fce_robot_sim.world.world import World

GRIP = GripperGeometry(finger_width_mm=8.0, finger_length_mm=40.0, opening_width_mm=24.0, finger_height_mm=30.0)


def _cluster(cid=1, pos=(0.0, 0.0), n=30, seed=0):
    rng = np.random.default_rng(seed)
    return make_cluster(cid, FAMILIES["mixed"], WorldConfig(), rng, pos, 0.0, n)


def _set_stalk(cl, a, b, e=None, has_node=None):
    """Replace the stalk by a straight A-B (and E) in both rest and settled shapes."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    pts = np.linspace(a, b, 5)
    cl.stalk.points = pts.copy()
    cl.rest_stalk_points = pts.copy()
    node = has_node if has_node is not None else e is not None
    cl.stalk.has_node = node
    cl.stalk.e_point = None if e is None else np.asarray(e, float)
    cl.rest_e_point = None if e is None else np.asarray(e, float).copy()
    cl.stalk.branches = []
    cl.rest_branches = []


def test_gripper_yaml_is_read():
    g = load_gripper(find_config("gripper.yaml", "grasp_fce_robot_sim"))
    assert (g.g, g.l, g.w, g.h) == (8.0, 40.0, 24.0, 30.0)


@pytest.mark.parametrize(
    ("a_mm", "e_mm", "node", "category"),
    [
        ((-60, 0, 10), None, False, 1),    # l_AB = 60 >= l = 40, no node
        ((-30, 0, 10), None, False, 2),    # 30 < 40
        ((-45, 0, 10), (20, 0, 10), True, 3),   # node, l_AB >= l
        ((-25, 0, 10), (20, 0, 10), True, 4),   # node, l/2 <= 25 < l
        ((-15, 0, 10), (45, 0, 10), True, 5),   # node, l_AB < l/2, l_EB = 45 >= l
        ((-15, 0, 10), (30, 0, 10), True, 6),   # node, l_AB < l/2, l_EB = 30 < l
    ],
)
def test_stalk_category_eq28(a_mm, e_mm, node, category):
    cl = _cluster()
    b = np.array([0.0, 0.0, 0.01])
    _set_stalk(cl, np.array(a_mm) / 1000.0, b, None if e_mm is None else np.array(e_mm) / 1000.0, node)
    st = stalk_truth(cl, GRIP)
    assert st.category == category


def test_length_direction_height_and_pose_change_hand_numbers():
    cl = _cluster()
    a = np.array([-0.048, 0.036, 0.012])  # |AB|_xy = 60 mm
    b = np.array([0.0, 0.0, 0.028])
    _set_stalk(cl, a, b)
    w = World([cl], batch_id=1, family="mixed", seed=0)
    # World() re-settles: a lone cluster on the belt keeps its rest shape.
    st = stalk_truth(w.clusters[1], GRIP)
    assert st.category == 1
    ab = a - b
    assert st.length == pytest.approx(np.linalg.norm(ab))
    np.testing.assert_allclose(st.direction, ab / np.linalg.norm(ab))
    np.testing.assert_allclose(st.grasp_point, (a + b) / 2)
    tool = ToolPose(0.1, -0.2, 0.3, math.radians(10.0))
    v = cluster_true_factors(w, 1, GRIP, tool_pose=tool)
    assert v[2] == pytest.approx((12.0 + 28.0) / 2 - 15.0)  # Eq 22
    assert v[8] == pytest.approx(np.linalg.norm(ab) * 1000.0)  # Eq 29, mm
    np.testing.assert_allclose(v[9:12], ab / np.linalg.norm(ab))  # Eq 30
    gp = (a + b) / 2
    np.testing.assert_allclose(v[12:15], (np.array([0.1, -0.2, 0.3]) - gp) * 1000.0)
    # Stalk heading atan2(36, -48) = 143.13 deg; the gripper is symmetric -> -36.87 deg.
    assert v[15] == pytest.approx(10.0 - (-36.8699), abs=1e-3)
    # Without a camera or areas, those factors are NaN; without a tool pose, e211 is NaN.
    assert np.isnan(v[0]) and np.isnan(v[1]) and np.isnan(v[3]) and np.isnan(v[4])
    assert np.all(np.isnan(cluster_true_factors(w, 1, GRIP)[12:16]))
    assert v[5] == pytest.approx(cl.mass_g)


def test_categories_5_6_use_eb():
    cl = _cluster()
    b = np.array([0.0, 0.0, 0.02])
    e = np.array([0.045, 0.0, 0.03])
    _set_stalk(cl, np.array([-0.015, 0.0, 0.02]), b, e)
    st = stalk_truth(cl, GRIP)
    assert st.category == 5
    assert st.length == pytest.approx(np.linalg.norm(b - e))
    np.testing.assert_allclose(st.direction, (b - e) / np.linalg.norm(b - e))
    np.testing.assert_allclose(st.grasp_point, (b + e) / 2)


def test_freshness_q_grey():
    # Perception's mapping: grey = 127.5 (1 + Q / (0.523 * 255)), Q = 0.211 R - 0.523 G + 0.312 B.
    q = 0.211 * 112 - 0.523 * 148 + 0.312 * 58
    assert q_grey_of_srgb([112, 148, 58]) == pytest.approx(127.5 * (1 + q / (0.523 * 255)))
    fresh, dry = _cluster(seed=1), _cluster(seed=2)
    fresh.freshness, dry.freshness = 1.0, 0.0
    w = World([fresh, _with_id(dry, 2, (0.2, 0.0))], 1, "mixed", 0)
    e27 = [cluster_true_factors(w, i, GRIP)[6] for i in (1, 2)]
    assert e27[0] < e27[1]  # green stalks have a lower Q grey value than brown ones
    assert e27[0] == pytest.approx(93.4, abs=0.2)


def _with_id(cl, cid, pos):
    new = _cluster(cid, pos, cl.berry_count, seed=cid + 10)
    new.freshness = cl.freshness
    return new


def test_free_distances_eq18_with_a_neighbour_across_the_stalk():
    cam = StereoCameraModel.default()
    c1 = _cluster(1, (0.0, 0.0), 30, seed=3)
    # Stalk along x, away from the cluster (which lies around the origin).
    xmin = c1.rest_centres[:, 0].min() - 0.015
    a = np.array([xmin - 0.06, 0.0, 0.005])
    b = np.array([xmin, 0.0, 0.005])
    _set_stalk(c1, a, b)
    grasp = (a + b) / 2
    # A one-berry "cluster" 50 mm across the stalk from the grasp point (its disc edge at 50 - r).
    c2 = _cluster(2, (0.3, 0.2), 1, seed=4)
    shift = np.array([grasp[0], grasp[1] + 0.05, 0.0]) - np.array([*c2.rest_centres[0, :2], 0.0])
    for arr in (c2.rest_centres, c2.berry_centres, c2.rest_pedicel_roots, c2.pedicel_roots):
        arr += shift
    _set_stalk(c2, c2.rest_centres[0] + [0.0, 0.03, 0.0], c2.rest_centres[0] + [0.0, 0.012, 0.0])
    c2.rest_rachis_points = [c2.rest_rachis_points[0] + shift]
    w = World([c1, c2], 1, "mixed", 0)
    v = cluster_true_factors(w, 1, GRIP, camera=cam)
    _, r2 = w.clusters[2].xy_footprint_discs()
    d_mx = (0.05 - r2[0]) * 1000.0
    assert v[0] == pytest.approx(2 * d_mx - 2 * GRIP.g - GRIP.w, abs=0.6)
    # Alone, the free distance extends to the image border: far larger.
    w.remove(2)
    v_alone = cluster_true_factors(w, 1, GRIP, camera=cam)
    assert v_alone[0] > v[0] + 100.0


def test_scene_ground_truth_matches_world_and_factor_order():
    cam = StereoCameraModel.default()
    w = generate_batch("position_constraints", 4, 2)
    gt = scene_ground_truth(w, GRIP, cam, None, ToolPose())
    assert gt.batch_id == 2 and gt.family == "position_constraints" and gt.seed == 4
    assert tuple(gt.factor_names) == FACTOR_NAMES and len(FACTOR_NAMES) == 16
    for c in gt.clusters:
        cl = w.clusters[c.id]
        assert c.berry_count == cl.berry_count
        np.testing.assert_array_equal(c.stalk_a, cl.stalk_a)
        assert c.resting_on == sorted(w.resting_on(c.id))
        assert c.supporting == sorted(w.supported_by_me(c.id))
        assert c.factor_values.shape == (16,)
        assert np.isnan(c.factor_values[3])  # no render: no occlusion value
        assert np.all(np.isfinite(np.delete(c.factor_values, 3)))
        assert 1 <= c.stalk_category <= 6
        np.testing.assert_allclose(cam.project_left(c.stalk_a[None, :])[0], c.stalk_a_px)

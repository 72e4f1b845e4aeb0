"""Stereo camera model: projection / back-projection round trips, depth rule, YAML."""


import numpy as np
import pytest

from grasp_fce_common.parameter_file import find_config
from grasp_fce_perception.stereo_camera_model import (
    CameraModelError,
    PinholeCamera,
    StereoCameraModel,
    rotation_from_rpy,
    rpy_from_rotation,
)

CAMERA_YAML = find_config("camera.yaml", "grasp_fce_perception")


@pytest.fixture
def rig() -> StereoCameraModel:
    return StereoCameraModel.load(CAMERA_YAML)


def _belt_points(n=200, seed=1):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.3, 0.3, n), rng.uniform(0.0, 0.2, n)])


def test_yaml_matches_default_and_baseline(rig):
    assert rig.width == 1280 and rig.height == 960
    assert rig.baseline == pytest.approx(0.0902, abs=1e-9)
    d = StereoCameraModel.default()
    np.testing.assert_allclose(d.right.P, rig.right.P)
    np.testing.assert_allclose(d.world_from_left_optical, rig.world_from_left_optical, atol=1e-12)


def test_camera_looks_down_from_above(rig):
    # The origin of the world (belt under the robot) is in front of the camera, 0.8 m away.
    assert rig.depth([0.0, 0.0, 0.0])[0] == pytest.approx(0.80)
    # A point 0.1 m above the belt is 0.1 m closer.
    assert rig.depth([0.0, 0.0, 0.1])[0] == pytest.approx(0.70)
    # World x (downstream) is image u to the right, world y is image v upwards.
    uv0 = rig.project_left([0.0, 0.0, 0.0])[0]
    uvx = rig.project_left([0.1, 0.0, 0.0])[0]
    uvy = rig.project_left([0.0, 0.1, 0.0])[0]
    assert uvx[0] > uv0[0] and abs(uvx[1] - uv0[1]) < 1e-9
    assert uvy[1] < uv0[1]


def test_project_then_back_project_round_trip(rig):
    pts = _belt_points()
    uvl, uvr = rig.project(pts)
    # Rectified: same row in both images.
    np.testing.assert_allclose(uvl[:, 1], uvr[:, 1], atol=1e-9)
    disparity = uvl[:, 0] - uvr[:, 0]
    z = rig.depth(pts)
    np.testing.assert_allclose(z, rig.left.fx * rig.baseline / disparity, rtol=1e-12)
    back = rig.pixel_disparity_to_world(uvl, disparity)
    np.testing.assert_allclose(back, pts, atol=1e-12)
    np.testing.assert_allclose(rig.triangulate(uvl, uvr), pts, atol=1e-12)
    np.testing.assert_allclose(rig.disparity_from_depth(z), disparity, rtol=1e-12)


def test_depth_from_disparity_hand_number(rig):
    # Z = fx B / d: 1108.52 * 0.0902 / 124.985 = 0.8 m.
    d = 1108.52 * 0.0902 / 0.8
    assert rig.depth_from_disparity(d) == pytest.approx(0.8)
    assert np.isnan(rig.depth_from_disparity(0.0))
    assert np.isnan(rig.depth_from_disparity(-3.0))


def test_ray_plane_hits_the_projected_point(rig):
    pts = _belt_points(50)
    uvl = rig.project_left(pts)
    hit = rig.ray_plane_world(uvl, 0.0)
    flat = pts.copy()
    # Projecting a ray to z=0 must give the belt point under the same pixel.
    np.testing.assert_allclose(rig.project_left(hit), uvl, atol=1e-9)
    assert np.allclose(hit[:, 2], 0.0)
    assert flat.shape == hit.shape


def test_camera_info_dict_round_trip(rig):
    li, ri = rig.to_camera_info_dicts()
    assert li["distortion_model"] == "plumb_bob"
    assert len(li["k"]) == 9 and len(li["r"]) == 9 and len(li["p"]) == 12 and len(li["d"]) == 5
    assert ri["p"][3] == pytest.approx(-rig.left.fx * rig.baseline)
    again = StereoCameraModel(
        PinholeCamera.from_camera_info_dict(li), PinholeCamera.from_camera_info_dict(ri), rig.world_from_left_optical
    )
    pts = _belt_points(20)
    np.testing.assert_allclose(again.project_right(pts), rig.project_right(pts))


def test_yaml_save_load_round_trip(rig, tmp_path):
    path = tmp_path / "cam.yaml"
    rig.save(path)
    again = StereoCameraModel.load(path)
    np.testing.assert_allclose(again.right.P, rig.right.P)
    np.testing.assert_allclose(again.world_from_left_optical, rig.world_from_left_optical, atol=1e-12)


def test_scaled_rig_keeps_geometry(rig):
    half = rig.scaled(640, 480)
    pts = _belt_points(30)
    full_uv = rig.project_left(pts)
    half_uv = half.project_left(pts)
    np.testing.assert_allclose((half_uv + 0.5) * 2.0 - 0.5, full_uv, atol=1e-9)
    assert half.baseline == pytest.approx(rig.baseline)
    np.testing.assert_allclose(half.depth_from_disparity(half_uv[:, 0] - half.project_right(pts)[:, 0]),
                               rig.depth(pts), rtol=1e-12)


def test_distorted_camera_rectify_inverts_project_raw():
    cam = PinholeCamera(
        1280, 960, K=[[1100, 0, 640], [0, 1100, 480], [0, 0, 1]], D=[-0.12, 0.05, 0.001, -0.0005, 0.0],
        P=[[1100, 0, 640, 0], [0, 1100, 480, 0], [0, 0, 1, 0]],
    )
    pts = np.column_stack([np.linspace(-0.3, 0.3, 11), np.linspace(-0.2, 0.2, 11), np.full(11, 0.8)])
    raw = cam.project_raw(pts)
    rect = cam.rectify_pixels(raw)
    np.testing.assert_allclose(rect, cam.project(pts), atol=1e-3)
    # Barrel distortion pulls corners towards the centre.
    assert np.linalg.norm(raw[0] - [640, 480]) < np.linalg.norm(cam.project(pts)[0] - [640, 480])


def test_rpy_round_trip():
    for rpy in [(0.1, -0.2, 0.3), (np.pi, 0.0, 0.0), (0.0, 0.0, -2.0)]:
        R = rotation_from_rpy(*rpy)
        np.testing.assert_allclose(rotation_from_rpy(*rpy_from_rotation(R)), R, atol=1e-12)


def test_bad_inputs_name_the_problem(rig, tmp_path):
    with pytest.raises(CameraModelError, match="K"):
        PinholeCamera(100, 100, K=[1, 2, 3])
    with pytest.raises(CameraModelError, match="K: focal lengths must be positive"):
        PinholeCamera(100, 100, K=[0, 0, 50, 0, 100, 50, 0, 0, 1])
    with pytest.raises(CameraModelError, match="N x 3"):
        rig.project_left(np.zeros((4, 2)))
    with pytest.raises(CameraModelError, match="baseline"):
        StereoCameraModel(rig.left, rig.left.scaled(1280, 960), np.eye(4)).baseline  # noqa: B018
    bad = tmp_path / "bad.yaml"
    bad.write_text("foo: 1\n")
    with pytest.raises(CameraModelError, match="camera"):
        StereoCameraModel.load(bad)


def test_belt_depth_and_the_stereo_search_range(rig):
    """belt_depth: the belt where the left optical axis meets it (0.80 m, as above); search_disparities:
    the disparities of the belt and of max_height_mm above it, which back-project to those depths; a
    height beyond the camera is clamped 5 cm in front of it."""
    assert rig.belt_depth() == pytest.approx(0.80, abs=1e-9)
    d_belt, d_top = rig.search_disparities(450.0)
    assert d_top > d_belt > 0.0
    assert float(rig.depth_from_disparity(d_belt)) == pytest.approx(0.80, abs=1e-9)
    assert float(rig.depth_from_disparity(d_top)) == pytest.approx(0.35, abs=1e-9)
    assert float(rig.depth_from_disparity(rig.search_disparities(5000.0)[1])) == pytest.approx(0.05, abs=1e-9)

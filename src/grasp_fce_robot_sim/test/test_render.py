"""Renderer against the world: areas, projected stalk points, stereo depth, removal, reproducibility."""


import cv2
import numpy as np
import pytest

from grasp_fce_common.parameter_file import find_config
from grasp_fce_perception.stereo_camera_model import StereoCameraModel
from grasp_fce_robot_sim.world.ground_truth import scene_ground_truth
from grasp_fce_robot_sim.world.renderer import PART_BERRY, PART_STALK, RenderOptions, StereoRenderer
from grasp_fce_robot_sim.world.scene_generator import generate_batch
from grasp_fce_robot_sim.world.true_factors import GripperGeometry


@pytest.fixture(scope="module")
def camera():
    return StereoCameraModel.load(find_config("camera.yaml", "grasp_fce_robot_sim"))


@pytest.fixture(scope="module")
def clean_renderer(camera):
    return StereoRenderer(camera, RenderOptions(noise=False, lighting_variation=False))


@pytest.fixture(scope="module")
def apart(clean_renderer):
    """Clusters lying apart (stalk family): every stalk is visible."""
    world = generate_batch("stalk_features", 21, 1)
    return world, clean_renderer.render(world)


@pytest.fixture(scope="module")
def stacked():
    for seed in range(40):
        w = generate_batch("position_constraints", seed, 1)
        if any(w.resting_on(c) for c in w.clusters):
            return seed
    raise AssertionError("no stacked batch")


def _berry_silhouettes(camera, cluster, window):
    """Independent silhouette: pixels whose ray meets a berry ellipsoid (dense conic test over `window`)."""
    u0, v0, u1, v1 = window
    H, W = v1 - v0, u1 - u0
    vv, uu = np.mgrid[v0:v1, u0:u1]
    d = np.stack([(uu - camera.left.cx) / camera.left.fx, (vv - camera.left.cy) / camera.left.fy,
                  np.ones((H, W))], axis=-1).reshape(-1, 3)
    R = camera.left_optical_from_world[:3, :3]
    centres = camera.world_to_left_optical(cluster.berry_centres)
    mask = np.zeros(H * W, bool)
    for c, axes, semi in zip(centres, cluster.berry_axes, cluster.berry_semi_axes, strict=True):
        Ro = R @ axes
        A = Ro @ np.diag(1.0 / semi**2) @ Ro.T
        Ac = A @ c
        C = np.outer(Ac, Ac) - (c @ Ac - 1.0) * A
        mask |= np.einsum("ni,ij,nj->n", d, C, d) > 0
    return mask.reshape(H, W)


@pytest.mark.slow
def test_visible_area_equals_label_count_and_berry_silhouettes(camera, apart):
    world, frame = apart
    gt = scene_ground_truth(world, GripperGeometry(), camera, frame)
    assert len(gt.clusters) == len(world)
    for c in gt.clusters:
        assert c.visible_area_px == np.count_nonzero(frame.label_left == c.id)
        assert c.visible_area_px > 1000
    # Nothing occludes a lone cluster: visible == total, and the berries' exact silhouettes
    # are inside its label region; its berry pixels are inside the silhouettes.
    cid = min(world.clusters)
    cl = world.clusters[cid]
    assert frame.total_area_px[cid] == frame.visible_area_px[cid]
    vs, us = np.nonzero(frame.label_left == cid)
    window = (max(0, us.min() - 40), max(0, vs.min() - 40), min(camera.width, us.max() + 40),
              min(camera.height, vs.max() + 40))
    sil = _berry_silhouettes(camera, cl, window)
    label = (frame.label_left == cid)[window[1]:window[3], window[0]:window[2]]
    part = frame.part_left[window[1]:window[3], window[0]:window[2]]
    assert np.count_nonzero(label) == frame.visible_area_px[cid]  # the window holds all of it
    berries = label & (part == PART_BERRY)
    assert np.count_nonzero(sil & ~label) <= 0.001 * sil.sum()
    assert np.count_nonzero(berries & ~sil) <= 0.001 * sil.sum()
    assert np.count_nonzero(sil) > 0.8 * np.count_nonzero(label)


def test_total_area_is_the_area_with_the_others_removed(camera, clean_renderer, stacked):
    world = generate_batch("position_constraints", stacked, 1)
    frame = clean_renderer.render(world)
    bottom = world.stacking_order()[0]
    covered = [c for c in world.clusters if bottom in world.resting_on(c)]
    assert frame.visible_area_px[bottom] <= frame.total_area_px[bottom]
    for cid in list(world.clusters):
        if cid != bottom:
            world.remove(cid)
    alone = clean_renderer.render(world)
    assert alone.visible_area_px[bottom] == frame.total_area_px[bottom]
    if covered:
        assert frame.visible_area_px[bottom] < frame.total_area_px[bottom]


def _stalk_centre_offset(camera, label, part, cid, p, q, right=False):
    """Sub-pixel offset of the rendered stalk's centre from the projected centre line at p (towards q)."""
    proj = camera.project_right if right else camera.project_left
    uv_p, uv_q = proj(np.vstack([p, q]))
    t = (uv_q - uv_p) / np.linalg.norm(uv_q - uv_p)
    n = np.array([-t[1], t[0]])
    s = np.arange(-10.0, 10.0, 0.02)
    pts = uv_p[None, :] + s[:, None] * n[None, :]
    px = np.round(pts).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < camera.width) & (px[:, 1] >= 0) & (px[:, 1] < camera.height)
    hit = np.zeros(len(s), bool)
    hit[inside] = (label[px[inside, 1], px[inside, 0]] == cid) & (part[px[inside, 1], px[inside, 0]] == PART_STALK)
    if not hit.any():
        return None, 0.0
    idx = np.nonzero(hit)[0]
    if idx[-1] - idx[0] + 1 != len(idx):  # not one run: something else crosses here
        return None, 0.0
    return float(s[hit].mean()), float(np.ptp(s[hit]))


def test_stalk_points_project_to_the_stalk_in_both_cameras(camera, apart):
    world, frame = apart
    checked = 0
    for cid, cl in world.clusters.items():
        pts = cl.stalk.points
        uv_l = camera.project_left(cl.stalk_a[None, :])[0]
        uv_r = camera.project_right(cl.stalk_a[None, :])[0]
        # A (free end) lies on its stalk in both images.
        assert frame.label_left[round(uv_l[1]), round(uv_l[0])] == cid
        assert frame.part_left[round(uv_l[1]), round(uv_l[0])] == PART_STALK
        assert frame.label_right[round(uv_r[1]), round(uv_r[0])] == cid
        assert frame.part_right[round(uv_r[1]), round(uv_r[0])] == PART_STALK
        # B belongs to the same cluster in both images (stalk or the berries it enters).
        ub = camera.project_left(cl.stalk_b[None, :])[0]
        assert frame.label_left[round(ub[1]), round(ub[0])] == cid
        # Sub-pixel: the centre line of the rendered stalk is where the camera model projects it.
        seg = pts[1] - pts[0]
        if np.linalg.norm(seg[:2]) < 4 * cl.stalk_radius:
            continue
        p = pts[0] + 0.5 * seg
        for right, label, part in ((False, frame.label_left, frame.part_left),
                                   (True, frame.label_right, frame.part_right)):
            off, width = _stalk_centre_offset(camera, label, part, cid, p, pts[1], right)
            if off is None:
                continue
            z = camera.depth(p[None, :])[0]
            expected = 2 * cl.stalk_radius * camera.left.fx / z
            assert abs(width - expected) < 1.5
            assert abs(off) < 0.5, f"cluster {cid} right={right}: stalk centre {off:.2f} px off"
            checked += 1
    assert checked >= 6


def test_depth_image_matches_world_depth_at_berry_tops(camera, apart):
    world, frame = apart
    n = 0
    for cl in world.clusters.values():
        top = cl.berry_centres.copy()
        top[:, 2] += cl.vertical_half_extent
        # Berries whose top is the highest thing around (visible from above).
        order = np.argsort(-top[:, 2])[:5]
        for i in order:
            uv = camera.project_left(top[i][None, :])[0]
            u, v = round(uv[0]), round(uv[1])
            z_img = frame.depth_left[v, u]
            z_true = camera.depth(top[i][None, :])[0]
            if frame.label_left[v, u] == cl.id and frame.part_left[v, u] == PART_BERRY:
                assert abs(z_img - z_true) < 2e-3
                n += 1
    assert n >= 10
    # Belt pixels: depth of the plane z = 0.
    belt = frame.label_left == 0
    vs, us = np.nonzero(belt)
    sel = slice(None, None, 997)
    pw = camera.ray_plane_world(np.column_stack([us[sel], vs[sel]]).astype(float), 0.0)
    np.testing.assert_allclose(frame.depth_left[vs[sel], us[sel]], camera.depth(pw), atol=1e-5)


@pytest.mark.slow
def test_stereo_matching_on_the_rendered_pair_recovers_world_depth(camera, stacked):
    renderer = StereoRenderer(camera, RenderOptions(width=640, height=480))  # noise, shadows, light variation on
    world = generate_batch("position_constraints", stacked, 1)
    frame = renderer.render(world)
    cam = renderer.camera
    gl = cv2.cvtColor(frame.left, cv2.COLOR_RGB2GRAY)
    gr = cv2.cvtColor(frame.right, cv2.COLOR_RGB2GRAY)
    d_belt = cam.left.fx * cam.baseline / 0.8
    sgbm = cv2.StereoSGBM_create(minDisparity=int(d_belt) - 14, numDisparities=48, blockSize=5,
                                 P1=8 * 25, P2=32 * 25, uniquenessRatio=10, speckleWindowSize=50, speckleRange=2)
    disp = sgbm.compute(gl, gr).astype(np.float32) / 16.0
    valid = disp > sgbm.getMinDisparity()
    valid[:, :120] = False  # left band without right-image overlap
    z_true = frame.depth_left
    z_est = cam.depth_from_disparity(disp)
    err = np.abs(z_est - z_true)[valid]
    assert valid.mean() > 0.6
    assert np.median(err) < 0.004
    assert np.mean(err < 0.015) > 0.85
    # On the grapes themselves too.
    grapes = valid & (frame.label_left > 0)
    assert grapes.sum() > 2000
    assert np.median(np.abs(z_est - z_true)[grapes]) < 0.006


def test_same_world_same_images_noise_changes_with_frame(camera):
    world = generate_batch("mixed", 8, 2)
    opts = RenderOptions(width=320, height=240)
    a = StereoRenderer(camera, opts).render(world)
    b = StereoRenderer(camera, opts).render(world)
    np.testing.assert_array_equal(a.left, b.left)
    np.testing.assert_array_equal(a.right, b.right)
    c = StereoRenderer(camera, opts).render(world, frame_index=1)
    assert not np.array_equal(a.left, c.left)
    np.testing.assert_array_equal(a.label_left, c.label_left)
    assert a.left.shape == (240, 320, 3) and a.left.dtype == np.uint8
    assert a.label_left.shape == (240, 320) and a.depth_left.dtype == np.float32


def test_highlights_saturate_on_berries(camera, apart):
    _world, frame = apart
    hsv = cv2.cvtColor(frame.left, cv2.COLOR_RGB2HSV)
    berries = (frame.label_left > 0) & (frame.part_left == PART_BERRY)
    s = hsv[..., 1][berries]
    v = hsv[..., 2][berries]
    # Berry bodies are saturated yellow-green; the highlights are bright and nearly white (low S).
    assert np.median(s) > 90
    assert np.mean((v > 235) & (s < 60)) > 0.002
    h = hsv[..., 0][berries]
    assert 25 <= np.median(h) <= 45  # OpenCV hue 0..180: yellow-green


def test_removal_shows_in_the_next_render(camera, clean_renderer, stacked):
    world = generate_batch("position_constraints", stacked, 1)
    before = clean_renderer.render(world)
    top = next(c for c in world.stacking_order() if world.resting_on(c))
    support = sorted(world.resting_on(top))[0]
    moved = world.remove(support)
    after = clean_renderer.render(world)
    assert not np.any(after.label_left == support)
    assert support not in after.visible_area_px
    assert top in moved
    # The fallen cluster is now further from the camera where it lay on the removed one.
    was = before.label_left == top
    now = after.label_left == top
    both = was & now
    assert np.median(after.depth_left[both] - before.depth_left[both]) > 0.0
    for cid in world.clusters:
        assert after.visible_area_px[cid] == np.count_nonzero(now if cid == top else after.label_left == cid)


def test_distorted_camera_gets_raw_images_that_rectify_back(camera):
    from grasp_fce_perception.stereo_camera_model import PinholeCamera

    D = [-0.12, 0.04, 0.0005, -0.0003, 0.0]

    def distorted(c):
        return PinholeCamera(c.width, c.height, c.K, D, c.R, c.P, frame_id=c.frame_id)

    rig = StereoCameraModel(distorted(camera.left), distorted(camera.right), camera.world_from_left_optical)
    opts = RenderOptions(width=640, height=480, noise=False, lighting_variation=False)
    renderer = StereoRenderer(rig, opts)
    world = generate_batch("stalk_features", 21, 1)
    frame = renderer.render(world)
    cam = renderer.camera
    assert cam.left.is_distorted
    # The stalk's free end A lands where the distorting projection (K, D) puts it.
    hits = 0
    for cl in world.clusters.values():
        uv = cam.left.project_raw(cam.world_to_left_optical(cl.stalk_a[None, :]))[0]
        hits += frame.label_left[round(uv[1]), round(uv[0])] == cl.id
    assert hits >= len(world) - 1
    # Rectifying the raw image (as a driver / perception would) gives the ideal camera's image back.
    ideal = StereoRenderer(camera, opts).render(world)
    mx, my = cv2.initUndistortRectifyMap(cam.left.K, cam.left.D, cam.left.R, cam.left.P[:, :3], (640, 480),
                                         cv2.CV_32FC1)
    back = cv2.remap(frame.left, mx, my, cv2.INTER_LINEAR).astype(float)
    diff = np.abs(back - ideal.left.astype(float))[60:-60, 80:-80]
    assert diff.mean() < 6.0
    # And without the rectification they differ visibly (the distortion is real).
    assert np.abs(frame.left.astype(float) - ideal.left.astype(float))[60:-60, 80:-80].mean() > diff.mean() + 2.0


def test_parallel_views_render_exactly_what_one_thread_renders(camera):
    """The right view in a second thread (RenderOptions.parallel_views) changes nothing, noise included."""
    world = generate_batch("mixed", 3, 1)
    small = camera.scaled(640, 480)
    frames = [StereoRenderer(small, RenderOptions(parallel_views=p)).render(world, frame_index=2)
              for p in (False, True)]
    for name in ("left", "right", "label_left", "label_right", "depth_left", "depth_right", "part_left"):
        assert np.array_equal(getattr(frames[0], name), getattr(frames[1], name)), name
    assert frames[0].visible_area_px == frames[1].visible_area_px

"""The whole pipeline on a synthetic stereo pair: everything at one known height."""

from __future__ import annotations

import math

import numpy as np
import pytest
from synthetic_scene import SynthCluster, render

from grasp_fce_perception.factors import FACTOR_NAMES, GripperGeometry, ToolPose
from grasp_fce_perception.pipeline import PerceptionConfig, extract_factors, run_pipeline
from grasp_fce_perception.stereo_camera_model import StereoCameraModel

FX, BASE, CAM_H = 1000.0, 0.09, 0.80
W, H = 640, 400
HEIGHT = 0.05   # every synthetic object lies 50 mm above the belt
DISP = FX * BASE / (CAM_H - HEIGHT)     # 120 px


def _rig() -> StereoCameraModel:
    return StereoCameraModel.from_intrinsics(W, H, FX, FX, W / 2 - 0.5, H / 2 - 0.5, BASE, height_m=CAM_H)


def _pair(clusters: list[SynthCluster]) -> tuple[np.ndarray, np.ndarray]:
    left = render(clusters, size=(W, H))
    d = round(DISP)
    right = np.empty_like(left)
    right[:] = left[:, :1].mean(axis=0, keepdims=True).astype(np.uint8)
    right[:, : W - d] = left[:, d:]
    return left, right


def _cfg() -> PerceptionConfig:
    # synthetic scale: 1.25 px/mm at the belt, berries of 18 px = 14 mm
    return PerceptionConfig(berry_min_diameter_mm=8.0, berry_max_diameter_mm=24.0, min_cluster_area_mm2=600.0,
                            stalk_max_width_mm=9.0)


def _scene() -> list[SynthCluster]:
    return [SynthCluster((260, 200), (70, 45), -30, stalk_length=70),
            SynthCluster((470, 210), (60, 40), 100, stalk_length=60)]


def test_pipeline_measures_clusters_heights_and_stalks():
    clusters = _scene()
    left, right = _pair(clusters)
    g = GripperGeometry()
    tool = ToolPose(0.0, 0.0, 0.3, 0.0)
    res = run_pipeline(left, right, _rig(), g, tool, _cfg())
    obs = res.observations
    assert len(obs) == 2, [r.reason for r in res.rejected]
    rig = _rig()
    for o in obs:
        assert o.depth_source == "stalk"
        assert len(o.values) == len(FACTOR_NAMES)
        assert np.all(np.isfinite(o.values))
        # stalk points at 50 mm above the belt (depth resolution here: 5.6 mm per px of disparity)
        assert o.stalk_a[2] == pytest.approx(HEIGHT, abs=0.004)
        assert o.stalk_b[2] == pytest.approx(HEIGHT, abs=0.004)
        assert o.factor("e23") == pytest.approx(50.0 - g.h / 2, abs=4.0)
        # the synthetic A projects back onto its drawn pixel
        c = min(clusters, key=lambda c: np.linalg.norm(np.array(c.stalk_a) - o.stalk_a_px))
        assert np.linalg.norm(rig.project_left(o.stalk_a[None])[0] - np.array(c.stalk_a)) < 4.0
        # direction: unit vector, horizontal
        d = np.array([o.factor("x210"), o.factor("y210"), o.factor("z210")])
        assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-9)
        assert abs(d[2]) < 0.1
        # e211 from the tool pose to the grasp point, mm
        assert o.factor("x211") == pytest.approx(-o.grasp_point[0] * 1000.0, abs=1e-6)
        assert o.factor("z211") == pytest.approx((0.3 - o.grasp_point[2]) * 1000.0, abs=1e-6)
        assert o.factor("e28") in (1.0, 2.0)
        assert 40.0 < o.factor("e24") <= 100.0
        assert o.berry_count > 15
        assert o.factor("e26") == pytest.approx(o.berry_count * 7.5)
        assert -math.pi / 2 < o.grasp_yaw <= math.pi / 2


def test_pipeline_stalk_length_in_mm():
    clusters = [SynthCluster((300, 200), (70, 45), 0, stalk_length=80)]
    left, right = _pair(clusters)
    (o,) = extract_factors(left, right, _rig(), GripperGeometry(), ToolPose(), _cfg())
    # visible stalk: from the body edge (about a + r - 0.9 a past the drawn B) to A
    px_per_mm = FX / ((CAM_H - HEIGHT) * 1000.0)
    visible_px = 80 - (0.1 * 70 + 9.0)
    assert o.factor("e29") == pytest.approx(visible_px / px_per_mm, rel=0.2)
    assert o.factor("e28") == 1.0        # > 40 mm, no node
    assert o.factor("x210") == pytest.approx(1.0, abs=0.02)   # stalk points +u = +world x


def test_pipeline_rejects_size_mismatches():
    left, right = _pair(_scene())
    with pytest.raises(ValueError, match="sizes differ"):
        run_pipeline(left, right[:, :-2], _rig(), GripperGeometry(), ToolPose(), _cfg())
    with pytest.raises(ValueError, match="camera info"):
        run_pipeline(left[:-2], right[:-2], _rig(), GripperGeometry(), ToolPose(), _cfg())


def test_pipeline_on_empty_belt_finds_nothing():
    left, right = _pair([])
    res = run_pipeline(left, right, _rig(), GripperGeometry(), ToolPose(), _cfg())
    assert res.observations == [] and res.rejected == []


def test_a_cluster_with_a_stalk_but_no_accepted_berry_is_published():
    """Issue 10 item 5: no berry passes the size test -> e25 is defined (the body as one berry at the mean
    distance of its pixels from the centroid), not a NaN that drops a cluster whose stalk is usable."""
    from grasp_fce_perception.pipeline import e25_of_region

    left, right = _pair(_scene())
    cfg = _cfg()
    cfg.berry_min_diameter_mm, cfg.berry_max_diameter_mm = 200.0, 250.0    # larger than the clusters
    res = run_pipeline(left, right, _rig(), GripperGeometry(), ToolPose(0.0, 0.0, 0.3, 0.0), cfg)
    assert len(res.observations) == 2, [r.reason for r in res.rejected]
    for o in res.observations:
        assert o.berry_count == 0 and o.factor("e26") == 0.0
        assert np.isfinite(o.factor("e25")) and o.factor("e25") > 10.0
    # the defined value: mean pixel distance from the centroid; with berries, Eq 24 itself
    body = np.zeros((5, 5), bool)
    body[2, 0] = body[2, 4] = True
    assert e25_of_region(np.empty((0, 2)), np.array([2.0, 2.0]), body, (0, 0)) == pytest.approx(2.0)
    assert e25_of_region(np.array([[0.0, 2.0], [4.0, 2.0]]), np.array([2.0, 2.0]), body, (0, 0)) == \
        pytest.approx((2.0 + 2.0) / 4)


def test_a_stalk_matched_far_above_the_surface_round_it_is_implausible():
    """stereo.stalk_max_above_surface_mm: a stalk end above the highest SGBM height within 15 mm of the
    stalk plus the allowance is a mismatch along the epipolar line (the body's depth is used then)."""
    from grasp_fce_perception.pipeline import _plausible_stalk, surface_top_mm
    from grasp_fce_perception.stalk_detection import StalkObservation

    rig = _rig()
    px = np.array([[300, 200], [310, 200], [320, 200]], np.int32)
    st = StalkObservation(p_a=np.array([320.0, 200.0]), p_b=np.array([300.0, 200.0]), p_b1=np.array([300.0, 198.0]),
                          p_b2=np.array([300.0, 202.0]), direction=np.array([1.0, 0.0]), width_px=4.0,
                          has_node=False, branch_ends=[], pixels=px, body_mask=np.zeros((4, 4), bool))
    heights = np.full((H, W), np.nan, np.float32)
    heights[190:210, 290:330] = 30.0
    heights[205, 325] = 40.0                       # the highest point inside the window
    heights[100, 100] = 300.0                      # far away: not in the window
    assert surface_top_mm(heights, st, 10) == 40.0
    assert surface_top_mm(None, st, 10) == math.inf
    assert surface_top_mm(np.full((H, W), np.nan, np.float32), st, 10) == math.inf
    d = FX * BASE / (CAM_H - HEIGHT)               # both ends matched at 50 mm
    assert _plausible_stalk(rig, st, d, d, 450.0, 1.25)
    assert _plausible_stalk(rig, st, d, d, 450.0, 1.25, top_mm=40.0 + 25.0)
    assert not _plausible_stalk(rig, st, d, d, 450.0, 1.25, top_mm=20.0 + 25.0)


def test_a_cut_remakes_only_its_two_pieces_and_a_speck_of_another_label_stays_out():
    """The overlying split's cut (pipeline._cut_pieces): the two pieces come from the cut region's box alone.
    Made from the whole label image, region 2 below would take in its speck outside the clusters' box, and a
    stalk measured on the published region 2 would no longer fit its mask (a crash in detect_berries)."""
    from grasp_fce_perception.cluster_segmentation import regions_from_labels
    from grasp_fce_perception.pipeline import _cut_pieces

    labels = np.zeros((100, 200), np.int32)
    labels[10:40, 10:60] = 1
    labels[10:40, 70:120] = 2
    labels[90:95, 190:195] = 2                       # a speck of label 2 outside the clusters' box
    box = (10, 10, 110, 30)
    published = {r.label: r for r in regions_from_labels(labels, box)}
    assert published[2].h == 30
    assert {r.label: r.h for r in regions_from_labels(labels)}[2] == 85      # what the whole image would give
    labels[10:40, 35:60] = 3                         # the cut gives the right half of region 1 the label 3
    r1, r3 = _cut_pieces(labels, published[1], 3)
    assert (r1.x, r1.y, r1.w, r1.h) == (10, 10, 25, 30) and r1.mask.all()
    assert (r3.x, r3.y, r3.w, r3.h) == (35, 10, 25, 30) and r3.area_px == 750
    labels[10:40, 35:60] = 1
    assert _cut_pieces(labels, published[1], 3)[1] is None       # an empty piece

"""Image stages alone, on synthetic images with known answers (no ROS)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from synthetic_scene import BROWN_STALK, SynthCluster, render

from grasp_fce_perception import stalk_detection
from grasp_fce_perception.berry_detection import BerryConfig, detect_berries
from grasp_fce_perception.cluster_segmentation import (
    SegmentationConfig,
    disc_max_filter,
    fill_holes,
    flood_from_markers,
    merge_small_parts,
    segment_clusters,
    segmentation_from_labels,
    split_region,
)
from grasp_fce_perception.image_channels import check_rgb, grey_channel, q_channel, saturation_channel
from grasp_fce_perception.stalk_detection import detect_stalk, stalk_candidates, stalk_feet


def _three() -> tuple[list[SynthCluster], np.ndarray, np.ndarray]:
    cs = [SynthCluster((150, 180), (70, 45), -30), SynthCluster((330, 170), (60, 40), 100, stalk_rgb=BROWN_STALK),
          SynthCluster((225, 275), (60, 40), 10)]
    labels = np.zeros((360, 480), np.int32)
    img = render(cs, labels_out=labels)
    return cs, img, labels


def test_q_channel_maps_yiq_q_linearly_to_0_255():
    rgb = np.zeros((8, 8, 3), np.uint8)
    rgb[0, 0] = (0, 255, 0)        # most negative Q
    rgb[0, 1] = (255, 0, 255)      # most positive Q
    rgb[0, 2] = (128, 128, 128)    # neutral
    rgb[0, 3] = (80, 130, 40)      # green stalk
    rgb[0, 4] = (120, 85, 45)      # brown stalk
    q = q_channel(rgb)
    assert q[0, 0] == pytest.approx(0.0, abs=1e-3)
    assert q[0, 1] == pytest.approx(127.5 * (1 + 0.523 / 0.523), abs=1e-2)
    assert q[0, 2] == pytest.approx(127.5, abs=1e-3)
    expected_green = 127.5 * (1 + (0.211 * 80 - 0.523 * 130 + 0.312 * 40) / (0.523 * 255))
    assert q[0, 3] == pytest.approx(expected_green, abs=1e-3)
    assert q[0, 3] < q[0, 4] < 127.5 + 1e-6 or q[0, 3] < q[0, 4]   # browner stalk -> higher Q


def test_saturation_is_zero_on_grey_and_high_on_berries():
    rgb = np.zeros((8, 8, 3), np.uint8)
    rgb[:4] = (90, 90, 90)
    rgb[4:] = (196, 206, 96)
    s = saturation_channel(rgb)
    assert s[:4].max() == 0
    assert s[4:].min() > 100
    assert grey_channel(rgb).shape == (8, 8)


@pytest.mark.parametrize("bad", [np.zeros((10, 10), np.uint8), np.zeros((10, 10, 3), np.float32),
                                 np.zeros((4, 4, 3), np.uint8), [1, 2, 3]])
def test_check_rgb_names_the_problem(bad):
    with pytest.raises(ValueError, match="left"):
        check_rgb(bad, "left")


def test_fill_holes_fills_small_pockets_and_keeps_large_ones():
    m = np.zeros((100, 100), bool)
    m[10:90, 10:90] = True
    m[20:24, 20:24] = False       # 16 px highlight
    m[40:70, 40:70] = False       # 900 px pocket
    out = fill_holes(m, max_area_px=100)
    assert out[20:24, 20:24].all()
    assert not out[45:65, 45:65].any()
    assert fill_holes(m)[45:65, 45:65].all()


def test_split_region_cuts_two_overlapping_discs_at_the_neck():
    m = np.zeros((200, 300), np.uint8)
    cv2.circle(m, (100, 100), 60, 1, -1)
    cv2.circle(m, (200, 100), 60, 1, -1)
    lab = split_region(m.astype(bool), SegmentationConfig(split_min_distance_px=25, split_min_peak_px=10))
    assert lab.max() == 2
    left, right = lab[100, 60], lab[100, 240]
    assert left != right and left > 0 and right > 0
    # the cut is at the neck, x = 150 +- 3
    row = lab[100, 90:210]
    cut = 90 + int(np.argmax(row != left))
    assert abs(cut - 150) <= 3
    one = np.zeros((200, 300), np.uint8)
    cv2.ellipse(one, (150, 100), (110, 60), 0, 0, 360, 1, -1)
    assert split_region(one.astype(bool), SegmentationConfig(split_min_distance_px=25)).max() == 1


def test_merge_small_parts_gives_a_small_piece_to_its_neighbour_and_keeps_large_ones():
    mask = np.zeros((100, 200), bool)
    mask[20:80, 10:90] = True          # part 1: 4,800 px
    mask[20:80, 90:170] = True         # part 2: 4,800 px
    mask[45:55, 170:190] = True        # part 3: 200 px, touching part 2 only
    parts = np.zeros(mask.shape, np.int32)
    parts[:, :90] = 1
    parts[:, 90:170] = 2
    parts[:, 170:] = 3
    parts[~mask] = 0
    out = merge_small_parts(parts, mask, min_px=1000)
    assert set(np.unique(out)) == {0, 1, 2}
    assert (out[45:55, 170:190] == 2).all()            # the leftover joined the part it touches
    assert ((out > 0) == mask).all()                   # no pixel of the region became belt
    assert (out[parts == 1] == 1).all()                # large parts untouched
    # all parts small: nothing to merge into, the split is returned as it was (the caller keeps the region
    # whole if it is large enough: label_fill.pieces_to_keep)
    assert (merge_small_parts(parts, mask, min_px=10_000) == parts).all()
    assert (merge_small_parts(parts, mask, min_px=100) == parts).all()   # nothing small


def test_segmentation_keeps_a_split_leftover_only_with_merge_split_leftovers():
    m = np.zeros((360, 520), np.uint8)
    cv2.circle(m, (160, 180), 70, 1, -1)
    cv2.circle(m, (300, 180), 70, 1, -1)
    cv2.circle(m, (398, 180), 28, 1, -1)           # a lobe of ~2,460 px behind a neck: its own split piece
    img = np.full((360, 520, 3), 128, np.uint8)
    img[m > 0] = (150, 40, 160)
    kept = segment_clusters(img, SegmentationConfig(min_cluster_area_px=3000))
    dropped = segment_clusters(img, SegmentationConfig(min_cluster_area_px=3000, merge_split_leftovers=False))
    covered = [sum(r.full_mask(m.shape).sum() for r in res.regions) / m.sum() for res in (kept, dropped)]
    assert len(kept.regions) == len(dropped.regions) == 2
    assert covered[0] > 0.99               # the lobe joined the disc it hangs on
    assert covered[1] < 0.95               # without the merge it became belt


def _three_disc_chain() -> np.ndarray:
    """A lone elongated cluster: three overlapping discs of 22 px in a row, cut at their necks (~1,300 px each)."""
    m = np.zeros((120, 260), np.uint8)
    for u in (60, 96, 132):
        cv2.circle(m, (u, 60), 22, 1, -1)
    return m


@pytest.mark.parametrize("merge", [True, False])
def test_a_region_split_into_pieces_all_too_small_is_kept_whole(merge):
    """pieces_to_keep: a component large enough for a cluster whose split pieces are all smaller than a
    cluster is kept whole (one region, every pixel), with or without merge_split_leftovers; before, every
    piece was dropped and the cluster was never seen (docs/perception.md, "Eighteenth round")."""
    m = _three_disc_chain()
    cfg = SegmentationConfig(min_cluster_area_px=3000, split_min_distance_px=25, split_min_peak_px=10,
                             merge_split_leftovers=merge)
    assert split_region(m.astype(bool), cfg).max() == 3 and m.sum() > 3000
    img = np.full((120, 260, 3), 128, np.uint8)
    img[m > 0] = (150, 40, 160)
    res = segment_clusters(img, cfg)
    assert len(res.regions) == 1
    assert (res.labels > 0).sum() >= 0.99 * m.sum()
    # a component too small as a whole is still dropped
    assert segment_clusters(img, replace(cfg, min_cluster_area_px=2 * int(m.sum()))).regions == []


def test_pieces_to_keep_keeps_large_pieces_or_else_the_whole_region():
    from grasp_fce_perception.label_fill import pieces_to_keep

    mask = np.zeros((60, 200), bool)
    mask[10:50, 10:190] = True                          # 7,200 px
    parts = np.zeros(mask.shape, np.int32)
    parts[10:50, 10:100], parts[10:50, 100:170], parts[10:50, 170:190] = 1, 2, 3   # 3,600 / 2,800 / 800
    assert [int(p.sum()) for p in pieces_to_keep(parts, mask, 2000)] == [3600, 2800]
    assert [int(p.sum()) for p in pieces_to_keep(parts, mask, 3000)] == [3600]
    (whole,) = pieces_to_keep(parts, mask, 5000)        # no piece large enough, the region is
    assert (whole == mask).all()
    assert pieces_to_keep(parts, mask, 8000) == []       # the region itself too small


def test_segmentation_finds_each_cluster_with_its_area():
    _, img, labels = _three()
    res = segment_clusters(img, SegmentationConfig(min_cluster_area_px=800))
    assert len(res.regions) == 3
    for k in range(1, 4):
        truth = labels == k
        # the region that overlaps this cluster most
        best = max(res.regions, key=lambda r: (r.full_mask(labels.shape) & truth).sum())
        got = best.full_mask(labels.shape)
        iou = (got & truth).sum() / (got | truth).sum()
        assert iou > 0.85, f"cluster {k}: IoU {iou:.2f}"


def test_segmentation_rejects_bad_settings():
    with pytest.raises(ValueError, match="median_ksize"):
        SegmentationConfig(median_ksize=4).validate()
    with pytest.raises(ValueError, match="threshold"):
        SegmentationConfig(threshold="magic").validate()


@pytest.mark.parametrize("threshold", ["otsu", "local", "fixed"])
def test_segmentation_threshold_options_agree_on_count(threshold):
    _, img, _ = _three()
    res = segment_clusters(img, SegmentationConfig(threshold=threshold, min_cluster_area_px=800))
    assert len(res.regions) == 3


def test_stalk_end_points_without_node():
    cs = [SynthCluster((200, 180), (70, 45), -30, stalk_length=70)]
    img = render(cs)
    res = segment_clusters(img, SegmentationConfig(min_cluster_area_px=800))
    (region,) = res.regions
    st = detect_stalk(region.mask, (region.x, region.y))
    assert st is not None and not st.has_node
    assert np.linalg.norm(st.p_a - np.array(cs[0].stalk_a)) < 3.0
    # B: where the stalk leaves the body (the drawn B is 0.9 a inside the envelope, under the berries)
    true_dir = np.array(cs[0].stalk_a) - np.array(cs[0].stalk_b)
    true_dir /= np.linalg.norm(true_dir)
    assert abs(float(st.direction @ true_dir)) > 0.995
    # the body ends about one berry radius beyond the drawn B: p_b lies on the stalk there
    rel = st.p_b - np.array(cs[0].stalk_b)
    assert abs(rel @ np.array([-true_dir[1], true_dir[0]])) < 2.0
    assert 0.0 < rel @ true_dir < 0.1 * 70 + 2 * 9.0 + 3.0
    assert 3.0 < st.width_px < 10.0


@pytest.mark.parametrize("arms_reach_body", [False, True])
def test_stalk_with_node_finds_the_branch_point(arms_reach_body):
    """A node's arms both enter the body, so the crossing rule (`node_arms_reach_body`) keeps it a node."""
    from grasp_fce_perception.stalk_detection import StalkConfig

    cs = [SynthCluster((170, 190), (70, 45), -30, node_length=40, stalk_length=40),
          SynthCluster((380, 170), (60, 40), 100, node_length=30)]
    img = render(cs)
    res = segment_clusters(img, SegmentationConfig(min_cluster_area_px=800, max_hole_area_px=120))
    assert len(res.regions) == 2
    for c in cs:
        region = min(res.regions, key=lambda r: np.linalg.norm(r.contour.mean(0) - np.array(c.centre)))
        st = detect_stalk(region.mask, (region.x, region.y), StalkConfig(node_arms_reach_body=arms_reach_body))
        assert st is not None and st.has_node
        assert np.linalg.norm(st.p_b - np.array(c.stalk_b)) < 15.0   # arms partly under the berries
        assert np.linalg.norm(st.p_a - np.array(c.stalk_a)) < 4.0
        assert len(st.branch_ends) == 2


def test_a_stalk_whose_far_end_touches_another_region_is_not_taken():
    """A stalk's A is a free end: a candidate ending at another region (a stalk cut there, or a sliver
    between two regions) is not the stalk; the region's other, free candidate is taken instead."""
    cs = [SynthCluster((200, 180), (70, 45), -30, stalk_length=70)]
    img = render(cs)
    res = segment_clusters(img, SegmentationConfig(min_cluster_area_px=800))
    (region,) = res.regions
    free = detect_stalk(region.mask, (region.x, region.y))
    assert free is not None
    # another region begins just past the stalk's tip: the only candidate is blocked
    blocked = np.zeros(region.mask.shape, bool)
    tu, tv = (round(float(c)) for c in free.p_a - np.array([region.x, region.y]))
    blocked[max(tv - 4, 0):tv + 5, max(tu - 4, 0):tu + 5] = True
    assert detect_stalk(region.mask, (region.x, region.y), blocked=blocked) is None
    # a second, shorter appendage with a free end (a thin strip off the body): that one is taken
    mask = region.mask.copy()
    vs, us = np.nonzero(mask)
    v0, u0 = int(vs.max()) - 12, int(us[vs == vs.max()].mean())
    mask[v0:v0 + 12, max(u0 - 2, 0):u0 + 3] = True
    mask = np.pad(mask, ((0, 30), (0, 0)))
    mask[v0 + 12:v0 + 40, max(u0 - 2, 0):u0 + 3] = True
    blocked = np.pad(blocked, ((0, 30), (0, 0)))
    other = detect_stalk(mask, (region.x, region.y), blocked=blocked)
    assert other is not None and np.linalg.norm(other.p_a - free.p_a) > 20.0
    assert other.p_a[1] > free.p_b[1]      # the strip's end, below the body


def test_the_stalk_stages_share_one_memoised_answer_per_mask_and_a_changed_mask_gets_its_own():
    """Stalk feet, candidates and the stalk ask for the same region's thin parts; the answer is memoised
    on the mask's bytes, read-only, and a mask that differs by one pixel or another setting is recomputed."""
    cs = [SynthCluster((200, 180), (70, 45), -30, stalk_length=70)]
    res = segment_clusters(render(cs), SegmentationConfig(min_cluster_area_px=800))
    (region,) = res.regions
    stalk_detection._THIN_PARTS_CACHE.clear()
    st = detect_stalk(region.mask, (region.x, region.y))
    assert st is not None and len(stalk_detection._THIN_PARTS_CACHE) == 1
    (found,) = stalk_detection._THIN_PARTS_CACHE.values()
    body, dist_body, cands = found
    assert not body.flags.writeable and not dist_body.flags.writeable
    assert all(not a.flags.writeable for c in cands for a in c[1:])
    (cand,) = stalk_candidates(region.mask)
    (foot,) = stalk_feet(region.mask)
    assert len(stalk_detection._THIN_PARTS_CACHE) == 1           # both answered from the memo
    assert np.linalg.norm(cand.foot - foot) < 1e-9
    # the answer equals a fresh computation
    stalk_detection._THIN_PARTS_CACHE.clear()
    again = detect_stalk(region.mask, (region.x, region.y))
    assert np.array_equal(again.p_a, st.p_a) and np.array_equal(again.p_b, st.p_b)
    # one pixel off the stalk's tip: a new entry, and a shorter stalk
    tip = np.round(st.p_a - np.array([region.x, region.y])).astype(int)
    cut = region.mask.copy()
    cut[max(tip[1] - 3, 0):tip[1] + 4, max(tip[0] - 3, 0):tip[0] + 4] = False
    shorter = detect_stalk(cut, (region.x, region.y))
    assert len(stalk_detection._THIN_PARTS_CACHE) == 2
    assert shorter is not None and shorter.length_px < st.length_px - 1.0
    # another opening disc on the same mask: a new entry
    detect_stalk(region.mask, (region.x, region.y), replace(stalk_detection.StalkConfig(), max_width_px=16.0))
    assert len(stalk_detection._THIN_PARTS_CACHE) == 3
    # bounded: the oldest answers leave first
    size = stalk_detection._THIN_PARTS_CACHE_SIZE
    for k in range(size + 5):
        m = np.zeros((40, 40 + k), bool)
        m[10:30, 10:30] = True
        stalk_feet(m)
    assert len(stalk_detection._THIN_PARTS_CACHE) == size


def test_no_stalk_returns_none():
    img = render([SynthCluster((200, 180), (70, 45), 0, stalk_length=0.0, stalk_width=1)])
    res = segment_clusters(img, SegmentationConfig(min_cluster_area_px=800))
    (region,) = res.regions
    assert detect_stalk(region.mask, (region.x, region.y)) is None


def test_berries_centres_and_count_on_separated_berries():
    rng = np.random.default_rng(3)
    img = np.full((200, 260, 3), 70, np.uint8)
    from synthetic_scene import _draw_berry
    centres = [(40.0 + 26 * i, 50.0 + 30 * j) for i in range(8) for j in range(4)]
    for u, v in centres:
        _draw_berry(img, u, v, 10.0, rng)
    body = saturation_channel(img) > 60
    body = fill_holes(body)
    fits = detect_berries(grey_channel(img), body, (0, 0), BerryConfig(min_diameter_px=14, max_diameter_px=34))
    assert len(fits) == len(centres)
    got = np.array([f.centre for f in fits])
    for c in centres:
        assert np.linalg.norm(got - np.array(c), axis=1).min() < 2.0
    for f in fits:
        assert 17.0 < f.axes[0] < 28.0


def test_berry_count_on_packed_cluster_is_close():
    cs = [SynthCluster((200, 180), (70, 45), 0)]
    img = render(cs)
    res = segment_clusters(img, SegmentationConfig(min_cluster_area_px=800))
    (region,) = res.regions
    st = detect_stalk(region.mask, (region.x, region.y))
    crop = grey_channel(img)[region.y:region.y + region.h, region.x:region.x + region.w]
    fits = detect_berries(crop, st.body_mask, (region.x, region.y), BerryConfig(12, 30))
    n = len(cs[0].berries)
    assert abs(len(fits) - n) <= 0.25 * n


def test_a_stalk_no_darker_than_shadowed_berries_passes_by_its_colour():
    """The darkness test drops berry slivers (berry coloured, not darker); in a shadowed cluster the
    berries are dark too and a peduncle may be less than `min_darkening` darker. With the (r, g)
    chromaticity beside L, a candidate of another colour passes (`min_chroma`); a sliver of the
    berries' own colour still does not."""
    from grasp_fce_perception.stalk_detection import StalkConfig

    mask = np.zeros((200, 260), bool)
    cv2.circle(mask.view(np.uint8), (90, 100), 55, 1, -1)
    mask[97:104, 145:230] = True                       # a thin appendage to the right
    light = (60.0 + 0.5 * np.arange(260)[None, :]) * np.ones((200, 1))  # shadowed berries, median ~105
    light[97:104, 145:230] = 95.0                      # only ~10 below the body's median
    chroma = np.empty((200, 260, 2), np.float32)
    chroma[...] = (0.38, 0.385)                        # berries
    stalk_cfg = StalkConfig(max_width_px=14.0, min_length_px=12.0, min_darkening=20.0, min_chroma=0.02)
    assert detect_stalk(mask, (0, 0), stalk_cfg, light) is None            # L alone: not darker enough
    assert detect_stalk(mask, (0, 0), stalk_cfg, np.dstack([light, chroma])) is None   # berry coloured
    chroma[97:104, 145:230] = (0.37, 0.43)             # peduncle green
    st = detect_stalk(mask, (0, 0), stalk_cfg, np.dstack([light, chroma]))
    assert st is not None and st.p_a[0] > 220
    off = StalkConfig(max_width_px=14.0, min_length_px=12.0, min_darkening=20.0, min_chroma=0.0)
    assert detect_stalk(mask, (0, 0), off, np.dstack([light, chroma])) is None


def test_a_short_dark_gap_of_the_berries_colour_is_no_stalk_but_a_short_green_stalk_is():
    """`short_reach_px` / `short_min_chroma`: a short appendage (reach 15 px < 28) as dark as a stalk but of
    the berries' own chromaticity (a shadowed gap between berries) is no stalk candidate; one of a stalk's colour
    is. With the rule off, darkness passes the gap; a long dark appendage of the berries' colour passes either way."""
    from grasp_fce_perception.stalk_detection import StalkConfig, stalk_candidates

    def scene(length: int, green: bool) -> tuple[np.ndarray, np.ndarray]:
        mask = np.zeros((200, 260), bool)
        cv2.circle(mask.view(np.uint8), (90, 100), 55, 1, -1)
        mask[97:104, 140:145 + length] = True
        light = (140.0 + 0.2 * np.arange(260)[None, :]) * np.ones((200, 1))   # berries, median ~158
        light[97:104, 140:145 + length] = 90.0            # ~70 darker than the berries: passes min_darkening
        chroma = np.empty((200, 260, 2), np.float32)
        chroma[...] = (0.38, 0.385)
        if green:
            chroma[97:104, 140:145 + length] = (0.37, 0.43)
        return mask, np.dstack([light, chroma])

    on = StalkConfig(max_width_px=14.0, min_length_px=12.0, min_darkening=20.0, min_chroma=0.02,
                     short_reach_px=28.0, short_min_chroma=0.015)
    off = replace(on, short_min_chroma=0.0)
    mask, img = scene(16, green=False)
    assert stalk_candidates(mask, on, img) == []
    assert len(stalk_candidates(mask, off, img)) == 1
    assert len(stalk_candidates(mask, on, img[:, :, 0])) == 1    # L alone (no colour to tell): darkness decides
    assert stalk_candidates(mask, replace(on, min_chroma=0.0), img) == []   # the rule needs no min_chroma
    mask, img = scene(16, green=True)
    assert len(stalk_candidates(mask, on, img)) == 1
    mask, img = scene(60, green=False)
    (long,) = stalk_candidates(mask, on, img)
    assert long.reach_px > 28.0


def test_a_stalk_whose_foot_lies_far_below_the_body_beside_it_dives_under_and_is_not_taken():
    """`max_foot_dive_mm`: a region with two thin arms, the longer one at belt height where it meets a body
    50 mm high (the stalk of a cluster lying beneath, going on under this one), the shorter one 15 mm below the
    body (a cluster's own stalk leaving its rachis). With the rule off the longer is the stalk; at 30 mm it is
    passed over for the shorter; at 60 mm both qualify again; without heights the rule cannot apply."""
    from grasp_fce_perception.stalk_detection import StalkConfig, foot_dive_mm

    mask = np.zeros((220, 360), bool)
    cv2.circle(mask.view(np.uint8), (120, 110), 60, 1, -1)
    mask[106:113, 175:340] = True                        # long arm to the right: reach ~160 px
    mask[160:220, 117:124] = True                        # short arm downwards: reach ~50 px
    heights = np.full(mask.shape, 50.0, np.float32)      # the body's surface
    heights[100:120, 175:345] = 3.0                      # the long arm: on the belt, up to the body's edge
    heights[160:230, 110:130] = 35.0                     # the short arm: 15 mm below the body at its foot
    heights[150:160, 110:130] = np.nan                   # unmatched pixels are left out, not read as 0
    cfg = StalkConfig(max_width_px=14.0, min_length_px=12.0)
    off = detect_stalk(mask, (0, 0), cfg, heights=heights)
    assert off is not None and off.p_a[0] > 320          # the longest reach wins without the rule
    on = detect_stalk(mask, (0, 0), replace(cfg, max_foot_dive_mm=30.0), heights=heights)
    assert on is not None and on.p_a[1] > 200 and abs(on.p_a[0] - 120) < 6
    loose = detect_stalk(mask, (0, 0), replace(cfg, max_foot_dive_mm=60.0), heights=heights)
    assert loose is not None and loose.p_a[0] > 320
    assert detect_stalk(mask, (0, 0), replace(cfg, max_foot_dive_mm=30.0)).p_a[0] > 320
    # the measure itself, on the padded crop as detect_stalk reads it
    pad = int(cfg.max_width_px) + 2
    body, _, cands = stalk_detection._thin_parts(np.pad(mask, pad), cfg)
    h = np.pad(heights, pad, constant_values=np.nan)
    dives = sorted(round(foot_dive_mm(c[2], c[3], body, h, cfg.max_width_px)) for c in cands)
    assert dives == [15, 47]
    assert foot_dive_mm(cands[0][2], cands[0][3], body, np.full_like(h, np.nan), 14.0) == float("-inf")


def test_a_stalk_crossed_by_another_clusters_stalk_has_no_node_there_and_runs_on_to_the_body():
    """`node_arms_reach_body`: a stalk leaving a body to the right, crossed half-way by another cluster's
    stalk whose two ends lie free on the belt. Walking from the free end, the band splits at the crossing:
    without the rule that is a node, and B is put there, 75 px short of the body; with it the crossing's
    arms end free, so they are not this stalk's: no node, B at the body's edge."""
    from grasp_fce_perception.stalk_detection import StalkConfig, _free_arms

    mask = np.zeros((220, 360), np.uint8)
    cv2.circle(mask, (120, 110), 60, 1, -1)
    mask[106:114, 175:340] = 1                                   # the stalk: body edge at x 180, A at x 340
    cv2.line(mask, (230, 40), (290, 180), 1, 7)                  # the other stalk, crossing at x ~260
    mask = mask.astype(bool)
    cfg = StalkConfig(max_width_px=14.0, min_length_px=12.0)
    off = detect_stalk(mask, (0, 0), cfg)
    assert off is not None and off.has_node
    assert abs(off.p_b[0] - 260) < 20                            # B at the crossing
    on = detect_stalk(mask, (0, 0), replace(cfg, node_arms_reach_body=True))
    assert on is not None and not on.has_node and on.branch_ends == []
    assert np.allclose(on.p_a, off.p_a) and abs(on.p_a[0] - 339) < 6 and abs(on.p_a[1] - 110) < 3
    plain = np.zeros(mask.shape, np.uint8)
    cv2.circle(plain, (120, 110), 60, 1, -1)
    plain[106:114, 175:340] = 1
    alone = detect_stalk(plain.astype(bool), (0, 0), cfg)        # the same stalk, nothing crossing it
    assert alone is not None and not alone.has_node and abs(alone.p_b[0] - 183) < 6
    assert np.linalg.norm(on.p_b - alone.p_b) < 5.0                # B where the stalk meets the body (a width)
    # the stalk's pixels stay those from the free end to the crossing (beyond it they may be the other's)
    assert np.array_equal(on.pixels, off.pixels)
    # an arm whose end touches another region is cut there (it may enter a berry of that region), not free:
    # with the lower arm's end next to a neighbour, two arms reach the body or a neighbour, and it is a node
    neighbours = np.zeros(mask.shape, bool)
    neighbours[170:190, 280:300] = True
    cut = detect_stalk(mask, (0, 0), replace(cfg, node_arms_reach_body=True), neighbours=neighbours)
    assert cut is not None and cut.has_node
    assert abs(float(on.direction[1])) < 0.05
    # the arms themselves: of the three beyond the crossing, only the stalk's own reaches the body (the
    # upper crossing arm parts from it a few bands past the split)
    pad = int(cfg.max_width_px) + 2
    _, _, (cand,) = stalk_detection._thin_parts(np.pad(mask, pad), cfg)
    _, comp, pts, db = cand
    tip = int(np.argmax(db))
    iu, iv = pts[:, 0].astype(int), pts[:, 1].astype(int)
    g = stalk_detection.geodesic_steps(comp, (iv[tip], iu[tip]))[iv, iu].astype(float)
    free, n_reach = _free_arms(pts, db, g, 80.0, 8.0, comp.shape, 7.0)
    assert n_reach == 1
    own = (np.abs(iv - pad - 110) <= 4) & (iu - pad < 250)         # the stalk's own run from the crossing to the body
    assert free.sum() > 900 and not (free & own).any()
    assert ((iv[~free] - pad > 102) & (iv[~free] - pad < 118) & (iu[~free] - pad < 250)).sum() > 0.9 * 8 * 65


def test_a_node_arm_cut_short_of_the_body_but_heading_for_it_keeps_the_node():
    """`node_arms_reach_body`: a node whose second arm the segmentation cut 38 px short of the body (on a
    coloured belt a thin arm by the berries can break off) still heads for the body, so it is a node's
    arm and not another stalk's free end; an arm of the same length running across is free."""
    from grasp_fce_perception.stalk_detection import StalkConfig, _heading

    def scene(second_end):
        m = np.zeros((220, 360), np.uint8)
        cv2.circle(m, (120, 110), 60, 1, -1)
        m[106:114, 260:340] = 1                                   # the stalk, free end A at x 340
        cv2.line(m, (262, 110), (176, 86), 1, 7)                  # arm B->D into the body
        cv2.line(m, (262, 110), second_end, 1, 7)                 # the second arm
        return m.astype(bool)

    cfg = StalkConfig(max_width_px=14.0, min_length_px=12.0, node_arms_reach_body=True)
    toward = detect_stalk(scene((215, 135)), (0, 0), cfg)          # heads for the body, stops 38 px short
    assert toward is not None and toward.has_node and abs(toward.p_b[0] - 262) < 15
    across = detect_stalk(scene((255, 172)), (0, 0), cfg)          # runs down, across the body's side
    assert across is not None and not across.has_node
    g = np.arange(50.0)
    assert _heading(80.0 - 0.8 * g, g) < -0.4 < _heading(80.0 - 0.1 * g, g)


def test_disc_max_filter_is_the_max_of_its_five_rectangle_dilations():
    """The chained row / column dilations give exactly the max of the five rectangle dilations."""
    rng = np.random.default_rng(4)
    for radius in (3, 4, 5, 9, 17, 28, 41):
        img = rng.random((int(rng.integers(20, 120)), int(rng.integers(20, 120)))).astype(np.float32)
        ref = None
        for deg in (12.0, 28.0, 45.0, 62.0, 78.0):
            hw = max(round(radius * np.cos(np.radians(deg))), 1)
            hh = max(round(radius * np.sin(np.radians(deg))), 1)
            d = cv2.dilate(img, cv2.getStructuringElement(cv2.MORPH_RECT, (2 * hw + 1, 2 * hh + 1)))
            ref = d if ref is None else np.maximum(ref, d)
        assert np.array_equal(disc_max_filter(img, radius), ref), radius


def test_the_immersion_gives_the_same_labels_on_its_uint8_and_its_float_path() -> None:
    """Up to 255 markers the immersion runs in uint8 (_immerse_uint8); more take the float32 loop
    (label_fill.grow_wide_labels_into). Three overlapping discs flooded from their centres, with
    labels 1..3 and 401..403, must give the same cells, and the neck between two discs must part them."""
    mask = np.zeros((80, 140), np.uint8)
    for cx, r in ((30, 25), (72, 22), (112, 20)):
        cv2.circle(mask, (cx, 40), r, 1, -1)
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
    markers = np.zeros(mask.shape, np.int32)
    markers[40, 30], markers[40, 72], markers[40, 112] = 1, 2, 3
    m = mask.astype(bool)
    small = flood_from_markers(dist, markers, m, levels=24, coarse_above_px=None)
    big = flood_from_markers(dist, np.where(markers > 0, markers + 400, 0), m, levels=24, coarse_above_px=None)
    assert np.array_equal(np.where(big > 0, big - 400, 0), small)
    assert set(np.unique(small[m])) == {1, 2, 3} and (small[~m] == 0).all()
    assert small[40, 10] == 1 and small[40, 60] == 2 and small[40, 125] == 3


def test_a_given_label_image_becomes_the_segmentation_without_its_small_ids():
    """segmentation_from_labels (run_pipeline regions=): ids with fewer pixels than the minimum are
    background, the rest are renumbered 1..k in id order with one region each; bad input is refused."""
    lab = np.zeros((60, 80), np.int32)
    lab[5:25, 5:35] = 7          # 600 px
    lab[30:55, 40:75] = 3        # 875 px
    lab[0:3, 70:73] = 9          # 9 px: a crumb
    seg = segmentation_from_labels(lab, 100)
    assert seg.labels.max() == 2 and (seg.labels[lab == 9] == 0).all()
    assert (seg.labels[lab == 3] == 1).all() and (seg.labels[lab == 7] == 2).all()
    assert [r.label for r in seg.regions] == [1, 2] and [r.area_px for r in seg.regions] == [875.0, 600.0]
    assert (seg.foreground == (seg.labels > 0)).all()
    with pytest.raises(ValueError, match="non-negative integer"):
        segmentation_from_labels(lab.astype(np.float32), 100)
    with pytest.raises(ValueError, match="non-negative integer"):
        segmentation_from_labels(-lab, 100)

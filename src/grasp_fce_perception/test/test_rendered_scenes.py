"""The pipeline on scenes rendered by the simulated world, against the world's ground truth.

Tolerances are the documented accuracy (docs/perception.md) with a margin; the
scenes are batches of the separated-cluster families whose clusters do not touch
(seed 11: stalk_features #1, robot_pose #3), where every cluster is expected to be
found (stacked piles are measured by benchmarks/bench_perception.py).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

render = pytest.importorskip("grasp_fce_robot_sim.world.renderer")
from grasp_fce_common.parameter_file import find_config  # noqa: E402
from grasp_fce_perception.factors import FACTOR_NAMES, GripperGeometry, ToolPose  # noqa: E402
from grasp_fce_perception.pipeline import PerceptionConfig, run_pipeline  # noqa: E402
from grasp_fce_perception.stereo_camera_model import StereoCameraModel  # noqa: E402
from grasp_fce_robot_sim.world.scene_generator import generate_batch  # noqa: E402
from grasp_fce_robot_sim.world.true_factors import cluster_true_factors  # noqa: E402

IDX = {n: i for i, n in enumerate(FACTOR_NAMES)}


@pytest.fixture(scope="module")
def cam() -> StereoCameraModel:
    return StereoCameraModel.load(find_config("camera.yaml", "grasp_fce_perception"))


def _match(res, label):
    out = {}
    for o in res.observations:
        ids, cnt = np.unique(label[res.labels == o.region_label], return_counts=True)
        keep = ids > 0
        if keep.any():
            out[int(ids[keep][np.argmax(cnt[keep])])] = o
    return out


@pytest.mark.slow
@pytest.mark.parametrize(("family", "batch"), [("stalk_features", 1), ("robot_pose", 3)])
def test_rendered_scene_against_ground_truth(cam, family, batch):
    world = generate_batch(family, 11, batch)
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.45, 0.0)
    res = run_pipeline(frame.left, frame.right, cam, gripper, tool)
    found = _match(res, frame.label_left)
    visible = [cid for cid in world.clusters if frame.visible_area_px.get(cid, 0) > 5000]
    assert len(found) >= len(visible) - 1, f"found {sorted(found)} of {visible}"
    a_err, b_err, area_err, errs = [], [], [], {}
    for cid, o in found.items():
        cl = world.clusters[cid]
        truth = cluster_true_factors(world, cid, gripper, cam, frame.visible_area_px[cid],
                                     frame.total_area_px[cid], tool)
        a_err.append(np.linalg.norm(o.stalk_a - cl.stalk_a) * 1000)
        b_err.append(np.linalg.norm(o.stalk_b - cl.stalk_b) * 1000)
        # region area against the label image (pixels of this cluster, stalk included)
        area_err.append(abs(o.visible_area_px / frame.visible_area_px[cid] - 1.0))
        for name in ("e23", "e25", "e27", "z211"):
            errs.setdefault(name, []).append(abs(o.factor(name) - truth[IDX[name]]))
    assert np.median(a_err) < 6.0 and np.median(b_err) < 12.0, (a_err, b_err)
    assert np.median(area_err) < 0.12 and max(area_err) < 0.5, area_err
    # median |error| (max |error|): stalk height mm, compactness px, Q grey, tool height change mm
    limits = {"e23": (6.0, 40.0), "e25": (5.0, 12.0), "e27": (8.0, 15.0), "z211": (6.0, 40.0)}
    for name, (med, worst) in limits.items():
        assert np.median(errs[name]) < med and max(errs[name]) < worst, (name, errs[name])
    e29 = [abs(o.factor("e29") - cluster_true_factors(world, c, gripper, cam, 1, 1, tool)[IDX["e29"]])
           for c, o in found.items()]
    assert np.median(e29) < 15.0


def _own_stalk(res, frame, world) -> set[int]:
    """True clusters found (majority of a published region) with their own stalk (A within 15 mm)."""
    out = set()
    for o in res.observations:
        ids, cnt = np.unique(frame.label_left[res.labels == o.region_label], return_counts=True)
        cnt, ids = cnt[ids > 0], ids[ids > 0]
        if len(ids):
            cid = int(ids[np.argmax(cnt)])
            if np.linalg.norm(o.stalk_a - world.clusters[cid].stalk_a) * 1000 < 15.0:
                out.add(cid)
    return out


@pytest.mark.slow
def test_stalk_darkness_test_gives_a_cluster_back_its_own_stalk(cam):
    """stalk_features #4 (seed 11): cluster 5 has a thin part no darker than its berries that reaches
    further than its stalk; with one stalk per region (stalk.split_regions false) and without the darkness
    test that part is taken as the stalk (docs/perception.md). With the split (the default) the region is cut
    per candidate, so both are published and the test shows nothing; it is pinned off here."""
    world = generate_batch("stalk_features", 11, 4)
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.30, 0.0)
    with_test = _own_stalk(run_pipeline(frame.left, frame.right, cam, gripper, tool,
                                        PerceptionConfig(split_by_stalks=False)), frame, world)
    without = _own_stalk(run_pipeline(frame.left, frame.right, cam, gripper, tool,
                                      PerceptionConfig(stalk_min_darkening=0.0, split_by_stalks=False)), frame, world)
    stalk_visible = {cid for cid in world.clusters
                     if ((frame.label_left == cid) & (frame.part_left == 3)).sum() > 150
                     and (frame.label_left == cid).sum() >= 2000}
    assert stalk_visible <= with_test
    assert 5 in with_test and 5 not in without


@pytest.mark.slow
def test_the_top_of_a_tall_pile_is_inside_the_stereo_range(cam):
    """position_constraints #2 (seed 7): cluster 3 lies on top of a three-layer pile, its stalk foot
    149 mm above the belt (the tallest foot of that seed's five batches; the world stacks at most three
    layers). The default search range (450 mm) matches its own stalk by stereo (B height within 15 mm).
    (Written for a 308-318 mm stalk of seed 11 #1 when the world still stacked up to ten layers.)"""

    world = generate_batch("position_constraints", 7, 2)
    assert world.clusters[3].stalk_b[2] > 0.14
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.30, 0.0)
    res = run_pipeline(frame.left, frame.right, cam, gripper, tool)
    assert 3 in _own_stalk(res, frame, world)
    top = [o for o in res.observations if np.linalg.norm(o.stalk_a - world.clusters[3].stalk_a) < 0.015]
    assert abs(top[0].stalk_b[2] - world.clusters[3].stalk_b[2]) < 0.015
    assert top[0].depth_source == "stalk"


@pytest.mark.slow
def test_stalk_pieces_ending_at_a_neighbour_are_not_published(cam):
    """position_constraints #1 (seed 3): without the free-end rule, regions publish stalk candidates whose
    far end touches another region. With it (`stalk_tip_touch_mm` 3 mm, the default, and no fallback) those
    regions are reported as seen but not graspable, saying why, and no detection carrying its own stalk is
    lost."""
    from grasp_fce_perception.pipeline import PerceptionConfig

    world = generate_batch("position_constraints", 3, 1)
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.30, 0.0)
    # the length rule off in both, so that the counts compare the free-end rule alone (a cut piece is often
    # too short to grasp too)
    with_rule = run_pipeline(frame.left, frame.right, cam, gripper, tool,
                             PerceptionConfig(stalk_tip_touch_mm=3.0, stalk_tip_touch_fallback=False,
                                              stalk_require_holdable_length=False))
    without = run_pipeline(frame.left, frame.right, cam, gripper, tool,
                           PerceptionConfig(stalk_tip_touch_mm=0.0, stalk_require_holdable_length=False))
    cut = [r for r in with_rule.rejected if "ends at a neighbour's region" in r.reason]
    assert cut and all(r.reason.startswith("no stalk visible") for r in cut)
    assert len(with_rule.observations) == len(without.observations) - len(cut)
    assert _own_stalk(without, frame, world) <= _own_stalk(with_rule, frame, world)


@pytest.mark.slow
def test_stalks_lying_over_a_neighbours_berries_are_found(cam):
    """position_constraints #2 (seed 3): clusters 4 and 6 lie on others and carry their stalks over
    those clusters' berries, so no region has them as a thin appendage. The overlying-stalk search
    (colour, straight run, stereo height above the berries beside it) gives them to the stalk-less
    regions at their feet: both are published with their own A (15 mm) and a stalk-matched depth;
    without it neither is, and nothing published with it carries a stalk that is no true stalk."""
    from grasp_fce_perception.pipeline import PerceptionConfig

    world = generate_batch("position_constraints", 3, 2)
    assert world.resting_on(4) and world.resting_on(6) and not world.supported_by_me(6)
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.30, 0.0)
    # with the free-end rule (3 mm) and without its fallback: without the rule (the default) or with the
    # fallback, cut stalks are published by design (test_a_region_left_without_a_stalk_takes_its_cut_candidate);
    # and without the dive rule's fallback, which gives a region no stalk over berries reached its diving one
    with_search = run_pipeline(frame.left, frame.right, cam, gripper, tool,
                               PerceptionConfig(stalk_tip_touch_mm=3.0, stalk_tip_touch_fallback=False,
                                                stalk_foot_dive_fallback=False))
    without = run_pipeline(frame.left, frame.right, cam, gripper, tool,
                           PerceptionConfig(stalk_tip_touch_mm=3.0, overlying_stalks=False,
                                            stalk_tip_touch_fallback=False, stalk_foot_dive_fallback=False))

    def own_a(res):
        return {cid for cid, cl in world.clusters.items()
                if any(np.linalg.norm(o.stalk_a - cl.stalk_a) < 0.015 for o in res.observations)}

    assert {4, 6} <= own_a(with_search)
    assert not {4, 6} & own_a(without)
    assert own_a(without) <= own_a(with_search)
    assert "overlying_stalks" in with_search.timings
    for o in with_search.observations:
        nearest = min(np.linalg.norm(o.stalk_a - cl.stalk_a) for cl in world.clusters.values())
        assert nearest < 0.03, f"region {o.region_label}: A {nearest * 1000:.0f} mm from every true A"


@pytest.mark.slow
def test_a_region_left_without_a_stalk_takes_its_cut_candidate(cam):
    """position_constraints #2 (seed 3), `stalk.tip_touch_fallback` with the free-end rule at 3 mm: every
    region that the rule alone leaves stalk-less ("ends at a neighbour's region") is published with that
    candidate after the overlying-stalk search, and the regions the search reached keep its stalks
    (clusters 4 and 6 with their own A)."""
    from grasp_fce_perception.pipeline import PerceptionConfig

    world = generate_batch("position_constraints", 3, 2)
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.30, 0.0)
    with_fallback = run_pipeline(frame.left, frame.right, cam, gripper, tool, PerceptionConfig(stalk_tip_touch_mm=3.0))
    strict = run_pipeline(frame.left, frame.right, cam, gripper, tool,
                          PerceptionConfig(stalk_tip_touch_mm=3.0, stalk_tip_touch_fallback=False))
    cut = {r.region.label for r in strict.rejected if "ends at a neighbour's region" in r.reason}
    assert cut, "the scene must have regions whose only candidate ends at a neighbour"
    published = {o.region_label for o in with_fallback.observations}
    assert cut <= published
    assert len(with_fallback.observations) == len(strict.observations) + len(cut)
    assert not any("ends at a neighbour's region" in r.reason for r in with_fallback.rejected)
    for cid in (4, 6):
        assert any(np.linalg.norm(o.stalk_a - world.clusters[cid].stalk_a) < 0.015
                   for o in with_fallback.observations), f"cluster {cid} lost its own stalk"


def _stalk_owners(res, frame, world) -> dict[int, int | None]:
    """Each published region's majority true cluster -> the true cluster whose A its stalk's A lies within
    15 mm of (None: no cluster's)."""
    out = {}
    for cid, o in _match(res, frame.label_left).items():
        near = min(world.clusters, key=lambda c: np.linalg.norm(o.stalk_a - world.clusters[c].stalk_a))
        out[cid] = near if np.linalg.norm(o.stalk_a - world.clusters[near].stalk_a) < 0.015 else None
    return out


@pytest.mark.slow
def test_a_stalk_that_dives_under_its_region_is_not_taken_for_the_regions_own(cam):
    """position_constraints #2 (seed 3), `stalk.max_foot_dive_mm`: cluster 1's stalk leaves from under
    cluster 3, whose own stalk is hidden. Without the rule cluster 3's region is published with cluster 1's
    stalk (the robot would lift cluster 1 from under cluster 3); with it (45 mm, the default) the region is
    rejected with the reason, and with `stalk.foot_dive_fallback` (the default since the thirty-first round) it
    takes that stalk again. Cluster 6's region has a longer thin part that dives under it and its own stalk:
    with the rule it is published with its own."""
    world = generate_batch("position_constraints", 3, 2)
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.30, 0.0)
    # the length rule and the free-end rule off, so that only the dive rule differs; the rule first without
    # its fallback
    base = PerceptionConfig(stalk_require_holdable_length=False, stalk_tip_touch_mm=0.0, stalk_foot_dive_fallback=False)
    off = run_pipeline(frame.left, frame.right, cam, gripper, tool, replace(base, stalk_max_foot_dive_mm=0.0))
    on = run_pipeline(frame.left, frame.right, cam, gripper, tool, base)
    fallback = run_pipeline(frame.left, frame.right, cam, gripper, tool, replace(base, stalk_foot_dive_fallback=True))
    assert PerceptionConfig().stalk_max_foot_dive_mm == 45.0
    before, after, back = (_stalk_owners(r, frame, world) for r in (off, on, fallback))
    assert before[3] == 1 and 3 not in after and back[3] == 1
    assert before[6] is None and after[6] == 6 and back[6] == 6
    assert any("dive under it" in r.reason for r in on.rejected)
    assert not any("dive under it" in r.reason for r in fallback.rejected)


@pytest.mark.slow
def test_a_bottom_clusters_own_stalk_taken_for_a_diving_one_is_published_by_the_fallback(cam):
    """mixed #1 (seed 139), why `stalk.foot_dive_fallback` is the default: cluster 3 lies at the bottom (2 rests
    on it, 1 on 2), and the region of its free side holds its own stalk, whose foot the rule measures as
    diving (the body beside it is raised by what lies on 3). Without the fallback that region is rejected and
    cluster 3 is never seen with a stalk; on the line the batch then sorted 1 of its 4 clusters, with the
    fallback all 4 (docs/accuracy.md, "Thirty-first round")."""
    world = generate_batch("mixed", 139, 1)
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.30, 0.0)
    assert PerceptionConfig().stalk_foot_dive_fallback is True
    a3 = np.asarray(world.clusters[3].stalk_a, float)

    def has_own_stalk_of_3(res) -> bool:
        return any(np.linalg.norm(o.stalk_a - a3) < 0.015 for o in res.observations)

    strict = run_pipeline(frame.left, frame.right, cam, gripper, tool, PerceptionConfig(stalk_foot_dive_fallback=False))
    default = run_pipeline(frame.left, frame.right, cam, gripper, tool, PerceptionConfig())
    assert not has_own_stalk_of_3(strict) and any("dive under it" in r.reason for r in strict.rejected)
    assert has_own_stalk_of_3(default) and not any("dive under it" in r.reason for r in default.rejected)


@pytest.mark.slow
def test_a_region_whose_seen_stalk_is_shorter_than_the_jaw_holds_is_seen_but_not_graspable(cam):
    """position_constraints #1 (seed 13), `stalk.require_holdable_length`: without the rule some regions are
    published with a stalk shorter than the jaw must hold (grasp_planner.min_held_stalk_mm, 10 mm), and none of
    them is a cluster's own stalk (its A is no cluster's A). With it they are reported seen but not graspable,
    saying how much was seen, and every cluster found with its own stalk is still found. (Off by default: the
    line sorts less with it.)"""
    world = generate_batch("position_constraints", 13, 1)
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.30, 0.0)
    on = run_pipeline(frame.left, frame.right, cam, gripper, tool, PerceptionConfig(stalk_require_holdable_length=True))
    off = run_pipeline(frame.left, frame.right, cam, gripper, tool, PerceptionConfig())
    need = PerceptionConfig().grasp_planner.min_held_stalk_mm
    assert not PerceptionConfig().stalk_require_holdable_length and need == 10.0
    short = [o for o in off.observations
             if (np.linalg.norm(o.stalk_a - o.stalk_b) + np.linalg.norm(o.stalk_b - o.stalk_e)) * 1000 < need]
    assert short
    true_a = np.array([c.stalk_a for c in world.clusters.values()])
    assert all(np.linalg.norm(true_a - o.stalk_a, axis=1).min() * 1000 > 15.0 for o in short)
    too_short = [r for r in on.rejected if r.reason.startswith("stalk too short to grasp")]
    assert {r.region.label for r in too_short} == {o.region_label for o in short}
    assert all(r.seen_not_graspable and "the jaw must hold 10.0 mm" in r.reason for r in too_short)
    assert len(on.observations) == len(off.observations) - len(short)
    assert _own_stalk(on, frame, world) == _own_stalk(off, frame, world)


@pytest.mark.slow
def test_given_true_regions_are_the_pipelines_regions_and_find_the_piles_stalks(cam):
    """run_pipeline(regions=...): the renderer's true regions replace the segmentation (the benchmarks'
    --true-regions). Every published region is one true cluster's pixels, and on a stacked pile
    (position_constraints #1, seed 3) more clusters are found with their own stalk than with the
    segmentation (28 against 14 of 37 over 4 batches, docs/perception.md "Twenty-fifth round")."""
    world = generate_batch("position_constraints", 3, 1)
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.30, 0.0)
    cfg = PerceptionConfig().without_region_splits()
    assert not (cfg.depth_split.enabled or cfg.split_by_stalks or cfg.overlying_split)
    given = run_pipeline(frame.left, frame.right, cam, gripper, tool, cfg, regions=frame.label_left)
    own = run_pipeline(frame.left, frame.right, cam, gripper, tool)
    for o in given.observations:
        ids = np.unique(frame.label_left[given.labels == o.region_label])
        assert len(ids) == 1 and ids[0] > 0          # exactly one true cluster's pixels
    assert len(_own_stalk(given, frame, world)) > len(_own_stalk(own, frame, world))
    with pytest.raises(ValueError, match="regions"):
        run_pipeline(frame.left, frame.right, cam, gripper, tool, cfg, regions=frame.label_left[:10])


def _matched_at(labels: np.ndarray, truth: np.ndarray, min_iou: float) -> int:
    """True clusters (>= 2000 visible px) that one region of `labels` overlaps at IoU >= min_iou."""
    n = 0
    for cid in np.unique(truth):
        own = truth == cid
        if cid == 0 or own.sum() < 2000:
            continue
        regs, inter = np.unique(labels[own], return_counts=True)
        ious = [c / (own.sum() + (labels == r).sum() - c) for r, c in zip(regs, inter, strict=True) if r > 0]
        n += bool(ious) and max(ious) >= min_iou
    return n


@pytest.mark.slow
def test_the_learned_regions_of_a_stacked_pile_are_whole_clusters_more_often_than_the_classical_ones(cam):
    """The shipped net on a pile it was not trained on (training seeds are 1000+, this is seed 7): its regions
    alone match more of the pile's clusters closely than the classical segmentation with its splits
    (docs/perception.md, "Twenty-sixth round")."""
    world = generate_batch("position_constraints", 7, 4)
    frame = render.StereoRenderer(cam).render(world)
    gripper, tool = GripperGeometry(), ToolPose(0.0, 0.0, 0.45, 0.0)
    classical = run_pipeline(frame.left, frame.right, cam, gripper, tool)
    learned = run_pipeline(frame.left, frame.right, cam, gripper, tool,
                           PerceptionConfig(segmenter="learned", learned_splits=False))
    assert learned.timings.get("learned_regions", 0) > 0
    n_true = _matched_at(frame.label_left, frame.label_left, 1.0)
    n_learned = _matched_at(learned.labels, frame.label_left, 0.75)
    n_classical = _matched_at(classical.labels, frame.label_left, 0.75)
    assert n_true == 8
    # measured: 7 of 8 learned, 4 of 8 classical (the shipped net and segmentation of this commit)
    assert n_learned >= 6 and n_learned > n_classical, (n_learned, n_classical)

"""The perception node's parameters: names, defaults, descriptions, ranges, validation (no rclpy).

One table serves the node (declaration with descriptors, the on-set callback),
the parameter file check (config/perception.yaml) and the docs. Lengths are
mm on the belt plane, as in PerceptionConfig.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from grasp_fce_common.gripper import GRIPPER_PARAMS, gripper_from_parameters
from grasp_fce_common.param_spec import ParamSpec, spec_table
from grasp_fce_common.parameter_file import ParameterFileError, load_yaml, node_parameters
from grasp_fce_perception.cluster_segmentation import SegmentationConfig
from grasp_fce_perception.depth_split import RANGE_MODES, DepthSplitConfig
from grasp_fce_perception.factors import GripperGeometry, ToolPose
from grasp_fce_perception.grasp_planner import PLANNER_PARAMETERS, GraspPlannerConfig
from grasp_fce_perception.learned_regions import THIN_RULES, LearnedRegionsConfig, load_region_net
from grasp_fce_perception.pipeline import PerceptionConfig
from grasp_fce_perception.stereo_depth import StereoMatchConfig

_SEG = SegmentationConfig()
_CFG = PerceptionConfig()
_ST = StereoMatchConfig()
_DS = DepthSplitConfig()
_LR = LearnedRegionsConfig()

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("sync.mode", "exact", "Pairing of left/right images and camera infos: 'exact' stamps, or "
              "'approximate' within sync.slop_s", choices=("exact", "approximate")),
    ParamSpec("sync.slop_s", 0.01, "Largest stamp difference (s) accepted by approximate pairing", 0.0, 1.0),
    ParamSpec("sync.queue_size", 10, "Messages kept per input while waiting for their partners", 1, 100),
    *GRIPPER_PARAMS,
    ParamSpec("camera.world_from_left_optical.translation", [-0.0451, 0.0, 0.80],
              "Left optical frame origin in the world frame (m); CameraInfo does not carry it", length=3),
    ParamSpec("camera.world_from_left_optical.rotation_rpy", [3.141592653589793, 0.0, 0.0],
              "Left optical frame orientation in the world frame (roll, pitch, yaw; rad)", length=3),
    ParamSpec("tool.home_position", [0.0, 0.0, 0.45],
              "Tool pose used for e211 until /robot/state arrives (world, m)", length=3),
    ParamSpec("tool.home_yaw_rad", 0.0, "Tool yaw used for e211 until /robot/state arrives (rad)", -6.3, 6.3),
    ParamSpec("robot.base_height_m", 2.0, "World z of robot_base, to read /robot/state tool positions given "
              "in robot_base", 0.0, 10.0),
    ParamSpec("segmentation.threshold", _SEG.threshold, "S-channel threshold: otsu (global), local (mean "
              "in a block), fixed", choices=("otsu", "local", "fixed")),
    ParamSpec("segmentation.s_threshold", _SEG.s_threshold, "S threshold for 'fixed'; lower bound for "
              "'otsu' and 'local' (0-255)", 0, 255),
    ParamSpec("segmentation.shadow_ratio", _SEG.shadow_ratio, "On a coloured belt: pixels darker (HSV V) than "
              "this share of the belt colour's V are shadow, not cluster", 0.0, 0.99),
    ParamSpec("segmentation.shadow_belt_saturation", _SEG.shadow_belt_saturation, "segmentation.shadow_ratio "
              "applies on a belt whose colour's HSV S (0-1) is at least this, shadow_ratio_pale on a paler one "
              "that is not neutral", 0.0, 1.0),
    ParamSpec("segmentation.shadow_ratio_pale", _SEG.shadow_ratio_pale, "On a pale belt that is not neutral "
              "(HSV S below segmentation.shadow_belt_saturation, e.g. grey): pixels darker than this share of "
              "the belt colour's V are shadow", 0.0, 0.99),
    ParamSpec("segmentation.hysteresis_ratio", _SEG.hysteresis_ratio, "On a coloured belt: pixels scoring above "
              "this share of the threshold are foreground where they connect to pixels above it (thin stalks "
              "that the belt's colour dims; otsu and fixed thresholds); 1 = a single threshold", 0.05, 1.0),
    ParamSpec("segmentation.hysteresis_belt_saturation", _SEG.hysteresis_belt_saturation, "The belt counts as "
              "coloured for segmentation.hysteresis_ratio when its colour's HSV S (0-1) is at least this",
              0.0, 1.0),
    ParamSpec("segmentation.hysteresis_unfiltered", _SEG.hysteresis_unfiltered, "Where the hysteresis applies: "
              "a pixel is weak where its score before the median filter passes the weak level too (keeps stalks "
              "2-3 px wide that the median erases over a coloured belt)"),
    ParamSpec("segmentation.hysteresis_unblurred", _SEG.hysteresis_unblurred, "With "
              "segmentation.hysteresis_unfiltered: the weak level is also read on the score without the pre-blur "
              "(a second score pass over the image on a coloured belt)"),
    ParamSpec("segmentation.min_value", _SEG.min_value, "Pixels darker than this V (0-255) are background: "
              "S is noise in shadows", 0, 255),
    ParamSpec("segmentation.pre_blur_sigma", _SEG.pre_blur_sigma, "Gaussian sigma (px) on RGB before the "
              "S channel", 0.0, 10.0),
    ParamSpec("segmentation.median_ksize", _SEG.median_ksize, "Median filter size on S (odd px)", 1, 31),
    ParamSpec("segmentation.smoothing", _SEG.smoothing, "Edge-preserving smoothing of S: none, coherence "
              "(coherence-enhancing shock filter), bilateral", choices=("none", "coherence", "bilateral")),
    ParamSpec("segmentation.split", _SEG.split, "Split touching clusters: watershed (distance-map necks), "
              "contour (the article's matched segmentation points of the direction-change curve, purified by "
              "ellipse fits), both (segmentation points, then necks), none",
              choices=("watershed", "contour", "both", "none")),
    ParamSpec("segmentation.contour_min_turn_deg", _SEG.contour_min_turn_deg, "contour/both: a segmentation "
              "point turns inwards by at least this over the tangent window (deg)", 1.0, 179.0),
    ParamSpec("segmentation.split_saddle_ratio", _SEG.split_saddle_ratio, "Two cores are separate clusters "
              "when the neck between them is thinner than this fraction", 0.05, 0.99),
    ParamSpec("segmentation.merge_split_leftovers", _SEG.merge_split_leftovers, "A piece of a neck split too "
              "small for a cluster joins its nearest neighbouring piece (false: it becomes belt, and a stalk lying "
              "over it is lost)"),
    ParamSpec("segmentation.method", _CFG.segmenter, "How the foreground becomes cluster regions: classical "
              "(saturation necks, then the height, stalk-seed and overlying-stalk splits) or learned (a small net "
              "predicts each cluster's centre and every pixel's offset to it: learned_regions.py, "
              "docs/perception.md, 'Twenty-sixth round')", choices=("classical", "learned")),
    ParamSpec("segmentation.learned_model", _LR.model, "ONNX file of the learned segmentation ('' = the net shipped "
              "in the package, grasp_fce_perception/models/region_net.onnx)", read_only=True),
    ParamSpec("segmentation.learned_centre_threshold", _LR.centre_threshold, "learned: a peak of the centre map "
              "above this (0-1) is a cluster", 0.01, 0.99),
    ParamSpec("segmentation.learned_centre_spacing_px", _LR.centre_spacing_px, "learned: peaks closer than this "
              "(net input px, a quarter of the image's) are one cluster", 1, 63),
    ParamSpec("segmentation.learned_min_instance_px", _LR.min_instance_px, "learned: a centre gathering fewer net "
              "input px than this is dropped", 1, 10000),
    ParamSpec("segmentation.learned_thin_rule", _LR.thin_rule, "learned: a thin part (stalk) touching two cluster "
              "bodies goes whole to the one most of its offsets point to (vote) or is shared by growth from both "
              "(grow; docs/perception.md, 'Twenty-eighth round')", choices=THIN_RULES),
    ParamSpec("segmentation.learned_splits", _CFG.learned_splits, "learned: the classical height, stalk-seed and "
              "overlying-foot splits still cut the learned regions"),
    ParamSpec("clusters.min_area_mm2", _CFG.min_cluster_area_mm2, "Smaller regions are not clusters (mm^2 "
              "on the belt)", 1.0, 1.0e6),
    ParamSpec("clusters.max_hole_area_mm2", _CFG.max_hole_area_mm2, "Enclosed background pockets up to this "
              "are filled (highlights)", 0.0, 1.0e5),
    ParamSpec("clusters.close_mm", _CFG.close_mm, "Closing across gaps between a cluster's berries (mm)",
              0.0, 50.0),
    ParamSpec("clusters.split_min_distance_mm", _CFG.split_min_distance_mm, "Least spacing of two cluster "
              "cores (mm)", 1.0, 500.0),
    ParamSpec("stalk.max_width_mm", _CFG.stalk_max_width_mm, "Parts thinner than this are stalk, wider are "
              "cluster body (mm)", 1.0, 50.0),
    ParamSpec("stalk.min_length_mm", _CFG.stalk_min_length_mm, "Shorter thin parts are not a stalk (mm)",
              0.5, 200.0),
    ParamSpec("stalk.branch_offset_mm", _CFG.stalk_branch_offset_mm, "Least length of the two arms of a "
              "node (mm)", 0.5, 100.0),
    ParamSpec("stalk.min_darkening", _CFG.stalk_min_darkening, "A stalk candidate must be darker than its "
              "region's berries by this (Lab L, 0-255; peduncles are green to brown, a thin sliver of berries is "
              "not darker); 0 = off", 0.0, 255.0),
    ParamSpec("stalk.min_chroma", _CFG.stalk_min_chroma, "... or a stalk candidate whose (r, g) chromaticity "
              "differs from its region's bright berries' by this passes too (the berries of a shadowed cluster are "
              "dark as well); 0 = darkness only", 0.0, 0.5),
    ParamSpec("stalk.short_reach_mm", _CFG.stalk_short_reach_mm, "A stalk candidate reaching less than this "
              "from its region's body passes by colour alone (stalk.short_min_chroma): a short dark gap or shadow "
              "between berries is as dark as a stalk but of the berries' colour (mm)", 0.0, 200.0),
    ParamSpec("stalk.short_min_chroma", _CFG.stalk_short_min_chroma, "... its (r, g) chromaticity must differ "
              "from the bright berries' by this; 0 = off (darkness passes short candidates too)", 0.0, 0.5),
    ParamSpec("stalk.max_foot_dive_mm", _CFG.stalk_max_foot_dive_mm, "A stalk candidate whose foot lies this "
              "much below the surface of the region's body beside it (stereo heights) goes on under that cluster: "
              "it is the stalk of a cluster beneath, not the region's, and is not taken (mm, 0 = off)", 0.0, 500.0),
    ParamSpec("stalk.foot_dive_fallback", _CFG.stalk_foot_dive_fallback, "... but a region whose every stalk "
              "candidate dives under it takes the longest of them, when no stalk over berries reaches it (a bottom "
              "cluster's own stalk can look diving; the line sorts 2 % more with it over 52 runs and damages 5 % "
              "more; false: fewer false detections on first frames)"),
    ParamSpec("stalk.node_arms_reach_body", _CFG.stalk_node_arms_reach_body, "A stalk splits into two arms at a "
              "node, and both enter the cluster's body; a split one of whose arms ends free (away from the body, "
              "not heading for it, touching no other region) is another cluster's stalk crossing this one: not a "
              "node, and B goes on to the body (false: every split is a node)"),
    ParamSpec("stalk.require_holdable_length", _CFG.stalk_require_holdable_length, "A region whose seen stalk "
              "(A-B, and B-E at a node) is shorter than the jaw must hold (grasp_planner.min_held_stalk_mm) is "
              "reported seen but not graspable, not published: a cut piece of a stalk, a sliver, or a stalk mostly "
              "hidden (false, the default: published, and the planner judges its pose; the line sorts more so)"),
    ParamSpec("stalk.tip_touch_mm", _CFG.stalk_tip_touch_mm, "A stalk candidate whose far end lies this close "
              "to another region is a stalk cut by that region or a sliver between the two, not a free end A: "
              "not taken; with tip_touch_fallback the line sorts more with the rule than without (mm, 0 = off)",
              0.0, 50.0),
    ParamSpec("stalk.tip_touch_fallback", _CFG.stalk_tip_touch_fallback, "... but a region that is left without a "
              "stalk after the search for stalks lying over berries takes its longest such candidate (a stalk "
              "whose free end rests on a neighbour, or a cut one: the closed-loop line sorts more with it)"),
    ParamSpec("stalk.overlying", _CFG.overlying_stalks, "Look for stalks lying over other clusters' berries "
              "(colour, a straight run, stereo height above the berries beside it) and give each to the "
              "stalk-less region at its foot (a cluster lying on top of others)"),
    ParamSpec("stalk.overlying_min_length_mm", _CFG.overlying_min_length_mm, "Least straight run of such a "
              "stalk (mm)", 5.0, 300.0),
    ParamSpec("stalk.overlying_min_rise_mm", _CFG.overlying_min_rise_mm, "Least stereo height of such a stalk "
              "above the median of the berries beside it (mm; a rachis seen between berries lies below them)",
              0.5, 100.0),
    ParamSpec("stalk.overlying_split", _CFG.overlying_split, "When such a stalk's foot enters a region that "
              "already has a stalk (the top cluster merged with the one it lies on), cut that region between the "
              "two feet, one stalk per piece"),
    ParamSpec("stalk.overlying_own_region_min_rise_mm", _CFG.overlying_own_region_min_rise_mm, "Accept such a "
              "stalk also when it lies over the very region its foot enters (the top cluster merged with the one it "
              "lies on) if it rises this far above the berries beside it (mm; 0 = never)", 0.0, 200.0),
    ParamSpec("stalk.split_regions", _CFG.split_by_stalks, "Cut a region with k visible stalks into k "
              "clusters (method: stalk.split_method); on by default: the closed-loop line sorts more with it, see "
              "docs/perception.md"),
    ParamSpec("stalk.split_method", _CFG.stalk_split_method, "With split_regions: seeded (each stalk plus "
              "a seed running stalk.seed_depth_mm into the body grows geodesically, walking around height "
              "jumps) or nearest_foot (straight-line nearest stalk foot)", choices=("seeded", "nearest_foot")),
    ParamSpec("stalk.seed_depth_mm", _CFG.stalk_seed_depth_mm, "seeded split: how far the seed runs past the "
              "stalk foot into the cluster (mm)", 0.0, 300.0),
    ParamSpec("stalk.same_node_mm", _CFG.stalk_same_node_mm, "seeded split: two stalk candidates of a region "
              "whose free ends are closer than this are the two arms of one node, one stalk (mm; 0 = off)",
              0.0, 100.0),
    ParamSpec("stalk.require", _CFG.require_stalk, "Publish only clusters whose stalk was found (the "
              "factors need it)"),
    ParamSpec("berries.min_diameter_mm", _CFG.berry_min_diameter_mm, "Smallest berry ellipse kept (mm)",
              1.0, 100.0),
    ParamSpec("berries.max_diameter_mm", _CFG.berry_max_diameter_mm, "Largest berry ellipse kept (mm)",
              1.0, 200.0),
    ParamSpec("berries.mean_weight_g", _CFG.berry_mean_weight_g, "k_a of Eq 26: mean berry weight (g)",
              0.01, 100.0),
    ParamSpec("stereo.max_height_mm", _CFG.max_height_mm, "Highest stalk point above the belt searched by "
              "stereo (mm)", 1.0, 2000.0),
    ParamSpec("stereo.stalk_max_above_surface_mm", _CFG.stalk_max_above_surface_mm, "A stalk end matched this "
              "far above the highest SGBM height within 15 mm of the stalk is implausible and the body's depth "
              "is used (mm; 0 = no such bound)", 0.0, 500.0),
    ParamSpec("pile_order.min_step_mm", _CFG.pile_order_step_mm, "A published cluster whose stereo height "
              "along the border it shares with another is this much higher lies on it: ClusterFactors.lying_on_it "
              "(mm; 0 = none published; the robot's cycle.pile_order uses it)", 0.0, 500.0),
    ParamSpec("pile_order.band_mm", _CFG.pile_order_band_mm, "The shared border of pile_order: each region's "
              "pixels this close to the other (mm on the belt)", 0.1, 100.0),
    ParamSpec("pile_order.region_step_mm", _CFG.pile_order_region_step_mm, "A cluster higher along the shared "
              "border by less than pile_order.min_step_mm also lies on the other when its whole region's median "
              "height is this much higher (mm; 0 = the border step alone)", 0.0, 500.0),
    ParamSpec("pile_order.shoulder_rise_mm", _CFG.pile_order_shoulder_rise_mm, "A published cluster whose seen "
              "surface within pile_order.shoulder_radius_mm of its stalk foot B (away from the stalk) rises this much "
              "above B counts one more unseen cluster lying on it (ClusterFactors.unpublished_lying_on_it), so that "
              "cycle.pile_order_unpublished tries it after the targets nothing lies on (mm; 0 = off)", 0.0, 500.0),
    ParamSpec("pile_order.shoulder_radius_mm", _CFG.pile_order_shoulder_radius_mm, "The disc round the stalk foot "
              "of pile_order.shoulder_rise_mm (mm on the belt)", 1.0, 200.0),
    ParamSpec("pile_order.stalk_over_share", _CFG.pile_order_stalk_over_share, "A published cluster whose stalk "
              "lies over another published one (that cluster on both sides of the stalk's chord) at this share of "
              "the chord past its foot also lies on it (ClusterFactors.lying_on_it): that pick drops the stalk, and "
              "the world counts its cluster damaged (share 0-1; 0 = off)", 0.0, 1.0),
    ParamSpec("pile_order.stalk_over_min_height_mm", _CFG.pile_order_stalk_over_min_height_mm, "pile_order."
              "stalk_over_share counts the chord only where the stalk stands this high above the belt (a stalk on "
              "the belt in a bay of a cluster is not over it; mm)", 0.0, 500.0),
    ParamSpec("stereo.patch_radius_px", _ST.patch_radius_px, "Half size of the matching patch (px)", 2, 30),
    ParamSpec("stereo.samples", _ST.samples, "Stalk samples matched between A and B", 2, 50),
    ParamSpec("stereo.samples_on_stalk", _CFG.stereo_samples_on_stalk, "Each stalk sample moves to the stalk "
              "pixel nearest its point on the chord B-A (a bent stalk is matched on itself, not on the belt "
              "inside its bend); false: samples on the chord"),
    ParamSpec("stereo.pad_left_edge", _DS.pad_left_edge, "The height map's crops are padded on the left so that "
              "SGBM's unmatched first minDisparity + numDisparities columns (~310 px) miss a pile near the image's "
              "left edge (false: those columns have no height)"),
    ParamSpec("stereo.height_map_range", _DS.range_mode, "The height map's SGBM search range: full (from the belt "
              "up to stereo.max_height_mm) or adaptive (up to the pile's top, found by a pass at half the resolution, "
              "plus stereo.height_map_margin_mm: about 15 % less time for the map, the same heights within 2 mm at "
              "99.6 % of the pixels; the line sorted 1 % fewer over 52 runs, docs/perception.md)",
              choices=RANGE_MODES),
    ParamSpec("stereo.height_map_margin_mm", _DS.range_margin_mm, "adaptive: the height map searches this far "
              "above the pile's top (mm; the coarse pass puts the top 5-20 mm below the highest berry)", 5.0, 500.0),
    ParamSpec("factors.centroid_weights", _CFG.centroid_weights, "f(x, y) of Eq 25: grey, saturation or "
              "uniform", choices=("grey", "saturation", "uniform")),
    ParamSpec("factors.occlusion_line", _CFG.occlusion_line, "Eq 23: line splitting the cluster into halves: "
              "stalk (the fitted stalk line, article) or cluster_axis (stalk foot B to the centroid)",
              choices=("stalk", "cluster_axis")),
    ParamSpec("factors.occlusion_estimate", _CFG.occlusion_estimate, "e24: stereo (share of the outline "
              "that a higher neighbour covers, docs/perception.md 'Occlusion') or halves (the article's Eq 23)",
              choices=("stereo", "halves")),
    ParamSpec("factors.occlusion_ring_mm", _CFG.occlusion_ring_mm, "stereo e24: width of the ring just outside "
              "the cluster that is inspected (mm)", 1.0, 50.0),
    ParamSpec("factors.occlusion_step_mm", _CFG.occlusion_step_mm, "stereo e24: a neighbour this much higher "
              "than the cluster's edge lies on it (mm)", 1.0, 200.0),
    ParamSpec("factors.freshness_statistic", _CFG.freshness_statistic, "Eq 27 over the stalk region: mean "
              "(article) or lit (10th percentile of Q - 127.5: the lit side, less pulled to neutral by shading)",
              choices=("mean", "lit")),
    ParamSpec("belt.model", _CFG.belt_model, "Belt appearance for segmentation: auto (a learned belt model "
              "(service ~/learn_belt), else belt.colour_srgb, else the frame's dominant colour) or neutral (the "
              "article's plain S: a grey belt only)", choices=("auto", "neutral")),
    ParamSpec("belt.colour_srgb", [0.0, 0.0, 0.0], "Known belt colour (sRGB 0-255 as the camera sees it); "
              "0, 0, 0 = not given (learned or estimated)", 0.0, 255.0, length=3),
    ParamSpec("belt.min_share", _CFG.belt_min_share, "auto without a learned model: the frame's dominant "
              "colour is taken as the belt when it covers at least this share of the image", 0.01, 0.99),
    ParamSpec("belt.learn_frames", 5, "Stereo sets of the empty belt the ~/learn_belt service averages", 1, 100),
    ParamSpec("output.grasp_frame_id", "world", "Frame of grasp and stalk points in the published factors"),
    ParamSpec("output.publish_debug_image", True, "Publish the annotated left image on /perception/debug_image"),
    ParamSpec("watchdog.no_image_warn_s", 5.0, "Warn when no stereo set arrived for this long (s)", 0.5, 3600.0),
    # the grasp-pose planner (grasp_planner.py; its table holds defaults, descriptions and ranges)
    *(ParamSpec(f"grasp_planner.{p.name}", p.default, p.description, p.low, p.high, p.choices)
      for p in PLANNER_PARAMETERS),
)

SPECS: dict[str, ParamSpec] = spec_table(PARAMS)


def check_params(values: Mapping[str, Any]) -> list[str]:
    """Reasons why `values` (name -> value) are not acceptable; [] when they are. Unknown names are reported."""
    errors = []
    for name, value in values.items():
        spec = SPECS.get(name)
        if spec is None:
            continue
        err = spec.check(value)
        if err:
            errors.append(err)
    merged = {p.name: p.default for p in PARAMS} | dict(values)
    if not errors:
        if merged["berries.min_diameter_mm"] >= merged["berries.max_diameter_mm"]:
            errors.append("berries.min_diameter_mm must be smaller than berries.max_diameter_mm")
        if merged["segmentation.median_ksize"] % 2 == 0:
            errors.append(f"segmentation.median_ksize must be odd, got {merged['segmentation.median_ksize']}")
    return errors


def perception_config(values: Mapping[str, Any]) -> PerceptionConfig:
    """PerceptionConfig from parameter values (missing names take their defaults)."""
    v = {p.name: p.default for p in PARAMS} | dict(values)
    seg = SegmentationConfig(threshold=v["segmentation.threshold"], s_threshold=int(v["segmentation.s_threshold"]),
                             min_value=int(v["segmentation.min_value"]),
                             pre_blur_sigma=float(v["segmentation.pre_blur_sigma"]),
                             median_ksize=int(v["segmentation.median_ksize"]), smoothing=v["segmentation.smoothing"],
                             split=v["segmentation.split"],
                             contour_min_turn_deg=float(v["segmentation.contour_min_turn_deg"]),
                             split_saddle_ratio=float(v["segmentation.split_saddle_ratio"]),
                             merge_split_leftovers=bool(v["segmentation.merge_split_leftovers"]),
                             shadow_ratio=float(v["segmentation.shadow_ratio"]),
                             shadow_belt_saturation=float(v["segmentation.shadow_belt_saturation"]),
                             shadow_ratio_pale=float(v["segmentation.shadow_ratio_pale"]),
                             hysteresis_ratio=float(v["segmentation.hysteresis_ratio"]),
                             hysteresis_belt_saturation=float(v["segmentation.hysteresis_belt_saturation"]),
                             hysteresis_unfiltered=bool(v["segmentation.hysteresis_unfiltered"]),
                             hysteresis_unblurred=bool(v["segmentation.hysteresis_unblurred"]))
    stereo = StereoMatchConfig(patch_radius_px=int(v["stereo.patch_radius_px"]), samples=int(v["stereo.samples"]))
    learned = LearnedRegionsConfig(model=str(v["segmentation.learned_model"]),
                                   centre_threshold=float(v["segmentation.learned_centre_threshold"]),
                                   centre_spacing_px=int(v["segmentation.learned_centre_spacing_px"]),
                                   min_instance_px=int(v["segmentation.learned_min_instance_px"]),
                                   thin_rule=str(v["segmentation.learned_thin_rule"]))
    cfg = PerceptionConfig(
        segmentation=seg, segmenter=v["segmentation.method"], learned=learned,
        learned_splits=bool(v["segmentation.learned_splits"]), stereo=stereo,
        depth_split=DepthSplitConfig(pad_left_edge=bool(v["stereo.pad_left_edge"]),
                                     range_mode=str(v["stereo.height_map_range"]),
                                     range_margin_mm=float(v["stereo.height_map_margin_mm"])),
        min_cluster_area_mm2=float(v["clusters.min_area_mm2"]),
        max_hole_area_mm2=max(float(v["clusters.max_hole_area_mm2"]), 1e-6),
        close_mm=max(float(v["clusters.close_mm"]), 1e-6),
        split_min_distance_mm=float(v["clusters.split_min_distance_mm"]),
        stalk_max_width_mm=float(v["stalk.max_width_mm"]), stalk_min_length_mm=float(v["stalk.min_length_mm"]),
        stalk_branch_offset_mm=float(v["stalk.branch_offset_mm"]), require_stalk=bool(v["stalk.require"]),
        stalk_min_darkening=float(v["stalk.min_darkening"]),
        stalk_min_chroma=float(v["stalk.min_chroma"]),
        stalk_short_reach_mm=float(v["stalk.short_reach_mm"]),
        stalk_short_min_chroma=float(v["stalk.short_min_chroma"]),
        stalk_max_foot_dive_mm=float(v["stalk.max_foot_dive_mm"]),
        stalk_foot_dive_fallback=bool(v["stalk.foot_dive_fallback"]),
        stalk_node_arms_reach_body=bool(v["stalk.node_arms_reach_body"]),
        stalk_require_holdable_length=bool(v["stalk.require_holdable_length"]),
        stalk_tip_touch_mm=float(v["stalk.tip_touch_mm"]),
        stalk_tip_touch_fallback=bool(v["stalk.tip_touch_fallback"]),
        overlying_stalks=bool(v["stalk.overlying"]),
        overlying_min_length_mm=float(v["stalk.overlying_min_length_mm"]),
        overlying_min_rise_mm=float(v["stalk.overlying_min_rise_mm"]),
        overlying_split=bool(v["stalk.overlying_split"]),
        overlying_own_region_min_rise_mm=float(v["stalk.overlying_own_region_min_rise_mm"]),
        split_by_stalks=bool(v["stalk.split_regions"]), stalk_split_method=v["stalk.split_method"],
        stalk_seed_depth_mm=float(v["stalk.seed_depth_mm"]),
        stalk_same_node_mm=float(v["stalk.same_node_mm"]),
        berry_min_diameter_mm=float(v["berries.min_diameter_mm"]),
        berry_max_diameter_mm=float(v["berries.max_diameter_mm"]),
        berry_mean_weight_g=float(v["berries.mean_weight_g"]), max_height_mm=float(v["stereo.max_height_mm"]),
        stalk_max_above_surface_mm=float(v["stereo.stalk_max_above_surface_mm"]),
        stereo_samples_on_stalk=bool(v["stereo.samples_on_stalk"]),
        pile_order_step_mm=float(v["pile_order.min_step_mm"]), pile_order_band_mm=float(v["pile_order.band_mm"]),
        pile_order_region_step_mm=float(v["pile_order.region_step_mm"]),
        pile_order_shoulder_rise_mm=float(v["pile_order.shoulder_rise_mm"]),
        pile_order_shoulder_radius_mm=float(v["pile_order.shoulder_radius_mm"]),
        pile_order_stalk_over_share=float(v["pile_order.stalk_over_share"]),
        pile_order_stalk_over_min_height_mm=float(v["pile_order.stalk_over_min_height_mm"]),
        centroid_weights=v["factors.centroid_weights"], occlusion_line=v["factors.occlusion_line"],
        occlusion_estimate=v["factors.occlusion_estimate"],
        occlusion_ring_mm=float(v["factors.occlusion_ring_mm"]),
        occlusion_step_mm=float(v["factors.occlusion_step_mm"]),
        freshness_statistic=v["factors.freshness_statistic"],
        grasp_planner=GraspPlannerConfig.from_values(v),
        belt_model=v["belt.model"], belt_min_share=float(v["belt.min_share"]),
        belt_colour_srgb=(tuple(float(c) for c in v["belt.colour_srgb"])
                          if any(float(c) > 0 for c in v["belt.colour_srgb"]) else None),
    )
    cfg.validate()
    if cfg.segmenter == "learned":
        load_region_net(cfg.learned.model)   # a missing or unreadable model is refused here, not at the first frame
    return cfg


def gripper_geometry(values: Mapping[str, Any]) -> GripperGeometry:
    return gripper_from_parameters({p.name: p.default for p in PARAMS} | dict(values))


def home_tool_pose(values: Mapping[str, Any]) -> ToolPose:
    v = {p.name: p.default for p in PARAMS} | dict(values)
    x, y, z = (float(c) for c in v["tool.home_position"])
    return ToolPose(x, y, z, float(v["tool.home_yaw_rad"]))


def load_param_file(path: str | Path, node_name: str = "perception_node", namespace: str = "/") -> dict[str, Any]:
    """Parameters for this node from a ROS parameter file, validated; ValueError naming the problem.

    Sections apply by grasp_fce_common.parameter_file's rule (`/**`, the node's own, in file order);
    names this node does not know are refused in its own sections (a typo would otherwise be ignored).
    """
    path = Path(path)
    try:
        found = node_parameters(load_yaml(path), node_name, namespace, where=str(path))
    except ParameterFileError as exc:
        raise ValueError(str(exc)) from None
    if not found.sections:
        raise ValueError(f"{path}: no '/{node_name}' section")
    unknown = sorted(found.own_names - set(SPECS))
    if unknown:
        raise ValueError(f"{path}: unknown parameter(s) for {node_name}: {', '.join(unknown)}")
    values = {k: v for k, v in found.values.items() if k in SPECS}
    errors = check_params(values)
    if errors:
        raise ValueError(f"{path}: " + "; ".join(errors))
    return values

"""From one rectified stereo pair to per-cluster factors (article section 2.3, Figure 3).

left image -> S channel -> cluster regions -> per region: stalk (p_a, p_b,
node), berries (ellipse fits), Q-channel stalk colour; right image -> stalk
depth along the epipolar lines -> A, B (E) in the world frame -> the 16
factors of Eq 18'-30. Lengths in the configuration are in mm on the belt and
are turned into pixels with the rig's scale at the belt, so one configuration
serves every resolution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from grasp_fce_perception import factors as fx
from grasp_fce_perception.belt_model import BeltModel, estimate_belt_model
from grasp_fce_perception.berry_detection import BerryConfig, BerryFit, detect_berries
from grasp_fce_perception.cluster_segmentation import (
    ClusterRegion,
    SegmentationConfig,
    regions_from_labels,
    segment_clusters,
    segmentation_from_labels,
)
from grasp_fce_perception.depth_split import DepthSplitConfig, height_map, split_by_height
from grasp_fce_perception.grasp_planner import GraspPlannerConfig
from grasp_fce_perception.image_channels import check_rgb, grey_channel, q_grey_from_rgb_values, saturation_channel
from grasp_fce_perception.label_fill import nearest_label_fill, pieces_to_keep
from grasp_fce_perception.learned_regions import LearnedRegionsConfig, learned_regions
from grasp_fce_perception.overlying_stalks import OverlyingConfig, find_overlying_stalks, foot_region, stalk_for_region
from grasp_fce_perception.pile_order import lying_on, shoulder_rise_mm, stalk_over
from grasp_fce_perception.seen_grasp import RegionBerries, plan_seen_grasp, seen_stalk_line, stalk_centreline_px
from grasp_fce_perception.stalk_detection import (
    StalkConfig,
    StalkObservation,
    detect_stalk,
    stalk_feet,
)
from grasp_fce_perception.stalk_split import StalkSplitConfig, split_by_stalk_seeds
from grasp_fce_perception.stereo_camera_model import StereoCameraModel
from grasp_fce_perception.stereo_depth import StereoMatchConfig, match_disparity, stalk_disparities
from grasp_fce_perception.stereo_occlusion import e24_stereo


@dataclass
class PerceptionConfig:
    """Pipeline settings; lengths in mm on the belt plane (converted with the rig's px/mm)."""

    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    segmenter: str = "classical"              # "classical" (saturation, necks, height and stalk splits) |
    #                                           "learned" (learned_regions.py on the classical foreground)
    learned: LearnedRegionsConfig = field(default_factory=LearnedRegionsConfig)
    learned_splits: bool = True               # "learned": the height, stalk-seed and overlying splits still run
    #                                           (the line sorted 514 of 625 with them, 469 without)
    min_cluster_area_mm2: float = 2500.0
    max_hole_area_mm2: float = 60.0           # highlight / inter-berry pockets filled, larger ones kept
    close_mm: float = 6.0                     # closing across the belt seen between a cluster's berries
    split_min_distance_mm: float = 20.0
    split_min_peak_mm: float = 9.0
    stalk_max_width_mm: float = 10.0
    stalk_min_length_mm: float = 8.0
    stalk_branch_offset_mm: float = 8.0
    stalk_min_darkening: float = 20.0         # stalk candidates darker than the berries by this (Lab L); 0 = off
    stalk_min_chroma: float = 0.02            # ... or whose (r, g) chromaticity differs from theirs by this (a
    #                                           shadowed cluster's berries are dark too); 0 = darkness only
    stalk_short_reach_mm: float = 20.0        # a candidate reaching less than this from the body passes by colour
    stalk_short_min_chroma: float = 0.0       # ... alone, differing by this (a short dark gap between berries is
    #                                           of their colour); 0 = off, the default: 0.015 dropped about half
    #                                           of such false candidates on first frames, but the line sorted
    #                                           less (docs/perception.md, "Nineteenth round")
    stalk_max_foot_dive_mm: float = 45.0      # > 0: a candidate whose foot lies this much below the body's surface
    #                                           beside it dives under the cluster (a stalk of a cluster beneath)
    #                                           and is not the region's stalk; 0 = off (docs/perception.md,
    #                                           "Twenty-ninth round": 9 % less damage on the line)
    stalk_foot_dive_fallback: bool = True     # ... but a region whose every candidate dives takes the longest of
    #                                           them (after the search for stalks over berries): the line sorts
    #                                           37 more over 52 runs, damages 9 more ("Thirty-first round")
    stalk_node_arms_reach_body: bool = True   # a node's arms both enter the body: a split whose arm ends free is
    #                                           another cluster's stalk crossing this one, not a node, and the
    #                                           stalk runs on to the body (docs/perception.md, "Thirtieth round")
    stalk_require_holdable_length: bool = False  # true: a region whose seen stalk is shorter than the jaw must
    #                                           hold (grasp_planner.min_held_stalk_mm) is seen but not graspable. On
    #                                           first frames such stalks were cut pieces and slivers, none a cluster's
    #                                           own stalk found; but the line sorts less, as the robot no longer tries
    #                                           them (docs/perception.md, "Thirtieth round")
    stalk_tip_touch_mm: float = 3.0           # > 0: a candidate whose far end lies this close to another region
    #                                           is a cut stalk or a sliver, not a stalk's free end A; 0 = off (off
    #                                           from the sixth to the thirty-first round; on 76 line runs the rule
    #                                           with its fallback sorts 25 more: docs/accuracy.md, "Thirty-second
    #                                           round")
    stalk_tip_touch_fallback: bool = True     # with the rule: a region left without a stalk after the overlying-
    #                                           stalk search takes its longest such candidate (the line sorts more)
    stereo_samples_on_stalk: bool = True      # stalk depth samples on the stalk's own pixels (a bent stalk)
    overlying_stalks: bool = True             # stalks lying over other clusters' berries (overlying_stalks.py)
    overlying_min_length_mm: float = 36.0     # ... a straight run at least this long
    overlying_min_rise_mm: float = 4.5        # ... whose stereo height is this far above the berries beside it
    overlying_split: bool = True              # ... and whose foot enters a region with a stalk: cut that region in two
    overlying_own_region_min_rise_mm: float = 20.0   # ... a run over the very region its foot enters (the top
    #                                                  cluster merged with the one under it) this high; 0 = off
    berry_min_diameter_mm: float = 12.0
    berry_max_diameter_mm: float = 32.0
    berry_mean_weight_g: float = 7.5          # k_a of Eq 26
    max_height_mm: float = 450.0              # highest point searched by stereo (piles reach 320 mm)
    stalk_max_above_surface_mm: float = 25.0  # a stalk end this far above the highest SGBM height round the
    #                                           stalk is implausible (the body's depth is used); 0 = off
    stereo: StereoMatchConfig = field(default_factory=StereoMatchConfig)
    depth_split: DepthSplitConfig = field(default_factory=DepthSplitConfig)
    split_by_stalks: bool = True              # a region with k visible stalks is k clusters (on the line: more sorted)
    stalk_split_method: str = "seeded"        # "seeded" (geodesic growth around height jumps) | "nearest_foot"
    stalk_seed_depth_mm: float = 30.0         # seeded: the seed runs this far past the stalk foot into the body
    stalk_same_node_mm: float = 20.0          # seeded: free ends closer than this are one node's arms (0 = off)
    require_stalk: bool = True                # clusters without a visible stalk cannot be grasped
    centroid_weights: str = "grey"            # Eq 25 f(x, y): "grey" | "saturation" | "uniform"
    freshness_statistic: str = "mean"         # Eq 27: "mean" (article) | "lit" (10th percentile of Q - 127.5)
    occlusion_line: str = "cluster_axis"      # Eq 23 split line: "stalk" (article) | "cluster_axis" (B -> centroid)
    occlusion_estimate: str = "stereo"        # e24: "stereo" (outline share under a higher neighbour,
    #                                           stereo_occlusion.py) | "halves" (the article's Eq 23)
    occlusion_ring_mm: float = 6.0            # "stereo": width of the ring outside the region that is inspected
    occlusion_step_mm: float = 15.0           # "stereo": a neighbour this much higher there lies on the cluster
    grasp_planner: GraspPlannerConfig = field(default_factory=GraspPlannerConfig)   # published grasp pose
    belt_model: str = "auto"                  # "auto": learned / configured belt colour, else estimated per frame;
    #                                           "neutral": the article's plain S (a grey belt)
    belt_colour_srgb: tuple[float, float, float] | None = None   # a known belt colour (wins over the estimate)
    belt_min_share: float = 0.3               # "auto": the frame's dominant colour is the belt when this common
    pile_order_step_mm: float = 5.0           # a published region this much higher along a shared border lies on
    #                                           the other (pile_order.py; 0 = no "lying on it" is published)
    pile_order_band_mm: float = 3.0           # ... the border: each region's pixels this close to the other
    pile_order_region_step_mm: float = 0.0    # ... or higher on the border and its whole region this much higher
    #                                           (median heights; 0 = the border step alone)
    pile_order_shoulder_rise_mm: float = 40.0  # the surface round the stalk foot this much above it counts as one
    #                                           more unseen cluster lying on it (pile_order.shoulder_rise_mm; 0 = off)
    pile_order_shoulder_radius_mm: float = 25.0  # ... within this of the foot
    pile_order_stalk_over_share: float = 0.0  # a published cluster whose stalk lies over another published one at
    #                                           this share of its chord lies on it (pile_order.stalk_over; 0 = off)
    pile_order_stalk_over_min_height_mm: float = 10.0  # ... counting the chord where the stalk is this high

    def without_region_splits(self) -> PerceptionConfig:
        """A copy with the splits that cut regions off (height, stalk seeds, overlying stalk feet): for regions
        that are whole clusters already (the benchmarks' true regions, the learned ones without
        learned_splits)."""
        return replace(self, depth_split=replace(self.depth_split, enabled=False), split_by_stalks=False,
                       overlying_split=False)

    def validate(self) -> None:
        self.segmentation.validate()
        if self.segmenter not in ("classical", "learned"):
            raise ValueError(f"segmenter must be classical|learned, got {self.segmenter!r}")
        self.learned.validate()
        self.stereo.validate()
        self.depth_split.validate()
        for name in ("min_cluster_area_mm2", "max_hole_area_mm2", "close_mm", "split_min_distance_mm",
                     "split_min_peak_mm", "stalk_max_width_mm", "stalk_min_length_mm", "berry_min_diameter_mm",
                     "berry_max_diameter_mm", "berry_mean_weight_g", "max_height_mm"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a positive number, got {v}")
        if self.berry_min_diameter_mm >= self.berry_max_diameter_mm:
            raise ValueError("berry_min_diameter_mm must be smaller than berry_max_diameter_mm")
        for name in ("overlying_min_length_mm", "overlying_min_rise_mm", "pile_order_band_mm",
                     "pile_order_shoulder_radius_mm"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be > 0, got {v}")
        for name in ("overlying_own_region_min_rise_mm", "stalk_max_above_surface_mm", "pile_order_step_mm",
                     "pile_order_region_step_mm", "pile_order_shoulder_rise_mm", "pile_order_stalk_over_min_height_mm"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be >= 0 (0 = off), got {v}")
        for name in ("stereo_samples_on_stalk", "stalk_tip_touch_fallback", "stalk_foot_dive_fallback",
                     "stalk_node_arms_reach_body", "stalk_require_holdable_length"):
            v = getattr(self, name)
            if not isinstance(v, bool):
                raise ValueError(f"{name} must be true or false, got {v!r}")
        if not np.isfinite(self.pile_order_stalk_over_share) or not 0 <= self.pile_order_stalk_over_share <= 1:
            raise ValueError(f"pile_order_stalk_over_share must be in [0, 1] (0 = off), got "
                             f"{self.pile_order_stalk_over_share}")
        if not np.isfinite(self.stalk_tip_touch_mm) or self.stalk_tip_touch_mm < 0:
            raise ValueError(f"stalk_tip_touch_mm must be >= 0, got {self.stalk_tip_touch_mm}")
        if not np.isfinite(self.stalk_max_foot_dive_mm) or self.stalk_max_foot_dive_mm < 0:
            raise ValueError(f"stalk_max_foot_dive_mm must be >= 0, got {self.stalk_max_foot_dive_mm}")
        if not np.isfinite(self.stalk_min_chroma) or not 0 <= self.stalk_min_chroma < 1:
            raise ValueError(f"stalk_min_chroma must be in [0, 1), got {self.stalk_min_chroma}")
        if not np.isfinite(self.stalk_short_reach_mm) or self.stalk_short_reach_mm < 0:
            raise ValueError(f"stalk_short_reach_mm must be >= 0, got {self.stalk_short_reach_mm}")
        if not np.isfinite(self.stalk_short_min_chroma) or not 0 <= self.stalk_short_min_chroma < 1:
            raise ValueError(f"stalk_short_min_chroma must be in [0, 1), got {self.stalk_short_min_chroma}")
        if not np.isfinite(self.stalk_min_darkening) or self.stalk_min_darkening < 0:
            raise ValueError(f"stalk_min_darkening must be >= 0, got {self.stalk_min_darkening}")
        if self.stalk_split_method not in ("seeded", "nearest_foot"):
            raise ValueError(f"stalk_split_method must be seeded|nearest_foot, got {self.stalk_split_method!r}")
        if not np.isfinite(self.stalk_seed_depth_mm) or self.stalk_seed_depth_mm < 0:
            raise ValueError(f"stalk_seed_depth_mm must be >= 0, got {self.stalk_seed_depth_mm}")
        if not np.isfinite(self.stalk_same_node_mm) or self.stalk_same_node_mm < 0:
            raise ValueError(f"stalk_same_node_mm must be >= 0 (0 = off), got {self.stalk_same_node_mm}")
        if self.freshness_statistic not in ("mean", "lit"):
            raise ValueError(f"freshness_statistic must be mean|lit, got {self.freshness_statistic!r}")
        if self.occlusion_estimate not in ("stereo", "halves"):
            raise ValueError(f"occlusion_estimate must be stereo|halves, got {self.occlusion_estimate!r}")
        for name in ("occlusion_ring_mm", "occlusion_step_mm"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) <= 0:
                raise ValueError(f"{name} must be a positive number, got {getattr(self, name)}")
        if self.occlusion_line not in ("stalk", "cluster_axis"):
            raise ValueError(f"occlusion_line must be stalk|cluster_axis, got {self.occlusion_line!r}")
        if self.centroid_weights not in ("grey", "saturation", "uniform"):
            raise ValueError(f"centroid_weights must be grey|saturation|uniform, got {self.centroid_weights!r}")
        if self.belt_model not in ("auto", "neutral"):
            raise ValueError(f"belt_model must be auto|neutral, got {self.belt_model!r}")
        if self.belt_colour_srgb is not None:
            BeltModel(rgb=self.belt_colour_srgb, source="parameter")
        if not 0.0 < self.belt_min_share < 1.0:
            raise ValueError(f"belt_min_share must be in (0, 1), got {self.belt_min_share}")


@dataclass
class ClusterObservation:
    """One cluster seen in one stereo frame."""

    id: int
    values: np.ndarray                 # the 16 factors in fx.FACTOR_NAMES order
    grasp_point: np.ndarray            # world, m
    grasp_yaw: float                   # rad
    stalk_a: np.ndarray                # world, m
    stalk_b: np.ndarray
    stalk_e: np.ndarray                # world, m (= B when the category does not use E)
    has_node: bool
    category: int
    centroid_px: np.ndarray            # (u, v) left image, Eq 25
    bbox: tuple[int, int, int, int]    # x, y, w, h
    contour: np.ndarray                # (N, 2) int (u, v)
    berry_count: int
    berry_centres_px: np.ndarray       # (n, 2)
    visible_area_px: float
    stalk_a_px: np.ndarray
    stalk_b_px: np.ndarray
    depth_source: str                  # "stalk" | "body" (fallback when the stalk did not match)
    region_label: int = 0              # label of the region in PipelineResult.labels
    alternatives: tuple = ()           # grasp_planner.GraspAlternative retry poses, best first (seen_grasp)
    grasp_score: float = float("nan")  # planner score of the grasp pose, mm (< 0: misses a margin; nan: midpoint)
    lying_on_it: tuple[int, ...] = ()  # ids of the observations seen lying on this one (pile_order.py)
    unpublished_lying_on_it: int = 0   # unpublished regions (stalk hidden, ...) lying on it, + 1 for a raised shoulder

    def factor(self, name: str) -> float:
        return float(self.values[fx.FACTOR_NAMES.index(name)])


#: rejection reasons of a region that is a cluster seen but not graspable now (its stalk hidden, or too little
#: of it seen for the jaw); in the closed loop it may become graspable once the cluster on it is gone
SEEN_NOT_GRASPABLE = ("no stalk visible", "stalk too short to grasp")


@dataclass
class RejectedRegion:
    region: ClusterRegion
    reason: str

    @property
    def seen_not_graspable(self) -> bool:
        """A cluster seen, whose stalk is hidden or too short to grasp (not a failed measurement)."""
        return self.reason.startswith(SEEN_NOT_GRASPABLE)


@dataclass
class PipelineResult:
    observations: list[ClusterObservation]
    rejected: list[RejectedRegion]
    labels: np.ndarray
    timings: dict[str, float]
    belt: BeltModel | None = None          # the belt colour segmentation used (None: plain S)


def resolve_belt(left_rgb: np.ndarray, cfg: PerceptionConfig, learned: BeltModel | None) -> BeltModel | None:
    """The belt model of this frame: learned > configured colour > estimated from the frame ("auto")."""
    if cfg.belt_model == "neutral":
        return None
    if learned is not None:
        return learned
    if cfg.belt_colour_srgb is not None:
        return BeltModel(rgb=cfg.belt_colour_srgb, source="parameter")
    return estimate_belt_model(left_rgb, cfg.belt_min_share, cfg.segmentation.min_value)


class _Scale:
    """px per mm on the belt plane, from the rig."""

    def __init__(self, stereo: StereoCameraModel) -> None:
        centre = np.array([[stereo.left.cx, stereo.left.cy]])
        p0 = stereo.ray_plane_world(centre, 0.0)[0]
        p1 = stereo.ray_plane_world(centre + np.array([[10.0, 0.0]]), 0.0)[0]
        self.px_per_mm = 10.0 / (np.linalg.norm(p1 - p0) * 1000.0)

    def px(self, mm: float) -> float:
        return mm * self.px_per_mm

    def px2(self, mm2: float) -> float:
        return mm2 * self.px_per_mm**2


_RECTIFY_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}


def rectify_pair(left: np.ndarray, right: np.ndarray, stereo: StereoCameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Rectified images (remap with D, R, P) when the rig publishes raw images; identity otherwise."""
    if not (stereo.left.is_distorted or stereo.right.is_distorted):
        return left, right
    key = tuple(np.concatenate([stereo.left.K.ravel(), stereo.left.D, stereo.left.R.ravel(), stereo.left.P.ravel(),
                                stereo.right.K.ravel(), stereo.right.D, stereo.right.R.ravel(),
                                stereo.right.P.ravel(), [stereo.width, stereo.height]]).round(9))
    if key not in _RECTIFY_CACHE:
        size = (stereo.width, stereo.height)
        ml = cv2.initUndistortRectifyMap(stereo.left.K, stereo.left.D, stereo.left.R, stereo.left.P[:, :3], size,
                                         cv2.CV_32FC1)
        mr = cv2.initUndistortRectifyMap(stereo.right.K, stereo.right.D, stereo.right.R, stereo.right.P[:, :3], size,
                                         cv2.CV_32FC1)
        _RECTIFY_CACHE.clear()
        _RECTIFY_CACHE[key] = (ml[0], ml[1], mr[0], mr[1])
    lx, ly, rx, ry = _RECTIFY_CACHE[key]
    return (cv2.remap(left, lx, ly, cv2.INTER_LINEAR), cv2.remap(right, rx, ry, cv2.INTER_LINEAR))


def _pixel_configs(cfg: PerceptionConfig, scale: _Scale) -> tuple[SegmentationConfig, StalkConfig, BerryConfig]:
    seg = SegmentationConfig(**{**cfg.segmentation.__dict__})
    seg.min_cluster_area_px = max(int(scale.px2(cfg.min_cluster_area_mm2)), 1)
    seg.max_hole_area_px = max(int(scale.px2(cfg.max_hole_area_mm2)), 1)
    seg.close_px = max(round(scale.px(cfg.close_mm)), 0)
    seg.split_min_distance_px = max(round(scale.px(cfg.split_min_distance_mm)), 2)
    seg.split_min_peak_px = scale.px(cfg.split_min_peak_mm)
    seg.contour_window_px = max(round(scale.px(6.0)), 2)
    seg.contour_arc_px = max(round(scale.px(18.0)), 3)
    seg.contour_max_cut_px = scale.px(80.0)
    stalk = StalkConfig(max_width_px=max(scale.px(cfg.stalk_max_width_mm), 3.0),
                        min_length_px=max(scale.px(cfg.stalk_min_length_mm), 2.0),
                        branch_min_offset_px=scale.px(cfg.stalk_branch_offset_mm),
                        min_darkening=cfg.stalk_min_darkening, min_chroma=cfg.stalk_min_chroma,
                        short_reach_px=scale.px(cfg.stalk_short_reach_mm),
                        short_min_chroma=cfg.stalk_short_min_chroma, max_foot_dive_mm=cfg.stalk_max_foot_dive_mm,
                        node_arms_reach_body=cfg.stalk_node_arms_reach_body)
    berry = BerryConfig(min_diameter_px=scale.px(cfg.berry_min_diameter_mm),
                        max_diameter_px=scale.px(cfg.berry_max_diameter_mm))
    return seg, stalk, berry


def _lab_in_box(rgb: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """Lab of the blurred image inside `box` (x, y, w, h), zero elsewhere: the blur reads 8 px
    around the box, so the values inside are those of the whole image (a third of the time)."""
    x, y, w, h = box
    x0, y0 = max(x - 8, 0), max(y - 8, 0)
    x1, y1 = min(x + w + 8, rgb.shape[1]), min(y + h + 8, rgb.shape[0])
    out = np.zeros(rgb.shape, np.uint8)
    lab = cv2.cvtColor(cv2.GaussianBlur(rgb[y0:y1, x0:x1], (0, 0), 1.0), cv2.COLOR_RGB2Lab)
    out[y:y + h, x:x + w] = lab[y - y0:y - y0 + h, x - x0:x - x0 + w]
    return out


def _chromaticity_in_box(rgb: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """(r, g) chromaticity (float32, HxWx2) inside `box` (x, y, w, h), zero elsewhere."""
    x, y, w, h = box
    out = np.zeros((*rgb.shape[:2], 2), np.float32)
    r, g, b = cv2.split(rgb[y:y + h, x:x + w].astype(np.float32))
    total = cv2.add(cv2.add(r, g), b) + 3.0
    out[y:y + h, x:x + w, 0] = cv2.divide(r + 1.0, total)
    out[y:y + h, x:x + w, 1] = cv2.divide(g + 1.0, total)
    return out


class _StalkInput:
    """The stalk test's input per region crop: Lab L, and (r, g) chromaticity beside it; indexed
    like an image (`img[crop]`), the channels are stacked for that crop only."""

    def __init__(self, light: np.ndarray, chroma: np.ndarray) -> None:
        self.light, self.chroma = light, chroma

    def __getitem__(self, crop: tuple[slice, slice]) -> np.ndarray:
        return np.dstack([self.light[crop].astype(np.float32), self.chroma[crop]])


def _crop(img: np.ndarray | None, crop: tuple[slice, slice]) -> np.ndarray | None:
    return None if img is None else img[crop]


def _rays_to_heights(stereo: StereoCameraModel, uv: np.ndarray, z_world: np.ndarray) -> np.ndarray:
    """World points where the left rays through `uv` reach the heights `z_world` (m), one per ray."""
    rays = stereo.left.rays(uv) @ stereo.world_from_left_optical[:3, :3].T
    origin = stereo.world_from_left_optical[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (np.asarray(z_world, float) - origin[2]) / rays[:, 2]
    return origin + rays * t[:, None]


def _border_points(width: int, height: int, step: int = 8) -> np.ndarray:
    us = np.arange(0, width, step, dtype=float)
    vs = np.arange(0, height, step, dtype=float)
    return np.concatenate([
        np.column_stack([us, np.zeros_like(us)]), np.column_stack([us, np.full_like(us, height - 1)]),
        np.column_stack([np.zeros_like(vs), vs]), np.column_stack([np.full_like(vs, width - 1), vs]),
    ])


def _body_disparity(left: np.ndarray, right: np.ndarray, region: ClusterRegion, body: np.ndarray,
                    near_px: np.ndarray, d_range: tuple[float, float], radius: int) -> float:
    """Fallback depth: median disparity of textured body patches nearest the stalk foot."""
    vs, us = np.nonzero(body)
    if len(vs) == 0:
        return float("nan")
    pts = np.column_stack([us + region.x, vs + region.y]).astype(float)
    order = np.argsort(np.linalg.norm(pts - near_px, axis=1))
    sel = pts[order[: max(len(order) // 10, 1)]]
    picks = sel[np.linspace(0, len(sel) - 1, min(7, len(sel))).astype(int)]
    ds = [match_disparity(left, right, p, d_range[0], d_range[1], radius + 2)[0] for p in picks]
    ds = np.array([d for d in ds if np.isfinite(d)])
    return float(np.median(ds)) if ds.size else float("nan")


SURFACE_WINDOW_MM = 15.0      # the stalk's surroundings searched for the highest SGBM height


def surface_top_mm(heights: np.ndarray | None, st: StalkObservation, margin_px: int) -> float:
    """The highest SGBM height (mm above the belt) within `margin_px` of a stalk's pixels' box;
    inf when there is no height map or no match there (no bound)."""
    if heights is None or not len(st.pixels):
        return float("inf")
    h_img, w_img = heights.shape
    x0, y0 = max(int(st.pixels[:, 0].min()) - margin_px, 0), max(int(st.pixels[:, 1].min()) - margin_px, 0)
    x1 = min(int(st.pixels[:, 0].max()) + margin_px + 1, w_img)
    y1 = min(int(st.pixels[:, 1].max()) + margin_px + 1, h_img)
    win = heights[y0:y1, x0:x1]
    return float(np.nanmax(win)) if win.size and np.isfinite(win).any() else float("inf")


def _plausible_stalk(stereo: StereoCameraModel, st: StalkObservation, d_a: float, d_b: float,
                     max_height_mm: float, px_per_mm: float, top_mm: float = float("inf")) -> bool:
    """A stalk lies on the belt or on clusters: both ends between 15 mm below the belt and the
    stereo range, no higher than `top_mm` (the highest surface round it plus an allowance), and
    rising no more steeply than it runs (|z_A - z_B| <= its image length + 20 mm). A stalk matched
    to the wrong place along its epipolar line fails this (measured: A 400 mm below the belt, and
    286 mm above it over a pile 190 mm high), and the body's depth next to its foot is used instead."""
    if not (np.isfinite(d_a) and np.isfinite(d_b)):
        return False
    A, B = stereo.pixel_disparity_to_world(np.vstack([st.p_a, st.p_b]), np.array([d_a, d_b])) * 1000.0
    lo, hi = -15.0, min(max_height_mm + 15.0, top_mm)
    run_mm = float(np.linalg.norm(st.p_a - st.p_b)) / px_per_mm
    return bool(lo <= A[2] <= hi and lo <= B[2] <= hi and abs(A[2] - B[2]) <= run_mm + 20.0)


def e25_of_region(centres: np.ndarray, centroid: np.ndarray, body_mask: np.ndarray,
                  offset: tuple[int, int]) -> float:
    """Eq 24's e25, defined also when no berry was accepted: the visible body then counts as one
    berry (n = 1) at the mean distance of its pixels from the centroid, i.e. the least compact
    value its size allows, instead of a NaN that would drop a cluster with a usable stalk."""
    if len(centres):
        return fx.e25_compactness(centres, centroid)
    vs, us = np.nonzero(body_mask)
    if not len(vs):
        return float("nan")
    pts = np.column_stack([us + offset[0], vs + offset[1]]).astype(float)
    return float(np.linalg.norm(pts - np.asarray(centroid, float), axis=1).mean())


def _near_other_regions(labels: np.ndarray, region: ClusterRegion, touch_px: int) -> np.ndarray:
    """Bool crop of `region`'s box: pixels within `touch_px` of another region (for the stalk's free end)."""
    H, W = labels.shape
    x0, y0 = max(region.x - touch_px, 0), max(region.y - touch_px, 0)
    x1, y1 = min(region.x + region.w + touch_px, W), min(region.y + region.h + touch_px, H)
    sub = labels[y0:y1, x0:x1]
    other = ((sub > 0) & (sub != region.label)).astype(np.uint8)
    if other.any():
        other = cv2.dilate(other, np.ones((2 * touch_px + 1, 2 * touch_px + 1), np.uint8))
    return other[region.y - y0:region.y - y0 + region.h, region.x - x0:region.x - x0 + region.w].astype(bool)


def _own_stalk_mask(st: StalkObservation, shape: tuple[int, int]) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    m[st.pixels[:, 1], st.pixels[:, 0]] = 1
    return cv2.dilate(m, np.ones((3, 3), np.uint8)).astype(bool)


def _attach_overlying_stalks(left_rgb: np.ndarray, right_rgb: np.ndarray, seg: object,
                             stalks: dict[int, StalkObservation | None], light: np.ndarray, heights: np.ndarray,
                             stereo: StereoCameraModel, cfg: PerceptionConfig, scale: _Scale,
                             stalk_cfg: StalkConfig, stalk_light: object, chroma: np.ndarray | None,
                             z_belt: float, d_range: tuple[float, float], touch_px: int,
                             not_over_berries: list[StalkObservation]) -> set[int]:
    """Give stalk-less regions the stalks that lie over other clusters' berries from their foot
    (overlying_stalks.py); `stalks` is updated in place, one run per region and region per run.
    `z_belt` (m) and `d_range` are the pipeline's stereo search range, `touch_px` its free-end rule.
    The pixels of the found stalks and of `not_over_berries` (the stalks the dive rule set aside: they
    are stalks, of clusters beneath) are not searched. Returns the labels of the regions that got one."""
    found = np.zeros(seg.labels.shape, bool)
    for st in [*stalks.values(), *not_over_berries]:
        if st is not None:
            found[st.pixels[:, 1], st.pixels[:, 0]] = True
    ocfg = OverlyingConfig(darkening=cfg.stalk_min_darkening,
                           min_length_px=scale.px(cfg.overlying_min_length_mm),
                           min_rise_mm=cfg.overlying_min_rise_mm)
    runs = find_overlying_stalks(left_rgb, right_rgb, seg.labels, light, heights,
                                 lambda d: (z_belt - float(stereo.depth_from_disparity(d))) * 1000.0,
                                 d_range, ocfg, exclude=found, chroma=chroma)
    regions = {r.label: r for r in seg.regions}
    free = {lab for lab, st in stalks.items() if st is None}
    got: set[int] = set()
    own_rise = cfg.overlying_own_region_min_rise_mm
    for run in runs:
        hit = foot_region(run, seg.labels, free, heights, ocfg.foot_reach_px, own_rise)
        if hit is not None:
            r = regions[hit[0]]
            st = stalk_for_region(r.mask, (r.x, r.y, r.w, r.h), run, hit[1], seg.labels.shape, stalk_cfg, light,
                                  own_region_min_rise_mm=own_rise)
            if st is not None:
                stalks[r.label] = st
                free.discard(r.label)
                got.add(r.label)
            continue
        if not cfg.overlying_split:
            continue
        # the foot enters a region that already has a stalk: two clusters in one region (the top one
        # merged with the one it lies on); cut it between the two feet, one stalk per piece
        taken = {lab for lab, st in stalks.items() if st is not None} - got
        hit = foot_region(run, seg.labels, taken, heights, ocfg.foot_reach_px, own_rise)
        if hit is not None:
            new = _split_for_overlying(seg, regions[hit[0]], stalks, run, hit[1], stalk_cfg, light, scale, cfg,
                                       stalk_light, touch_px)
            if new is not None:
                regions = {r.label: r for r in seg.regions}
                got.add(new)
    return got


def _cut_pieces(labels: np.ndarray, region: ClusterRegion,
                new: int) -> tuple[ClusterRegion | None, ClusterRegion | None]:
    """The two pieces of `region` after a cut gave part of it the label `new` (None for a piece left empty).

    Only the two pieces are made again, inside the region's box. Regions made from the whole label image
    can differ from the published ones elsewhere: a label's specks outside the clusters' box, which
    regions_from_labels(labels, fg_box) leaves out, join its region there, and a stalk measured on the old
    region no longer fits the new mask (a crash in detect_berries on a line frame: docs/perception.md,
    "Twenty-eighth round")."""
    pieces = {r.label: r for r in regions_from_labels(labels, (region.x, region.y, region.w, region.h))
              if r.label in (region.label, new)}
    return pieces.get(region.label), pieces.get(new)


def _split_for_overlying(seg: object, region: ClusterRegion, stalks: dict[int, StalkObservation | None],
                         run: object, foot_end: int, stalk_cfg: StalkConfig, light: np.ndarray, scale: _Scale,
                         cfg: PerceptionConfig, stalk_light: object, touch_px: int) -> int | None:
    """Cut `region` between its stalk's foot and the overlying run's foot (nearest foot); the new
    piece gets the run as its stalk, the old one is measured again. Returns the new label, or None
    (nothing changed) when a piece would be too small or the run does not make a stalk of its piece."""
    st_old = stalks[region.label]
    foot = run.p0 if foot_end == 0 else run.p1
    vs, us = np.nonzero(region.mask)
    markers = np.zeros(region.mask.shape, np.int32)
    for k, p in ((1, st_old.p_b), (2, foot)):
        i = int(np.argmin((us + region.x - p[0]) ** 2 + (vs + region.y - p[1]) ** 2))
        markers[vs[i], us[i]] = k
    parts = nearest_label_fill(markers, region.mask)
    min_px = scale.px(cfg.min_cluster_area_mm2 ** 0.5) ** 2 / 2.0
    if (parts == 1).sum() < min_px or (parts == 2).sum() < min_px:
        return None
    crop = (slice(region.y, region.y + region.h), slice(region.x, region.x + region.w))
    new = int(seg.labels.max()) + 1
    before = seg.labels[crop].copy()
    seg.labels[crop][parts == 2] = new
    r1, r2 = _cut_pieces(seg.labels, region, new)
    st2 = None if r2 is None else stalk_for_region(r2.mask, (r2.x, r2.y, r2.w, r2.h), run, foot_end,
                                                   seg.labels.shape, stalk_cfg, light,
                                                   own_region_min_rise_mm=cfg.overlying_own_region_min_rise_mm)
    st1 = None if r1 is None else detect_stalk(
        r1.mask, (r1.x, r1.y), stalk_cfg, stalk_light[r1.y:r1.y + r1.h, r1.x:r1.x + r1.w],
        _near_other_regions(seg.labels, r1, touch_px) if touch_px else None)
    if st1 is None or st2 is None:
        seg.labels[crop] = before
        return None
    seg.regions = sorted([r for r in seg.regions if r.label != region.label] + [r1, r2], key=lambda r: r.label)
    stalks[region.label] = st1
    stalks[new] = st2
    return new


def learned_input_heights(left_rgb: np.ndarray, right_rgb: np.ndarray, stereo: StereoCameraModel,
                          cfg: PerceptionConfig, regions: list[ClusterRegion]) -> np.ndarray:
    """The learned segmentation's height input: the stereo heights over the classical regions' box, as the
    height split takes them. scripts/region_net/make_data.py builds the training input with it, so the net
    is trained on the heights it is given at run time."""
    box = cv2.boundingRect(np.vstack([r.contour for r in regions]))
    return height_map(left_rgb, right_rgb, stereo, cfg.max_height_mm, cfg.depth_split, box)


def run_pipeline(left_rgb: np.ndarray, right_rgb: np.ndarray, stereo: StereoCameraModel,
                 gripper: fx.GripperGeometry, tool_pose: fx.ToolPose,
                 cfg: PerceptionConfig | None = None, belt: BeltModel | None = None,
                 regions: np.ndarray | None = None) -> PipelineResult:
    """All stages on one stereo pair; observations for clusters with complete factors.

    `belt`: a belt model learned from empty-belt frames (belt_model.learn_belt_model), if any.
    `regions`: a label image of the rectified left image (0 = background) to use instead of the
    segmentation (cluster_segmentation.segmentation_from_labels); the height, stalk and overlying
    splits still run as `cfg` says. The benchmarks pass the true regions (`--true-regions`)."""
    cfg = cfg or PerceptionConfig()
    cfg.validate()
    learned = cfg.segmenter == "learned" and regions is None
    if learned and not cfg.learned_splits:
        # the learned regions as they come: on first frames the most whole clusters and the fewest false
        # detections, on the line fewer sorted (docs/perception.md, "Twenty-sixth round")
        cfg = cfg.without_region_splits()
    t0 = time.perf_counter()
    check_rgb(left_rgb, "left image")
    check_rgb(right_rgb, "right image")
    if left_rgb.shape != right_rgb.shape:
        raise ValueError(f"left {left_rgb.shape[1]}x{left_rgb.shape[0]} and right "
                         f"{right_rgb.shape[1]}x{right_rgb.shape[0]} image sizes differ")
    if (left_rgb.shape[1], left_rgb.shape[0]) != (stereo.width, stereo.height):
        raise ValueError(f"image is {left_rgb.shape[1]}x{left_rgb.shape[0]} but the camera info says "
                         f"{stereo.width}x{stereo.height}")
    left_rgb, right_rgb = rectify_pair(left_rgb, right_rgb, stereo)
    scale = _Scale(stereo)
    seg_cfg, stalk_cfg, berry_cfg = _pixel_configs(cfg, scale)
    timings: dict[str, float] = {}

    t = time.perf_counter()
    if regions is not None:
        if np.shape(regions) != left_rgb.shape[:2]:
            raise ValueError(f"regions: label image is {np.shape(regions)}, the images {left_rgb.shape[:2]}")
        seg = segmentation_from_labels(regions, seg_cfg.min_cluster_area_px)
    else:
        belt = resolve_belt(left_rgb, cfg, belt)
        seg = segment_clusters(left_rgb, seg_cfg, belt)
    heights = None
    if learned and seg.regions:
        # the net needs the heights first: over the classical regions' box, as the height split would
        timings["segmentation"] = time.perf_counter() - t
        t = time.perf_counter()
        heights = learned_input_heights(left_rgb, right_rgb, stereo, cfg, seg.regions)
        timings["heights"] = time.perf_counter() - t
        t = time.perf_counter()
        # every pixel of a classical region (not the specks it dropped) goes to one learned region
        # thin parts (stalks) follow the body they leave: an opening with the stalk test's own disc
        lcfg = replace(cfg.learned, thin_px=max(round(scale.px(cfg.stalk_max_width_mm)), 3))
        learned_labels = learned_regions(left_rgb, heights, seg.foreground, lcfg) * (seg.labels > 0)
        learned_seg = segmentation_from_labels(learned_labels, seg_cfg.min_cluster_area_px)
        learned_seg.foreground, learned_seg.s_filtered = seg.foreground, seg.s_filtered
        seg = learned_seg
        timings["learned_regions"] = time.perf_counter() - t
        t = time.perf_counter()
    # the clusters' bounding box: every later stage works inside it (every region lies in it)
    fg_box = cv2.boundingRect(np.vstack([r.contour for r in seg.regions])) if seg.regions else None
    # Lab of the left image, once: L for the stalk darkness test (stalks are darker than the
    # berries), a* b* for the height split's colour test
    lab = (_lab_in_box(left_rgb, fg_box)
           if seg.regions and (cfg.stalk_min_darkening > 0 or cfg.depth_split.enabled) else None)
    light = lab[:, :, 0] if lab is not None and cfg.stalk_min_darkening > 0 else None
    # the stalk test's input: L, plus the (r, g) chromaticity when the colour alternative is on
    chroma = _chromaticity_in_box(left_rgb, fg_box) if light is not None else None
    stalk_light = _StalkInput(light, chroma) if light is not None and stalk_cfg.uses_colour else light
    timings["segmentation"] = timings.get("segmentation", 0.0) + time.perf_counter() - t
    if cfg.depth_split.enabled and seg.regions:
        t = time.perf_counter()
        if heights is None:
            heights = height_map(left_rgb, right_rgb, stereo, cfg.max_height_mm, cfg.depth_split, fg_box)
        ab = lab[:, :, 1:]
        labels = np.zeros_like(seg.labels)
        nxt = 1
        for r in seg.regions:
            crop = (slice(r.y, r.y + r.h), slice(r.x, r.x + r.w))
            # the stalk feet only when the split has pieces to keep apart (a stalk search per region)
            feet = ((lambda r=r, crop=crop: stalk_feet(r.mask, stalk_cfg, _crop(light, crop)))
                    if cfg.depth_split.stalk_anchors else [])
            parts = split_by_height(r.mask, heights[crop], ab[crop], cfg.depth_split, seg_cfg, feet)
            for piece in pieces_to_keep(parts, r.mask, seg_cfg.min_cluster_area_px):
                labels[crop][piece] = nxt
                nxt += 1
        seg.labels = labels
        seg.regions = regions_from_labels(labels, fg_box)
        timings["depth_split"] = time.perf_counter() - t

    if cfg.split_by_stalks and seg.regions:
        t = time.perf_counter()
        split_cfg = StalkSplitConfig(seed_depth_px=scale.px(cfg.stalk_seed_depth_mm),
                                     same_node_px=scale.px(cfg.stalk_same_node_mm),
                                     jump_mm_per_px=cfg.depth_split.jump_mm_per_px,
                                     min_piece_px=seg_cfg.min_cluster_area_px // 2)
        labels = np.zeros_like(seg.labels)
        nxt = 1
        for r in seg.regions:
            crop = (slice(r.y, r.y + r.h), slice(r.x, r.x + r.w))
            if cfg.stalk_split_method == "seeded":
                parts = split_by_stalk_seeds(r.mask, _crop(heights, crop), stalk_cfg, split_cfg,
                                             _crop(light, crop))
                for k in range(1, int(parts.max()) + 1):
                    labels[crop][parts == k] = nxt
                    nxt += 1
                continue
            feet = stalk_feet(r.mask, stalk_cfg, _crop(light, crop))
            if len(feet) < 2:
                labels[crop][r.mask] = nxt
                nxt += 1
                continue
            markers = np.zeros(r.mask.shape, np.int32)
            for k, (u, v) in enumerate(feet, start=1):
                iu = int(np.clip(round(float(u)), 0, r.w - 1))
                iv = int(np.clip(round(float(v)), 0, r.h - 1))
                markers[iv, iu] = k
            parts = nearest_label_fill(markers, r.mask)
            for piece in pieces_to_keep(parts, r.mask, seg_cfg.min_cluster_area_px // 2):
                labels[crop][piece] = nxt
                nxt += 1
        seg.labels = labels
        seg.regions = regions_from_labels(labels, fg_box)
        timings["stalk_split"] = time.perf_counter() - t

    use_stereo_e24 = cfg.occlusion_estimate == "stereo" and bool(seg.regions)
    # the stereo heights, if no split made them: e24 and the stalk stage's dive rule read them
    if (use_stereo_e24 or (stalk_cfg.max_foot_dive_mm > 0 and seg.regions)) and heights is None:
        t = time.perf_counter()
        heights = height_map(left_rgb, right_rgb, stereo, cfg.max_height_mm, cfg.depth_split, fg_box)
        timings["heights"] = time.perf_counter() - t
    ring_px = max(round(scale.px(cfg.occlusion_ring_mm)), 1)
    dive_heights = heights if stalk_cfg.max_foot_dive_mm > 0 else None

    t = time.perf_counter()
    grey = grey_channel(left_rgb)
    weights = {"grey": lambda: grey, "saturation": lambda: saturation_channel(left_rgb),
               "uniform": lambda: np.ones_like(grey)}[cfg.centroid_weights]()
    touch_px = max(round(scale.px(cfg.stalk_tip_touch_mm)), 1) if cfg.stalk_tip_touch_mm > 0 else 0

    near: dict[tuple[int, int], np.ndarray] = {}

    def near_others(r: ClusterRegion, px: int) -> np.ndarray:
        """_near_other_regions once per region and distance (stalk_of asks again for the set-aside stalks)."""
        if (r.label, px) not in near:
            near[r.label, px] = _near_other_regions(seg.labels, r, px)
        return near[r.label, px]

    def stalk_of(r: ClusterRegion, free_end_rule: bool = True, dive_rule: bool = True) -> StalkObservation | None:
        """The region's stalk, with the free-end rule (stalk.tip_touch_mm) and the dive rule
        (stalk.max_foot_dive_mm) where they are on and asked for; the crossing rule's neighbour pixels
        (stalk.node_arms_reach_body) are those within 2 px of another region."""
        box = (slice(r.y, r.y + r.h), slice(r.x, r.x + r.w))
        return detect_stalk(r.mask, (r.x, r.y), stalk_cfg, _crop(stalk_light, box),
                            near_others(r, touch_px) if touch_px and free_end_rule else None,
                            _crop(dive_heights, box) if dive_rule else None,
                            near_others(r, 2) if stalk_cfg.node_arms_reach_body else None)

    def set_aside(**rule_off: bool) -> dict[int, StalkObservation]:
        """The stalk each region a rule left stalk-less would have without that rule."""
        out = {}
        for r in seg.regions:
            if stalks[r.label] is None and (st := stalk_of(r, **rule_off)) is not None:
                out[r.label] = st
        return out

    stalks: dict[int, StalkObservation | None] = {r.label: stalk_of(r) for r in seg.regions}
    # what the free-end rule and the dive rule set aside: their fallbacks (stalk.tip_touch_fallback,
    # stalk.foot_dive_fallback) and the rejection reason of the regions that keep none
    cut_stalks = set_aside(free_end_rule=False) if touch_px else {}
    dive_stalks = set_aside(dive_rule=False) if dive_heights is not None else {}
    timings["stalks"] = time.perf_counter() - t

    # stereo search range: from the belt up to max_height_mm above it
    z_belt = stereo.belt_depth()
    d_belt, d_top = stereo.search_disparities(cfg.max_height_mm)
    d_lo, d_hi = d_belt - 4.0, d_top + 4.0

    overlying: set[int] = set()
    if cfg.overlying_stalks and light is not None and any(st is None for st in stalks.values()):
        t = time.perf_counter()
        if heights is None:
            heights = height_map(left_rgb, right_rgb, stereo, cfg.max_height_mm, cfg.depth_split, fg_box)
        overlying = _attach_overlying_stalks(left_rgb, right_rgb, seg, stalks, light, heights, stereo, cfg, scale,
                                             stalk_cfg, stalk_light, chroma, z_belt, (d_lo, d_hi), touch_px,
                                             list(dive_stalks.values()))
        timings["overlying_stalks"] = time.perf_counter() - t
    # regions that no stalk over berries reached take the candidate ending at a neighbour (measured on
    # the closed-loop line: docs/perception.md, "Sixth round")
    for fallback, taken in ((cfg.stalk_tip_touch_fallback, cut_stalks), (cfg.stalk_foot_dive_fallback, dive_stalks)):
        for lab, st in taken.items() if fallback else ():
            if stalks.get(lab) is None:
                stalks[lab] = st

    # stereo input: a mask of all stalk pixels (match_disparity takes its colour patches in float)
    stalk_mask = np.zeros(grey.shape, bool)
    for st in stalks.values():
        if st is not None:
            stalk_mask[st.pixels[:, 1], st.pixels[:, 0]] = True
    # the stalk core grown past its outline by ~2 px: its edges fix the match along a uniform stalk
    stalk_mask = cv2.dilate(stalk_mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    border = _border_points(stereo.width, stereo.height)
    heights_med = None
    if heights is not None:
        # contour points sit on the region's edge: take the highest valid height within 5 px
        # (contours lie in the clusters' box: the dilation runs there only)
        heights_med = np.full(heights.shape, np.nan, np.float32)
        bx, by, bw, bh = fg_box
        inner = (slice(by, by + bh), slice(bx, bx + bw))
        y0, x0 = max(by - 6, 0), max(bx - 6, 0)
        hfill = np.nan_to_num(heights[y0:by + bh + 6, x0:bx + bw + 6], nan=-1e3).astype(np.float32)
        dil = cv2.dilate(hfill, np.ones((11, 11), np.uint8))[by - y0:by - y0 + bh, bx - x0:bx - x0 + bw]
        heights_med[inner] = np.where(dil < -100.0, np.nan, dil)

    observations: list[ClusterObservation] = []
    rejected: list[RejectedRegion] = []
    t_berry = t_depth = t_fac = t_grasp = 0.0
    # each region's berries once: its own factors and its neighbours' grasp planning share them
    seen_berries = RegionBerries(lambda r: None if stalks.get(r.label) is None else detect_berries(
        grey[r.y:r.y + r.h, r.x:r.x + r.w], stalks[r.label].body_mask, (r.x, r.y), berry_cfg),
        stereo, heights, heights_med, foreground=seg.foreground)
    for region in seg.regions:
        st = stalks[region.label]
        if st is None and cfg.require_stalk:
            # without the free-end rule a candidate would have been taken: the only ones end at a neighbour
            cut = region.label in cut_stalks
            rejected.append(RejectedRegion(region, "no stalk visible" + (
                ": its only stalk candidate ends at a neighbour's region (a stalk cut there, or a sliver)"
                if cut else ": its only stalk candidates dive under it (stalks of clusters lying beneath it, "
                "stalk.max_foot_dive_mm)" if region.label in dive_stalks else "")))
            continue
        if st is None:
            rejected.append(RejectedRegion(region, "no stalk visible (require_stalk false, but the factors need one)"))
            continue
        ta = time.perf_counter()
        crop = (slice(region.y, region.y + region.h), slice(region.x, region.x + region.w))
        berries: list[BerryFit] = seen_berries.fits(region)
        t_berry += time.perf_counter() - ta

        ta = time.perf_counter()
        # a stalk over berries: its own pixels only (the grown mask would take in the berries under it)
        match_mask = _own_stalk_mask(st, grey.shape) if region.label in overlying else stalk_mask
        top_mm = (surface_top_mm(heights, st, max(round(scale.px(SURFACE_WINDOW_MM)), 1))
                  + cfg.stalk_max_above_surface_mm) if cfg.stalk_max_above_surface_mm > 0 else float("inf")
        d_a, d_b, _ = stalk_disparities(
            left_rgb, right_rgb, st.p_a, st.p_b, match_mask, (d_lo, d_hi), cfg.stereo,
            st.pixels if cfg.stereo_samples_on_stalk else None,
            lambda da, db, st=st, top_mm=top_mm: _plausible_stalk(stereo, st, da, db, cfg.max_height_mm,
                                                                  scale.px_per_mm, top_mm))
        depth_source = "stalk"
        if not (np.isfinite(d_a) and np.isfinite(d_b)) or \
                not _plausible_stalk(stereo, st, d_a, d_b, cfg.max_height_mm, scale.px_per_mm, top_mm):
            d_b = _body_disparity(left_rgb, right_rgb, region, st.body_mask, st.p_b, (d_lo, d_hi),
                                  cfg.stereo.patch_radius_px)
            d_a = d_b
            depth_source = "body"
        t_depth += time.perf_counter() - ta
        if not np.isfinite(d_b):
            rejected.append(RejectedRegion(region, "no stereo match for the stalk or the body"))
            continue
        if not _plausible_stalk(stereo, st, d_a, d_b, cfg.max_height_mm, scale.px_per_mm, top_mm):
            rejected.append(RejectedRegion(region, "stalk depth implausible (below the belt, above the "
                                                   "stereo range or far above the surface round it)"))
            continue

        ta = time.perf_counter()
        A, B = stereo.pixel_disparity_to_world(np.vstack([st.p_a, st.p_b]), np.array([d_a, d_b]))
        A_mm, B_mm = A * 1000.0, B * 1000.0
        E = B.copy()
        l_ab = fx.xy_length(A_mm, B_mm)
        l_eb = None
        if st.has_node and st.branch_ends:
            ends_w = stereo.pixel_disparity_to_world(np.vstack(st.branch_ends), np.full(len(st.branch_ends), d_b))
            contour_w = stereo.pixel_disparity_to_world(region.contour.astype(float),
                                                        np.full(len(region.contour), d_b))
            e_xy = fx.point_e(B_mm[:2], [e[:2] * 1000.0 for e in ends_w], contour_w[:, :2] * 1000.0)
            if e_xy is not None:
                E = np.array([e_xy[0] / 1000.0, e_xy[1] / 1000.0, B[2]])
                l_eb = fx.xy_length(E * 1000.0, B_mm)
        category = fx.e28_category(l_ab, st.has_node, l_eb, gripper)
        e29, e210 = fx.stalk_length_direction(A_mm, B_mm, E * 1000.0, category)
        if category in (5, 6):
            grasp = 0.5 * (B + E)
            seg_dir = (B - E)[:2]
        else:
            grasp = 0.5 * (A + B)
            seg_dir = (A - B)[:2]
        lp_mm = float(np.linalg.norm(seg_dir)) * 1000.0
        # the whole seen stalk (A-B, and B-E at a node), along which the planner may place the jaw
        seen_mm = float(np.linalg.norm(A - B) + np.linalg.norm(B - E)) * 1000.0
        if cfg.stalk_require_holdable_length and seen_mm < cfg.grasp_planner.min_held_stalk_mm:
            rejected.append(RejectedRegion(region, f"stalk too short to grasp: {seen_mm:.1f} mm of it seen, the jaw "
                                                   f"must hold {cfg.grasp_planner.min_held_stalk_mm:.1f} mm "
                                                   "(grasp_planner.min_held_stalk_mm)"))
            continue
        others = [o.contour.astype(float) for o in seg.regions if o.label != region.label]
        obstacles = stereo.ray_plane_world(border, float(grasp[2]))[:, :2] * 1000.0
        if others:
            opx = np.vstack(others)
            if heights is not None:
                # each contour point at its own height (stereo), so tall neighbours are not misplaced
                iu = np.clip(opx[:, 0].astype(int), 0, heights.shape[1] - 1)
                iv = np.clip(opx[:, 1].astype(int), 0, heights.shape[0] - 1)
                hz = heights_med[iv, iu] / 1000.0
                hz = np.where(np.isfinite(hz), hz, grasp[2])
                ow = _rays_to_heights(stereo, opx, hz)
            else:
                ow = stereo.ray_plane_world(opx, float(grasp[2]))
            obstacles = np.vstack([obstacles, ow[:, :2] * 1000.0])
        d_mx, d_my = fx.free_distances(grasp[:2] * 1000.0, seg_dir, obstacles, gripper, lp_mm)
        centroid = fx.weighted_centroid(region.mask, weights[crop], (region.x, region.y))
        split_dir = st.direction
        if cfg.occlusion_line == "cluster_axis" and np.linalg.norm(centroid - st.p_b) > 1.0:
            split_dir = (centroid - st.p_b) / np.linalg.norm(centroid - st.p_b)
        a1, a2 = fx.split_areas(st.body_mask, (region.x, region.y), st.p_b, split_dir)
        centres = np.array([b.centre for b in berries]).reshape(-1, 2)
        yaw = fx.grasp_yaw(seg_dir)
        q_vals = q_grey_from_rgb_values(left_rgb[st.pixels[:, 1], st.pixels[:, 0]])
        values = np.array([
            fx.e21_x_constraint(d_mx, gripper),
            fx.e22_y_constraint(d_my, gripper),
            fx.e23_z_constraint(A_mm[2], B_mm[2], gripper),
            (e24_stereo(seg.labels, region.label, heights, ring_px, cfg.occlusion_step_mm,
                        (region.x, region.y, region.w, region.h))
             if use_stereo_e24 else fx.e24_occlusion(a1, a2)),
            e25_of_region(centres, centroid, st.body_mask, (region.x, region.y)),
            fx.e26_weight(len(berries), cfg.berry_mean_weight_g),
            fx.e27_freshness(q_vals, cfg.freshness_statistic),
            float(category),
            e29,
            *e210,
            *fx.e211_pose_change(tool_pose, grasp, yaw),
        ])
        t_fac += time.perf_counter() - ta
        if not np.all(np.isfinite(values)):
            bad = [n for n, v in zip(fx.FACTOR_NAMES, values, strict=True) if not np.isfinite(v)]
            rejected.append(RejectedRegion(region, f"factors not finite: {', '.join(bad)}"))
            continue
        # the published grasp: the planner's pose on the seen stalk (e21/e22 stay at the article's midpoint;
        # e211 is the move to the grasp the robot will make)
        ta = time.perf_counter()
        grasp_pt, grasp_yaw, grasp_plan = plan_seen_grasp(
            cfg.grasp_planner, gripper, _planned_stalk_line(stereo, st, d_a, d_b, A, B, E, cfg, scale.px_per_mm),
            np.vstack([st.p_a, st.p_b]),
            region, seg.regions, seen_berries, scale.px_per_mm, grasp, yaw, stalk_pixels=st.pixels)
        k211 = fx.FACTOR_NAMES.index("x211")
        values[k211:k211 + 4] = fx.e211_pose_change(tool_pose, grasp_pt, grasp_yaw)
        t_grasp += time.perf_counter() - ta
        observations.append(ClusterObservation(
            id=len(observations) + 1, values=values, grasp_point=grasp_pt, grasp_yaw=grasp_yaw,
            stalk_a=A, stalk_b=B, stalk_e=E, has_node=st.has_node, category=category,
            centroid_px=centroid, bbox=(region.x, region.y, region.w, region.h), contour=region.contour,
            berry_count=len(berries), berry_centres_px=centres, visible_area_px=region.area_px,
            stalk_a_px=st.p_a, stalk_b_px=st.p_b, depth_source=depth_source,
            region_label=region.label,
            alternatives=grasp_plan.alternatives if grasp_plan is not None else (),
            grasp_score=(grasp_plan.score if grasp_plan is not None and np.array_equal(grasp_pt, grasp_plan.point)
                         else float("nan")),
        ))
    if cfg.pile_order_step_mm > 0 and heights is not None and observations and len(seg.regions) > 1:
        t = time.perf_counter()
        observations = _with_pile_order(observations, seg.labels, heights, cfg, scale, [r.label for r in seg.regions])
        timings["pile_order"] = time.perf_counter() - t
    timings.update(berries=t_berry, depth=t_depth, factors=t_fac, grasp=t_grasp, total=time.perf_counter() - t0)
    return PipelineResult(observations=observations, rejected=rejected, labels=seg.labels, timings=timings,
                          belt=belt)


def _planned_stalk_line(stereo: StereoCameraModel, st: StalkObservation, d_a: float, d_b: float, A: np.ndarray,
                        B: np.ndarray, E: np.ndarray, cfg: PerceptionConfig, px_per_mm: float) -> np.ndarray:
    """The seen stalk for the grasp planner (world, m): A, points along the detected stalk pixels, B (, E).

    The points' depths come from the stalk's fitted disparities, affine along the chord B-A as the fit
    itself (stereo_depth); `grasp_planner.stalk_polyline_mm` 0 gives the straight line A-B (, E)."""
    line = seen_stalk_line(A, B, E, st.has_node)
    step_mm = cfg.grasp_planner.stalk_polyline_mm
    if step_mm <= 0:
        return line
    centre = stalk_centreline_px(st.pixels, st.p_a, st.p_b, step_mm * px_per_mm)
    if len(centre) <= 2:
        return line
    chord = np.asarray(st.p_a, float) - np.asarray(st.p_b, float)
    t = np.clip((centre - st.p_b) @ chord / max(float(chord @ chord), 1e-9), 0.0, 1.0)
    pts = stereo.pixel_disparity_to_world(centre, d_b + t * (d_a - d_b))
    pts[0], pts[-1] = A, B
    return np.vstack([pts, line[2:]])


#: pile_order.stalk_over: labels are read this far across the stalk's chord (mm on the belt: past a stalk's
#: half width, 1-3 mm, and its detection's, up to 5), from this far past the foot B
STALK_OVER_SIDE_MM = (4.0, 10.0)
STALK_OVER_FOOT_MM = 10.0


def _with_pile_order(observations: list[ClusterObservation], labels: np.ndarray, heights: np.ndarray,
                     cfg: PerceptionConfig, scale: _Scale, region_labels: list[int]) -> list[ClusterObservation]:
    """The observations with `lying_on_it`, the published clusters stereo sees lying on each, and
    `unpublished_lying_on_it`, how many of the other `region_labels` (regions not published) lie on it
    (pile_order.py), plus one where the surface round its stalk foot rises more than
    `pile_order_shoulder_rise_mm` above the foot (pile_order.shoulder_rise_mm).

    Why the unpublished ones count: a cluster whose stalk is hidden cannot be taken, but taking the
    one it lies on drops it (damaged); the robot then prefers targets nothing lies on (measured on
    the line: docs/accuracy.md, "Fifteenth round"). Why the raised shoulder counts: a cluster lying on
    the foot pins the stalk even where no region border shows it (docs/accuracy.md, "Twenty-third round").
    With `pile_order_stalk_over_share` > 0 a cluster whose stalk lies over another published one also lies on
    it: that pick drops the stalk (pile_order.stalk_over; docs/accuracy.md, "Thirty-second round")."""
    by_label = {o.region_label: o.id for o in observations}
    on = lying_on(labels, heights, [int(v) for v in region_labels], max(round(scale.px(cfg.pile_order_band_mm)), 1),
                  cfg.pile_order_step_mm, region_step_mm=cfg.pile_order_region_step_mm)
    # a stalk lying over another published cluster: that one's pick drops it (pile_order.stalk_over)
    over: dict[int, set[int]] = {}
    if cfg.pile_order_stalk_over_share > 0:
        side = (scale.px(STALK_OVER_SIDE_MM[0]), scale.px(STALK_OVER_SIDE_MM[1]))
        for o in observations:
            for lab in stalk_over(labels, o.region_label, o.stalk_a_px, o.stalk_b_px, float(o.stalk_a[2]) * 1000.0,
                                  float(o.stalk_b[2]) * 1000.0, side, scale.px(STALK_OVER_FOOT_MM),
                                  cfg.pile_order_stalk_over_min_height_mm, cfg.pile_order_stalk_over_share):
                if lab in by_label:
                    over.setdefault(lab, set()).add(o.id)

    def raised(o: ClusterObservation) -> int:
        if cfg.pile_order_shoulder_rise_mm <= 0:
            return 0
        rise = shoulder_rise_mm(heights, o.stalk_b_px, o.stalk_a_px, float(o.stalk_b[2]) * 1000.0,
                                scale.px(cfg.pile_order_shoulder_radius_mm))
        return int(rise > cfg.pile_order_shoulder_rise_mm)

    return [replace(o, lying_on_it=tuple(sorted({by_label[lab] for lab in on[o.region_label] if lab in by_label}
                                                | over.get(o.region_label, set()))),
                    unpublished_lying_on_it=sum(1 for lab in on[o.region_label] if lab not in by_label) + raised(o))
            for o in observations]


def extract_factors(left_rgb: np.ndarray, right_rgb: np.ndarray, stereo_model: StereoCameraModel,
                    gripper: fx.GripperGeometry, tool_pose: fx.ToolPose,
                    cfg: PerceptionConfig | None = None) -> list[ClusterObservation]:
    """Per-cluster factors of one stereo pair (clusters whose factors are all measurable)."""
    return run_pipeline(left_rgb, right_rgb, stereo_model, gripper, tool_pose, cfg).observations

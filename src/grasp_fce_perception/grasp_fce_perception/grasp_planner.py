"""Where on the stalk to close the gripper: the grasp-pose planner (issue 10, item 2).

Why: the article grasps at the midpoint of the graspable segment (A-B, or E-B for
stalk categories 5-6). On short stalks the jaw then reaches the cluster's own
berries, and next to a neighbour its fingers sweep through the neighbour's
berries: the robot's outcome model (grasp_fce_robot_sim.robot.grasp_outcome)
calls these FAILED_STALK_TOO_SHORT and FAILED_FINGER_COLLISION. This planner
scores candidate poses along the visible stalk with the SAME geometric margins
that judge applies, from geometry alone (it never calls the judge), and picks the
pose whose tightest margin is widest.

The jaw at a pose (point p on the stalk, yaw = heading of the jaw's long axis t,
n across it, z up) is, as in the outcome model:

- held stalk: the length of stalk centre line inside the closed jaw,
  |t| <= l/2 and |n| <= w/2 (l finger length, w opening);
- finger sweep: the open fingers descend vertically to the grasp and close, so
  the footprint |t| <= l/2, |n| <= w/2 + g (g finger width), from the fingertips
  (stalk underside minus finger_tip_margin) upwards, is swept; a berry (bounding
  sphere, radius x collision_radius_scale) is touched when its distance to that
  prism is below its radius;
- stalk height: the stalk's underside above the belt, where the fingertips go.

Margins (mm, larger is safer): held - min_held_stalk, clearance to the cluster's
own berries, clearance to the neighbours' berries, underside - min_stalk_clearance.
A pose is acceptable when every margin is at least its safety allowance (the
planner works on measured geometry: a pose that only just keeps a margin fails
under a few mm of error). Among the candidates the planner maximises
min_k(weight_k * min(excess_k, margin_cap)) - the tightest weighted margin, each
capped so that clearance beyond the cap buys nothing - then the sum of the capped
weighted excesses, then the smallest yaw offset, then the nearest to the stalk's
middle (docs/perception.md, "Grasp-pose planner").

Pure module: numpy only; every candidate is scored at once (arrays of shape
candidates x samples / berries).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from grasp_fce_common.pose import jaw_yaw_gap

__all__ = [
    "ALTERNATIVE_SCOPES",
    "FALLBACKS",
    "MARGIN_NAMES",
    "METHODS",
    "OBSTACLE_MODELS",
    "PLANNER_PARAMETERS",
    "GraspAlternative",
    "GraspPlan",
    "GraspPlannerConfig",
    "JawDims",
    "PlannerParam",
    "PoseMargins",
    "distinct_alternatives",
    "plan_grasp",
]

#: The four margins, in the order of PoseMargins and of the score's terms.
MARGIN_NAMES = ("held", "own_berries", "neighbour_berries", "belt")
#: Where the published grasp comes from, and what a cluster gets when no pose is acceptable.
METHODS = ("planner", "midpoint")
FALLBACKS = ("best", "midpoint")
#: Which candidates may be published as retry alternatives: every candidate in score order (acceptable ones
#: rank first anyway), or only acceptable ones.
ALTERNATIVE_SCOPES = ("any", "acceptable")
#: What the finger-sweep test is run against besides the cluster's own berries: the other regions (berry fits
#: of those with a visible stalk, the outline of those without), or those plus the stereo height map under the
#: jaw's reach (every matched pixel outside the own region: berries of a stalk-less cluster under the stalk,
#: and foreground the segmentation dropped).
OBSTACLE_MODELS = ("regions", "height_map")


@dataclass(frozen=True)
class GraspPlannerConfig:
    """Planner settings (config/perception.yaml, section grasp_planner). Lengths in mm."""

    method: str = "planner"                   # planner | midpoint (the article's segment midpoint)
    fallback: str = "best"                    # no acceptable pose: best (least bad candidate) | midpoint
    candidates_along_stalk: int = 17          # grasp points spread evenly from A to the end of the stalk
    yaw_offsets_deg: tuple[float, ...] = (-30.0, -15.0, 0.0, 15.0, 30.0)   # added to the local stalk heading
    min_held_stalk_mm: float = 10.0           # as outcome.min_held_stalk_mm of config/robot.yaml
    min_stalk_clearance_mm: float = 3.0       # as outcome.min_stalk_clearance_mm
    finger_tip_margin_mm: float = 1.0         # as outcome.finger_tip_margin_mm
    collision_radius_scale: float = 1.0       # as outcome.collision_radius_scale
    check_own_berries: bool = True            # as outcome.check_own_berries
    stalk_radius_mm: float = 2.1              # stalk radius when the caller does not know it (stereo does not)
    held_safety_mm: float = 3.0               # acceptable: held >= min_held_stalk + this
    berry_safety_mm: float = 2.0              # acceptable: clearance to every berry >= this
    belt_safety_mm: float = 1.0               # acceptable: underside >= min_stalk_clearance + this
    weight_held: float = 1.0
    weight_own_berries: float = 1.0
    weight_neighbour_berries: float = 1.0
    weight_belt: float = 1.0
    margin_cap_mm: float = 10.0               # an excess beyond this adds nothing to the score
    sample_spacing_mm: float = 1.0            # stalk centre-line sampling for the held length
    alternatives: int = 3                     # retry poses published besides the chosen one (0 = none)
    alternative_min_shift_mm: float = 6.0     # an alternative moves the grasp point more than this ...
    alternative_min_yaw_deg: float = 11.0     # ... or turns the jaw more than this, from every pose before it
    alternative_scope: str = "any"            # any (score order) | acceptable (only poses keeping every margin)
    obstacle_model: str = "height_map"        # regions | height_map (seen_grasp: what the fingers must clear)
    surface_spacing_mm: float = 3.0           # grid spacing of the height-map points
    surface_stalk_band_mm: float = 4.0        # height-map points this close to the planned stalk are the stalk
    surface_min_height_mm: float = 5.0        # height-map points lower than this are the belt (stereo noise)
    surface_own_region: bool = True           # height_map: the own region's points join its berry fits
    stalk_polyline_mm: float = 3.0            # seen stalk: a point every this along its pixels (0 = the line A-B)

    def __post_init__(self) -> None:
        object.__setattr__(self, "yaw_offsets_deg", tuple(float(v) for v in self.yaw_offsets_deg))
        for name in ("candidates_along_stalk", "alternatives"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"grasp_planner.{name} must be an integer, got {value!r}")
        for spec in PLANNER_PARAMETERS:
            value = getattr(self, spec.name)
            low, high = spec.low, spec.high
            if spec.choices is not None:
                if value not in spec.choices:
                    raise ValueError(f"grasp_planner.{spec.name} = {value!r} is not one of {list(spec.choices)}")
                continue
            if spec.name == "yaw_offsets_deg":
                if not value:
                    raise ValueError("grasp_planner.yaw_offsets_deg must list at least one offset")
                bad = [v for v in value if not (math.isfinite(v) and low <= v <= high)]
                if bad:
                    raise ValueError(f"grasp_planner.yaw_offsets_deg: {bad} outside [{low}, {high}] deg")
                continue
            if isinstance(value, bool) or low is None:
                continue
            if not (isinstance(value, int | float) and math.isfinite(value) and low <= value <= high):
                raise ValueError(f"grasp_planner.{spec.name} = {value!r} is outside [{low}, {high}]")
        if self.weights().max() <= 0.0:
            raise ValueError("grasp_planner: at least one margin weight must be > 0")

    def weights(self) -> np.ndarray:
        return np.array([self.weight_held, self.weight_own_berries, self.weight_neighbour_berries,
                         self.weight_belt], dtype=float)

    def safety(self) -> np.ndarray:
        """Least acceptable excess of each margin (mm)."""
        return np.array([self.held_safety_mm, self.berry_safety_mm, self.berry_safety_mm, self.belt_safety_mm])

    @classmethod
    def from_values(cls, values: dict[str, Any], prefix: str = "grasp_planner.") -> GraspPlannerConfig:
        """From flat parameter values (`grasp_planner.<field>`); missing names keep their defaults."""
        kwargs = {}
        for f in fields(cls):
            key = prefix + f.name
            if key in values:
                v = values[key]
                kwargs[f.name] = tuple(v) if f.name == "yaw_offsets_deg" else v
        return cls(**kwargs)


_D = GraspPlannerConfig.__dataclass_fields__


@dataclass(frozen=True)
class PlannerParam:
    """One planner setting as a node parameter grasp_planner.<name> (perception_params makes the ParamSpec)."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None


def _p(name: str, description: str, low: float | None = None, high: float | None = None,
       choices: tuple[str, ...] | None = None) -> PlannerParam:
    d = _D[name].default
    return PlannerParam(name, list(d) if isinstance(d, tuple) else d, description, low, high, choices)


#: The ROS parameters grasp_planner.<name>: default, description, range (config/perception.yaml).
PLANNER_PARAMETERS: tuple[PlannerParam, ...] = (
    _p("method", "Grasp pose published: planner (this planner on the seen stalk and berries) or midpoint "
       "(the article's midpoint of A-B, E-B for categories 5-6)", choices=METHODS),
    _p("fallback", "When no pose keeps every margin: best (the planner's least bad pose) or midpoint",
       choices=FALLBACKS),
    _p("candidates_along_stalk", "Grasp points tried, spread evenly along the visible stalk from A to its end",
       2, 401),
    _p("yaw_offsets_deg", "Jaw yaws tried at each point, added to the local stalk heading (deg, each within +-90)",
       -90.0, 90.0),
    _p("min_held_stalk_mm", "Stalk length that must lie between the closed fingers (mm; the robot's "
       "outcome.min_held_stalk_mm)", 0.0, 500.0),
    _p("min_stalk_clearance_mm", "Stalk underside height above the belt the fingertips need (mm; "
       "outcome.min_stalk_clearance_mm)", 0.0, 200.0),
    _p("finger_tip_margin_mm", "Fingertips close this far below the stalk's underside (mm; "
       "outcome.finger_tip_margin_mm)", 0.0, 100.0),
    _p("collision_radius_scale", "Berry bounding-sphere scale in the finger sweep test "
       "(outcome.collision_radius_scale)", 0.1, 5.0),
    _p("check_own_berries", "Fingers must also clear the cluster's own berries (outcome.check_own_berries)"),
    _p("stalk_radius_mm", "Stalk radius assumed where it is not measured (mm; the world draws 1.6-2.6)",
       0.1, 50.0),
    _p("held_safety_mm", "A pose is acceptable when the held stalk exceeds min_held_stalk_mm by at least "
       "this (mm)", 0.0, 200.0),
    _p("berry_safety_mm", "A pose is acceptable when the finger sweep clears every berry by at least this (mm)",
       0.0, 200.0),
    _p("belt_safety_mm", "A pose is acceptable when the stalk underside exceeds min_stalk_clearance_mm by at "
       "least this (mm)", 0.0, 200.0),
    _p("weight_held", "Weight of the held-stalk margin in the score (0 = only its acceptance test)", 0.0, 100.0),
    _p("weight_own_berries", "Weight of the clearance to the cluster's own berries in the score", 0.0, 100.0),
    _p("weight_neighbour_berries", "Weight of the clearance to the neighbours' berries in the score", 0.0, 100.0),
    _p("weight_belt", "Weight of the stalk height above the belt in the score", 0.0, 100.0),
    _p("margin_cap_mm", "A margin's excess beyond this adds nothing to the score (mm)", 0.1, 1000.0),
    _p("sample_spacing_mm", "Sampling of the stalk centre line for the held length (mm)", 0.05, 10.0),
    _p("alternatives", "Alternative grasp poses published per cluster for a retry after a failed grasp, best "
       "first (0 = none)", 0, 20),
    _p("alternative_min_shift_mm", "An alternative's grasp point lies more than this from the chosen pose's and "
       "every earlier alternative's, or its yaw differs by more than alternative_min_yaw_deg (mm; keep it above "
       "the robot's cycle.retry_min_shift)", 0.0, 200.0),
    _p("alternative_min_yaw_deg", "... or its jaw yaw differs from theirs by more than this (deg; keep it above the "
       "robot's cycle.retry_min_yaw_deg)", 0.0, 90.0),
    _p("alternative_scope", "Candidates published as alternatives: any (the planner's score order; acceptable "
       "poses rank first) or acceptable (only poses that keep every margin)", choices=ALTERNATIVE_SCOPES),
    _p("obstacle_model", "What the fingers must clear besides the own berries: regions (neighbours' berry fits, "
       "the outline of neighbours without a visible stalk) or height_map (those plus every stereo-matched pixel "
       "under the jaw's reach outside the own region: berries under a stalk-less cluster's outline and foreground "
       "the segmentation dropped)", choices=OBSTACLE_MODELS),
    _p("surface_spacing_mm", "Grid spacing of the height-map obstacle points (mm)", 0.5, 50.0),
    _p("surface_stalk_band_mm", "Height-map points within this of the planned stalk's pixels are the stalk itself "
       "and left out (mm)", 0.0, 50.0),
    _p("surface_min_height_mm", "Height-map points lower than this above the belt are left out (stereo noise on "
       "the belt, mm)", 0.0, 200.0),
    _p("surface_own_region", "With obstacle_model height_map, the own region's height-map points (outside the "
       "stalk band) join the fitted own berries (a berry the fit missed or misplaced; another cluster's berries "
       "in the same region)"),
    _p("stalk_polyline_mm", "The seen stalk given to the planner follows its detected pixels with a point about "
       "every this (mm), so a bent stalk's local heading sets the jaw's yaw; 0 = the straight line A-B (, E)",
       0.0, 50.0),
)


@dataclass(frozen=True)
class JawDims:
    """The jaw in metres: finger length l, opening w, finger width g (config/gripper.yaml is in mm)."""

    length: float
    opening: float
    finger: float

    @staticmethod
    def of(gripper: Any) -> JawDims:
        """From any gripper geometry with finger_length_mm, opening_width_mm, finger_width_mm (the one
        place that reads the gripper type, so it can follow a shared gripper class)."""
        try:
            dims = JawDims(float(gripper.finger_length_mm) / 1000.0, float(gripper.opening_width_mm) / 1000.0,
                           float(gripper.finger_width_mm) / 1000.0)
        except AttributeError as exc:
            raise ValueError(f"plan_grasp: gripper {gripper!r} lacks a finger/opening dimension ({exc})") from exc
        if not all(math.isfinite(v) and v > 0 for v in (dims.length, dims.opening, dims.finger)):
            raise ValueError(f"plan_grasp: gripper dimensions must be positive, got {dims}")
        return dims


@dataclass(frozen=True)
class PoseMargins:
    """Predicted margins of one pose (mm): what the outcome model would measure."""

    held_mm: float                   # stalk length between the fingers
    own_clearance_mm: float          # finger sweep to the nearest own berry surface (inf: none within reach)
    neighbour_clearance_mm: float    # ... to the nearest neighbour berry surface
    underside_mm: float              # stalk underside above the belt

    def as_dict(self) -> dict[str, float]:
        return {"held_mm": self.held_mm, "own_clearance_mm": self.own_clearance_mm,
                "neighbour_clearance_mm": self.neighbour_clearance_mm, "underside_mm": self.underside_mm}


@dataclass(frozen=True)
class GraspAlternative:
    """A retry pose: a candidate other than the chosen one, in the planner's score order."""

    point: np.ndarray                # world, m
    yaw: float                       # rad, wrapped to (-pi/2, pi/2]
    score: float                     # mm, as GraspPlan.score (< 0: misses a margin)
    acceptable: bool
    arc_mm: float = 0.0
    yaw_offset_deg: float = 0.0


@dataclass(frozen=True)
class GraspPlan:
    """The chosen pose, its predicted margins, and whether it is acceptable (else why not).

    When no candidate is acceptable, point/yaw are still the best-scoring candidate (the least
    bad), so a caller that must try something can; `acceptable` is False and `reason` says why."""

    acceptable: bool
    point: np.ndarray                # world, m
    yaw: float                       # rad, heading of the jaw's long axis, wrapped to (-pi/2, pi/2]
    margins: PoseMargins
    score: float                     # mm: the tightest weighted, capped excess (< 0: not acceptable)
    reason: str = ""
    arc_mm: float = 0.0              # distance of the point from A along the stalk
    yaw_offset_deg: float = 0.0      # offset from the local stalk heading
    predicted_failure: str = ""      # what the outcome model is expected to say, "" = success
    candidates: int = 0
    stalk_length_mm: float = 0.0
    all_margins: np.ndarray = field(default=None, repr=False)   # (candidates, 4) mm, MARGIN_NAMES order
    alternatives: tuple[GraspAlternative, ...] = ()              # retry poses, best first (distinct_alternatives)
    ranked: tuple[GraspAlternative, ...] = field(default=(), repr=False)   # every candidate, best first


def _wrap_half_turn(yaw: np.ndarray) -> np.ndarray:
    """Yaw wrapped to (-pi/2, pi/2]: the two-finger jaw is symmetric (factors.grasp_yaw's convention)."""
    y = np.mod(np.asarray(yaw, dtype=float) + math.pi / 2, math.pi) - math.pi / 2
    return np.where(y <= -math.pi / 2 + 1e-12, y + math.pi, y)


def _as_points(name: str, value: Any, min_rows: int = 0) -> np.ndarray:
    arr = np.asarray(value if value is not None else np.zeros((0, 3)), dtype=float)
    if arr.size == 0:
        arr = arr.reshape(0, 3)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) < min_rows:
        raise ValueError(f"plan_grasp: {name} must be an (n, 3) array of points (n >= {min_rows}), "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"plan_grasp: {name} has non-finite values")
    return arr


def _as_radii(name: str, value: Any, n: int) -> np.ndarray:
    arr = np.asarray(value if value is not None else np.zeros(0), dtype=float).reshape(-1)
    if len(arr) != n:
        raise ValueError(f"plan_grasp: {name} has {len(arr)} radii for {n} centres")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"plan_grasp: {name} must be finite radii >= 0")
    return arr


def _point_at(line: np.ndarray, cum: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths `s` along the polyline (cum: arc length at each vertex)."""
    return np.column_stack([np.interp(s, cum, line[:, k]) for k in range(3)])


def _sweep_clearance(px: np.ndarray, py: np.ndarray, tip_z: np.ndarray, cos_y: np.ndarray, sin_y: np.ndarray,
                     centres: np.ndarray, radii: np.ndarray, half_len: float, half_across: float) -> np.ndarray:
    """Per candidate: least distance from a berry sphere's surface to the swept finger prism (m);
    inf without berries. Same test as JawGeometry.swept_hits (hit when the distance is < 0)."""
    if len(centres) == 0:
        return np.full(len(px), np.inf)
    dx = centres[None, :, 0] - px[:, None]
    dy = centres[None, :, 1] - py[:, None]
    u = dx * cos_y[:, None] + dy * sin_y[:, None]
    v = -dx * sin_y[:, None] + dy * cos_y[:, None]
    du = np.maximum(np.abs(u) - half_len, 0.0)
    dv = np.maximum(np.abs(v) - half_across, 0.0)
    dz = np.maximum(tip_z[:, None] - centres[None, :, 2], 0.0)
    return (np.sqrt(du**2 + dv**2 + dz**2) - radii[None, :]).min(axis=1)


def plan_grasp(stalk: Any, gripper: Any, *, own_centres: Any = None, own_radii: Any = None,
               neighbour_centres: Any = None, neighbour_radii: Any = None, belt_z: float = 0.0,
               stalk_radius: float | None = None, config: GraspPlannerConfig | None = None) -> GraspPlan:
    """The grasp pose along `stalk` that best keeps the gripper's margins.

    stalk: (k, 3) centre-line polyline in the belt/world frame (m), A (free end) first, then to B
    (and on to E for a stalk with a node). own_* / neighbour_*: berry bounding spheres (centres (n, 3)
    m, radii (n,) m) of this cluster and of the others. belt_z: belt height (m). stalk_radius: m
    (default config.stalk_radius_mm). gripper: anything with finger_length_mm, opening_width_mm,
    finger_width_mm. Raises ValueError naming a malformed input."""
    cfg = config or GraspPlannerConfig()
    jaw = JawDims.of(gripper)
    line = _as_points("stalk", stalk, min_rows=2)
    own_c = _as_points("own_centres", own_centres)
    own_r = _as_radii("own_radii", own_radii, len(own_c)) * cfg.collision_radius_scale
    nb_c = _as_points("neighbour_centres", neighbour_centres)
    nb_r = _as_radii("neighbour_radii", neighbour_radii, len(nb_c)) * cfg.collision_radius_scale
    if not math.isfinite(float(belt_z)):
        raise ValueError(f"plan_grasp: belt_z must be finite, got {belt_z!r}")
    r_s = cfg.stalk_radius_mm / 1000.0 if stalk_radius is None else float(stalk_radius)
    if not (math.isfinite(r_s) and r_s >= 0):
        raise ValueError(f"plan_grasp: stalk_radius must be a finite number >= 0, got {stalk_radius!r}")

    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(cum[-1])
    if total < 1e-6:
        mid = line.mean(axis=0)
        empty = PoseMargins(0.0, math.inf, math.inf, (float(mid[2]) - r_s - belt_z) * 1000.0)
        return GraspPlan(False, mid, 0.0, empty, -math.inf, "the stalk has no length: nothing to hold",
                         predicted_failure="stalk_too_short", stalk_length_mm=0.0)

    # berries that cannot bind: farther (xy) from the stalk's box than the jaw's half-diagonal + their radius
    # + cap + safety never lower a capped score, so they are left out (a clearance of inf: none within reach)
    half_diag = math.hypot(jaw.length / 2.0, jaw.opening / 2.0 + jaw.finger)
    lo, hi = line[:, :2].min(axis=0), line[:, :2].max(axis=0)
    slack = half_diag + (cfg.margin_cap_mm + cfg.berry_safety_mm) / 1000.0

    def within_reach(c: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = np.linalg.norm(np.maximum(np.maximum(lo - c[:, :2], c[:, :2] - hi), 0.0), axis=1)
        keep = d - r <= slack
        return c[keep], r[keep]

    own_c, own_r = within_reach(own_c, own_r)
    nb_c, nb_r = within_reach(nb_c, nb_r)

    # candidates: n points along the stalk x m yaw offsets, flattened point-major
    s = np.linspace(0.0, total, cfg.candidates_along_stalk)
    pts = _point_at(line, cum, s)
    quarter = jaw.length / 4.0
    ahead = _point_at(line, cum, np.minimum(s + quarter, total))
    behind = _point_at(line, cum, np.maximum(s - quarter, 0.0))
    chord = ahead[:, :2] - behind[:, :2]
    heading = np.arctan2(chord[:, 1], chord[:, 0])      # local stalk heading over the middle half of the jaw
    offsets = np.radians(np.asarray(cfg.yaw_offsets_deg, dtype=float))
    n_pts, n_yaw = len(s), len(offsets)
    yaw = (heading[:, None] + offsets[None, :]).reshape(-1)
    p = np.repeat(pts, n_yaw, axis=0)
    cos_y, sin_y = np.cos(yaw), np.sin(yaw)
    half_len, gap_half = jaw.length / 2.0, jaw.opening / 2.0

    # held: stalk samples inside the closed jaw's rectangle (the judge's held_length)
    spacing = cfg.sample_spacing_mm / 1000.0
    k = max(2, math.ceil(total / spacing) + 1)
    ss = np.linspace(0.0, total, k)
    samples = _point_at(line, cum, ss)
    w_s = np.full(k, total / (k - 1))
    w_s[[0, -1]] *= 0.5                                   # trapezoid weights: the samples sum to the length
    dx = samples[None, :, 0] - p[:, 0:1]
    dy = samples[None, :, 1] - p[:, 1:2]
    u = dx * cos_y[:, None] + dy * sin_y[:, None]
    v = -dx * sin_y[:, None] + dy * cos_y[:, None]
    held = ((np.abs(u) <= half_len) & (np.abs(v) <= gap_half)) @ w_s

    tip_z = p[:, 2] - r_s - cfg.finger_tip_margin_mm / 1000.0
    half_across = gap_half + jaw.finger
    own = (_sweep_clearance(p[:, 0], p[:, 1], tip_z, cos_y, sin_y, own_c, own_r, half_len, half_across)
           if cfg.check_own_berries else np.full(len(p), np.inf))
    nb = _sweep_clearance(p[:, 0], p[:, 1], tip_z, cos_y, sin_y, nb_c, nb_r, half_len, half_across)
    underside = p[:, 2] - r_s - belt_z

    margins = np.column_stack([held, own, nb, underside]) * 1000.0          # mm
    excess = margins - np.array([cfg.min_held_stalk_mm, 0.0, 0.0, cfg.min_stalk_clearance_mm])
    safety = cfg.safety()
    ok = excess >= safety                                                     # per margin
    weights = cfg.weights()
    capped = weights * np.minimum(excess - safety, cfg.margin_cap_mm)
    capped = np.where(weights > 0, capped, np.where(ok, 0.0, -1.0))           # weight 0: pass/fail only
    score = capped.min(axis=1)
    total_capped = capped.sum(axis=1)
    arc = np.repeat(s, n_yaw)
    off = np.tile(offsets, n_pts)
    order = np.lexsort((np.abs(arc - total / 2.0), np.abs(off), -np.round(total_capped, 6), -np.round(score, 6)))
    best = int(order[0])

    m = margins[best]
    pose_margins = PoseMargins(float(m[0]), float(m[1]), float(m[2]), float(m[3]))
    acceptable = bool(ok[best].all())
    reason = "" if acceptable else _why_not(margins, ok, best, cfg)
    failure = ""
    if m[2] < 0.0:
        failure = "finger_collision"
    elif m[3] < cfg.min_stalk_clearance_mm:
        failure = "stalk_too_low"
    elif m[0] < cfg.min_held_stalk_mm or m[1] < 0.0:
        failure = "stalk_too_short"
    wrapped = _wrap_half_turn(yaw)
    all_ok = ok.all(axis=1)
    ranked = tuple(GraspAlternative(p[i].copy(), float(wrapped[i]), float(score[i]), bool(all_ok[i]),
                                    float(arc[i]) * 1000.0, float(math.degrees(off[i]))) for i in order)
    chosen = (p[best].copy(), float(wrapped[best]))
    return GraspPlan(
        acceptable=acceptable, point=chosen[0], yaw=chosen[1], margins=pose_margins,
        score=float(score[best]), reason=reason, arc_mm=float(arc[best]) * 1000.0,
        yaw_offset_deg=float(math.degrees(off[best])), predicted_failure=failure, candidates=len(p),
        stalk_length_mm=total * 1000.0, all_margins=margins,
        alternatives=distinct_alternatives(ranked, [chosen], cfg), ranked=ranked,
    )



def distinct_alternatives(ranked: Any, taken: Any, cfg: GraspPlannerConfig) -> tuple[GraspAlternative, ...]:
    """Up to cfg.alternatives poses of `ranked` (best first), each differing from every pose of `taken`
    ((point, yaw) pairs: the published one) and from every alternative before it by more than
    alternative_min_shift_mm in the point or alternative_min_yaw_deg in yaw; with alternative_scope
    acceptable only poses that keep every margin. Why distinct: a retry the robot would call a repeat of
    the failed pose (cycle.retry_min_shift / retry_min_yaw_deg) is worth nothing."""
    shift = cfg.alternative_min_shift_mm / 1000.0
    turn = math.radians(cfg.alternative_min_yaw_deg)
    kept: list[tuple[np.ndarray, float]] = [(np.asarray(q, dtype=float), float(y)) for q, y in taken]
    out: list[GraspAlternative] = []
    for cand in ranked:
        if len(out) >= cfg.alternatives:
            break
        if cfg.alternative_scope == "acceptable" and not cand.acceptable:
            continue
        if all(float(np.linalg.norm(cand.point - q)) > shift or jaw_yaw_gap(cand.yaw, y) > turn for q, y in kept):
            out.append(cand)
            kept.append((cand.point, cand.yaw))
    return tuple(out)


def _why_not(margins: np.ndarray, ok: np.ndarray, best: int, cfg: GraspPlannerConfig) -> str:
    """One sentence: the margins no candidate keeps, else those the best candidate misses."""
    need = [cfg.min_held_stalk_mm + cfg.held_safety_mm, cfg.berry_safety_mm, cfg.berry_safety_mm,
            cfg.min_stalk_clearance_mm + cfg.belt_safety_mm]
    texts = [
        lambda v, n: f"the stalk is too short: at most {v:.1f} mm of it fits between the fingers, {n:.1f} mm needed",
        lambda v, n: f"the fingers reach the cluster's own berries (best clearance {v:.1f} mm, {n:.1f} mm needed)",
        lambda v, n: f"the fingers sweep through a neighbour's berries (best clearance {v:.1f} mm, "
                     f"{n:.1f} mm needed)",
        lambda v, n: f"the stalk lies too low (underside at most {v:.1f} mm above the belt, {n:.1f} mm needed)",
    ]
    nowhere = [k for k in range(4) if not ok[:, k].any()]
    if nowhere:
        return "; ".join(texts[k](float(margins[:, k].max()), need[k]) for k in nowhere)
    missed = [k for k in range(4) if not ok[best, k]]
    return ("no pose keeps every margin at once; the best one misses: "
            + "; ".join(texts[k](float(margins[best, k]), need[k]) for k in missed))

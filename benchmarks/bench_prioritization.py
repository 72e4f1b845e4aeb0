"""Decision quality of the grasp order: improved FCE vs the existing FCE vs a random floor, on true factors.

Usage:
    python benchmarks/bench_prioritization.py [--batches N] [--seed S] [--families a,b,...]
        [--orderings expected_grade,max_membership,assignment] [--exhaustive-max K]
        [--noise-samples K] [--render-width W] [--tool-pose x,y,z,yaw] [--evaluator-config F]
        [--calibrated-config F|none] [--robot-config F] [--gripper-config F] [--camera-config F]
        [--travel-reference robot|start] [--set OPTION=VALUE ...] [--factor-analysis] [--perceived N]
        [--perception-config F] [--per-batch] [--write-dataset FILE] [--json]
    python benchmarks/bench_prioritization.py --perceived-dataset FILE [--perceived-states K] [--seed S,...]
        [--batches N] [--families a,b,...]

Methods: improved (hand-set judgements of --evaluator-config, default config/evaluator.yaml; its
first --orderings rule, more rules as improved/<rule>), improved_calibrated (the judgements of
--calibrated-config, default config/evaluator_calibrated.yaml when it exists; `none` to skip),
existing and existing_calibrated (the existing FCE of the same two files: the calibrated file also
carries its fitted ranges), random (seeded), reference (the oracle order itself).

For each scene family and batch (world = scene_generator.generate_batch(family, seed, batch)):
the true factors of every cluster (true_factors.cluster_true_factors; e24 from a label-only
render at --render-width), the reference order (priority_oracle.oracle_order, from the world and
the outcome model), the order of each method (improved FCE with each ordering rule, existing FCE,
a seeded random order), then the picks of that order simulated with the outcome model (each pick
changes the world; priority_oracle.simulate_order). Printed per family and method:
  AP  = CO / (ER + CO) (article Eq 34-35): a cluster is correct (CO) when its priority equals the
        oracle's, an error (ER) otherwise; mean AP over the families;
  tau = Kendall's tau against the oracle order (mean over batches; a softer agreement measure);
  first = share of batches whose first pick is the oracle's first pick;
  safe1 = first-pick safety: share of batches whose rank-1 target succeeds without damage when picked
        first, among the batches where such a pick exists (order_metrics.first_pick_safety);
  ok %  = successful picks / attempts; dmg = clusters damaged; faults = failed picks whose cause
        was removed later in the same order (the cluster came too early);
  eval ms = evaluator time per frame (median).
--factor-analysis adds, per family and leaf, the mean within-frame agreement (Kendall tau over the
pairs the factor separates) between sorting by that factor alone (effect-adjusted) and the oracle,
beside the leaf's weight in each method: a heavy leaf with a low or negative agreement is what
drives wrong orders. --set overrides an evaluator option for both FCE methods (e.g.
--set pose_difference=magnitude) without touching config/evaluator.yaml.
--perceived N also runs the first N batches of each family through perception (full-resolution
stereo render, grasp_fce_perception.pipeline.extract_factors): each FCE ranks what perception
found, detections are assigned to world clusters by label overlap (duplicates and detections on
the belt are false detections and are skipped: the robot would only fail to find them), the picks
use the PERCEIVED grasp poses, clusters perception missed are never attempted (and ranked last, in id
order, for the AP).
--write-dataset FILE writes every batch run as a calibration data set for fce_calibrate (true
factors, the reference order, and each cluster's outcome if it were picked first: success / damaged
/ failed; group "seed<S>").
--perceived-dataset FILE only writes a data set of what the closed-loop line sees and logs, and stops:
per batch and seed the pile and (--perceived-states K) the piles after 1..K-1 clean picks, rendered
at full resolution and run through perception; per frame the PERCEIVED factors of every detection and
the outcome /robot/pick_outcome would report if the line picked that detection first at its perceived
grasp pose (the robot matches the target by its grasp point, robot.yaml match_mode; a false detection
gets what the robot then finds). No reference order (detections are not world clusters): calibrate it
with --objective first_pick or outcomes. --json prints one JSON object as the last stdout line:
{"methods": {name: {"mean_ap", "first_pick_safety", "ok_rate", ...}}, "comparisons": {...}}.
Reproducible: the same options give the same figures (the options are printed first).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("grasp_fce_robot_sim", "grasp_fce_perception", "grasp_fce_evaluator"):
    sys.path.insert(0, str(ROOT / "src" / _pkg))
sys.path.insert(0, str(ROOT / "benchmarks"))  # progress, plots (also when loaded by file path)

from progress import Progress  # noqa: E402

from grasp_fce_evaluator.calibration_data import frame_record, write_dataset  # noqa: E402
from grasp_fce_evaluator.cli import strict_json  # noqa: E402
from grasp_fce_evaluator.evaluator import FceEvaluator  # noqa: E402
from grasp_fce_evaluator.model_config import load_parameter_file  # noqa: E402
from grasp_fce_evaluator.order_metrics import (  # noqa: E402
    correct_count,
    first_pick_safe,
    kendall_tau,
    paired_bootstrap,
)
from grasp_fce_evaluator.settings import settings_from_mapping  # noqa: E402
from grasp_fce_perception.factors import GripperGeometry, ToolPose  # noqa: E402
from grasp_fce_perception.stereo_camera_model import StereoCameraModel  # noqa: E402
from grasp_fce_robot_sim.robot.priority_oracle import (  # noqa: E402
    OracleConfig,
    OrderOutcome,
    oracle_order,
    simulate_order,
    true_grasp_poses,
)
from grasp_fce_robot_sim.robot.robot_config import RobotConfig, load_robot_config  # noqa: E402
from grasp_fce_robot_sim.world.renderer import RenderOptions, StereoRenderer  # noqa: E402
from grasp_fce_robot_sim.world.scene_generator import generate_batch  # noqa: E402
from grasp_fce_robot_sim.world.true_factors import cluster_true_factors  # noqa: E402

FAMILIES = ("position_constraints", "cluster_features", "stalk_features", "robot_pose")
ORDERINGS = ("expected_grade", "max_membership", "assignment")
DEFAULT_CALIBRATED = ROOT / "config" / "evaluator_calibrated.yaml"


@dataclass
class BenchContext:
    """Everything a batch needs: evaluators per method name, robot, camera, oracle settings."""

    evaluators: dict[str, FceEvaluator]
    robot: RobotConfig
    gripper: GripperGeometry
    camera: StereoCameraModel
    renderer: StereoRenderer
    oracle: OracleConfig
    tool: ToolPose
    seed: int


@dataclass
class MethodRecord:
    order: list[int]
    outcome: OrderOutcome
    eval_seconds: float = 0.0
    leaf_contributions: np.ndarray | None = None   # (clusters, leaves): weight x expected desirability


@dataclass
class BatchRecord:
    family: str
    batch: int
    ids: list[int]
    oracle: MethodRecord
    oracle_method: str
    methods: dict[str, MethodRecord] = field(default_factory=dict)
    nan_filled: int = 0
    values: np.ndarray | None = None      # true factors, rows in `ids` order
    first_outcomes: dict[int, str] = field(default_factory=dict)   # id -> outcome if picked first

    @property
    def clean(self) -> set[int]:
        """Clusters whose pick, taken first from the pile as it lies, succeeds without damage."""
        return {cid for cid, o in self.first_outcomes.items() if o == "success"}


def _evaluator(path: Path, overrides: dict[str, object] | None) -> FceEvaluator:
    flat = dict(load_parameter_file(path))
    flat.update(overrides or {})
    return FceEvaluator.from_parameters(flat, settings_from_mapping(flat))


def make_context(seed: int = 1, orderings: Sequence[str] = ORDERINGS, evaluator_config: Path | None = None,
                 robot_files: Sequence[Path] = (), camera_config: Path | None = None,
                 oracle: OracleConfig | None = None, render_width: int = 320,
                 tool: ToolPose | None = None, overrides: dict[str, object] | None = None,
                 calibrated_config: Path | None = None) -> BenchContext:
    """Evaluators: improved (first ordering rule; improved/<rule> for the others) and existing from
    `evaluator_config`; improved_calibrated and existing_calibrated from `calibrated_config` if given."""
    base = _evaluator(evaluator_config or ROOT / "config" / "evaluator.yaml", overrides)
    evaluators = {}
    for k, rule in enumerate(orderings):
        name = "improved" if k == 0 else f"improved/{rule}"
        evaluators[name] = base.with_settings(base.settings.replace(method="improved_fce", ordering=rule, grades=0))
    evaluators["existing"] = base.with_settings(base.settings.replace(method="existing_fce"))
    if calibrated_config is not None:
        cal = _evaluator(calibrated_config, overrides)
        evaluators["improved_calibrated"] = cal.with_settings(cal.settings.replace(
            method="improved_fce", ordering=orderings[0] if orderings else "expected_grade", grades=0))
        evaluators["existing_calibrated"] = cal.with_settings(cal.settings.replace(method="existing_fce"))
    robot = load_robot_config(*robot_files) if robot_files else RobotConfig()
    gripper = robot.gripper     # the one GripperGeometry (grasp_fce_common.gripper)
    camera = StereoCameraModel.load(camera_config) if camera_config else StereoCameraModel.default()
    height = max(1, round(render_width * camera.height / camera.width))
    renderer = StereoRenderer(camera, RenderOptions(width=render_width, height=height, shadows=False,
                                                    ambient_occlusion=False, noise=False, lighting_variation=False,
                                                    render_right=False))
    home = robot.path.home
    oracle = oracle or OracleConfig(start=tuple(home), match_tolerance=robot.cycle.grasp_match_tolerance,
                                    match_mode=robot.cycle.match_mode, seed=seed)
    return BenchContext(evaluators, robot, gripper, camera, renderer, oracle,
                        tool or ToolPose(float(home[0]), float(home[1]), float(home[2]), 0.0), seed)


def factor_table(world: object, ctx: BenchContext) -> tuple[list[int], np.ndarray, int]:
    """True factors (rows: cluster ids ascending). A NaN (undefined: e21/e22 of a stalk seen end-on, e24 of
    a cluster outside the view) becomes the frame's least desirable value of that factor, counted."""
    frame = ctx.renderer.render(world)
    ids = sorted(world.clusters)
    rows = []
    for cid in ids:
        vis = float(frame.visible_area_px.get(cid, 0))
        tot = float(frame.total_area_px.get(cid, 0))
        rows.append(cluster_true_factors(world, cid, ctx.gripper, frame.camera, vis, tot or None, ctx.tool))
    values = np.array(rows, dtype=float)
    effects = next(iter(ctx.evaluators.values())).model.effects
    bad = ~np.isfinite(values)
    for col in np.nonzero(bad.any(axis=0))[0]:
        good = values[~bad[:, col], col]
        worst = 0.0 if good.size == 0 else (good.min() if effects[col] > 0 else good.max())
        values[bad[:, col], col] = worst
    return ids, values, int(bad.sum())


def run_batch(family: str, batch: int, ctx: BenchContext) -> BatchRecord:
    """One batch: world, true factors, oracle, each method's order and its simulated picks."""
    world = generate_batch(family, ctx.seed, batch)
    grasps = true_grasp_poses(world, ctx.gripper)
    r = ctx.robot
    oracle = oracle_order(world, r.gripper, r.outcome, grasps, ctx.oracle, r.path)
    ids, values, nan_filled = factor_table(world, ctx)
    rec = BatchRecord(family, batch, ids, MethodRecord(list(oracle.order), oracle), oracle.method,
                      nan_filled=nan_filled, values=values,
                      first_outcomes=first_pick_outcomes(world, ids, grasps, ctx))
    for name, ev in ctx.evaluators.items():
        t0 = time.perf_counter()
        result = ev.evaluate(values)
        dt = time.perf_counter() - t0
        order = [ids[int(i)] for i in result.order]
        leaf_part = np.asarray(result.contributions)[:, -len(ev.leaves):]
        rec.methods[name] = MethodRecord(order, simulate_order(world, order, grasps, r.gripper, r.outcome,
                                                               ctx.oracle, r.path), dt, leaf_part)
    rng = np.random.default_rng([ctx.seed & 0xFFFFFFFF, batch, 0x72616E64])
    order = [int(c) for c in rng.permutation(ids)]
    rec.methods["random"] = MethodRecord(order, simulate_order(world, order, grasps, r.gripper, r.outcome,
                                                               ctx.oracle, r.path))
    rec.methods["reference"] = MethodRecord(list(oracle.order), simulate_order(
        world, oracle.order, grasps, r.gripper, r.outcome, ctx.oracle, r.path))
    return rec


def first_pick_outcomes(world: object, ids: Sequence[int], grasps: dict, ctx: BenchContext) -> dict[int, str]:
    """What /robot/pick_outcome would report for each cluster if it were picked first from this pile:
    success (no other cluster falls), damaged (it succeeds but others fall), failed."""
    r = ctx.robot
    out = {}
    for cid in ids:
        step = simulate_order(world, [cid], grasps, r.gripper, r.outcome, ctx.oracle, r.path, partial=True).steps[0]
        out[int(cid)] = "failed" if not step.success else ("damaged" if step.damaged else "success")
    return out


@dataclass
class PerceivedRecord:
    """One batch through perception: per method the order (world ids; missed clusters last) and picks."""

    family: str
    batch: int
    ids: list[int]
    oracle_order: list[int]
    detected: int
    false_detections: int
    orders: dict[str, list[int]] = field(default_factory=dict)
    outcomes: dict[str, OrderOutcome] = field(default_factory=dict)
    perception_seconds: float = 0.0


def run_perceived_batch(family: str, batch: int, ctx: BenchContext, perception_cfg: object) -> PerceivedRecord:
    """Render the batch at full resolution, extract the factors with perception, rank and pick."""
    from grasp_fce_perception.pipeline import extract_factors
    from grasp_fce_robot_sim.robot.priority_oracle import GraspPose

    world = generate_batch(family, ctx.seed, batch)
    r = ctx.robot
    oracle = oracle_order(world, r.gripper, r.outcome, true_grasp_poses(world, ctx.gripper), ctx.oracle, r.path)
    frame = StereoRenderer(ctx.camera).render(world)
    t0 = time.perf_counter()
    obs = extract_factors(frame.left, frame.right, frame.camera, ctx.gripper, ctx.tool, perception_cfg)
    dt = time.perf_counter() - t0
    ids = sorted(world.clusters)
    world_id = match_detections(obs, frame.label_left)
    false_det = world_id.count(0)
    rec = PerceivedRecord(family, batch, ids, list(oracle.order), len(set(world_id) - {0}), false_det,
                          perception_seconds=dt)
    grasps = {cid: GraspPose(np.asarray(o.grasp_point, float), float(o.grasp_yaw))
              for cid, o in zip(world_id, obs, strict=True) if cid}
    missed = [cid for cid in ids if cid not in grasps]
    for name in ("improved", "improved_calibrated", "existing", "existing_calibrated"):
        if name not in ctx.evaluators:
            continue
        if obs:
            values = np.array([o.values for o in obs], dtype=float)
            result = ctx.evaluators[name].evaluate(values)
            targeted = [world_id[int(i)] for i in result.order if world_id[int(i)]]
        else:
            targeted = []
        rec.orders[name] = targeted + missed
        rec.outcomes[name] = simulate_order(world, targeted, grasps, r.gripper, r.outcome, ctx.oracle, r.path,
                                            partial=True)
    return rec


def match_detections(obs: Sequence[object], label_left: np.ndarray) -> list[int]:
    """The world cluster each detection is: the label its outline overlaps most (0 = the belt, or a
    duplicate of a cluster an earlier detection already took: a false detection)."""
    import cv2

    world_id: list[int] = []
    seen: set[int] = set()
    for o in obs:
        u, v = o.contour[:, 0], o.contour[:, 1]
        box = label_left[max(0, v.min()):v.max() + 1, max(0, u.min()):u.max() + 1]
        inside = np.zeros_like(box, dtype=np.uint8)
        cv2.fillPoly(inside, [np.stack([u - max(0, u.min()), v - max(0, v.min())], axis=1).astype(np.int32)], 1)
        labels, counts = np.unique(box[(inside > 0) & (box > 0)], return_counts=True)
        cid = int(labels[np.argmax(counts)]) if len(labels) else 0
        if cid in seen:
            cid = 0
        seen.add(cid)
        world_id.append(cid)
    return world_id


def perceived_outcome(world: object, point: np.ndarray, yaw: float, ctx: BenchContext) -> str:
    """What /robot/pick_outcome reports when the line picks this target first from `world` at the perceived
    grasp pose: the robot finds the cluster by the grasp point (robot.yaml match_mode), as in the line."""
    import copy

    from grasp_fce_robot_sim.robot.grasp_outcome import execute_grasp

    r = ctx.robot
    out = execute_grasp(copy.deepcopy(world), 0, np.asarray(point, dtype=float), float(yaw), r.gripper, r.outcome,
                        match_tolerance=ctx.oracle.match_tolerance, match_mode=ctx.oracle.match_mode)
    return "failed" if not out.success else ("damaged" if out.damaged else "success")


def perceived_frames(family: str, batch: int, ctx: BenchContext, perception_cfg: object,
                     states: int) -> list[dict]:
    """Calibration frames as the closed-loop line sees them: the pile of batch `batch` and, for states > 1,
    the piles after 1 .. states-1 clean picks (a seeded random one of the clusters the outcome model
    picks cleanly), each rendered at full resolution and run through perception. Per frame the
    PERCEIVED factors of every detection (ids 1..m, perception's own numbering) and the outcome the line
    would log if it picked that detection first at its perceived grasp pose (false detections included:
    the robot's match by grasp point decides what happens)."""
    import copy

    from grasp_fce_perception.pipeline import extract_factors
    from grasp_fce_robot_sim.robot.grasp_outcome import execute_grasp

    r = ctx.robot
    world = copy.deepcopy(generate_batch(family, ctx.seed, batch))
    grasps = true_grasp_poses(world, ctx.gripper)
    rng = np.random.default_rng([ctx.seed & 0xFFFFFFFF, batch, 0x7374617465])
    renderer = StereoRenderer(ctx.camera)
    leaves = next(iter(ctx.evaluators.values())).leaves
    out = []
    for state in range(states):
        if not world.clusters:
            break
        frame = renderer.render(world)
        obs = extract_factors(frame.left, frame.right, frame.camera, ctx.gripper, ctx.tool, perception_cfg)
        if len(obs) >= 2:
            ids = list(range(1, len(obs) + 1))
            values = np.array([o.values for o in obs], dtype=float)
            outcomes = {k: perceived_outcome(world, o.grasp_point, o.grasp_yaw, ctx) for k, o in zip(ids, obs,
                                                                                                   strict=True)}
            if np.all(np.isfinite(values)):
                out.append(frame_record(f"perceived/{family}/{ctx.seed}/{batch}/{state}", f"seed{ctx.seed}", ids,
                                        values, leaves, None, outcomes))
        first = first_pick_outcomes(world, sorted(world.clusters), grasps, ctx)
        clean = sorted(c for c, o in first.items() if o == "success")
        if not clean:
            break
        cid = int(rng.choice(clean))
        g = grasps[cid]
        execute_grasp(world, cid, g.point, g.yaw, r.gripper, r.outcome, match_tolerance=ctx.oracle.match_tolerance,
                      match_mode="id")
    return out


def print_perceived(records: dict[str, list[PerceivedRecord]]) -> None:
    print("\non PERCEIVED factors (perception pipeline on full-resolution renders; perceived grasp poses):")
    head = f"{'family':22s} {'method':24s} {'AP %':>6s} {'ok/clusters':>12s} {'dmg':>4s} {'found':>6s} {'false':>5s} " \
           f"{'percept s':>9s}"
    print(head)
    print("-" * len(head))
    for fam, recs in records.items():
        total = sum(len(r.ids) for r in recs)
        for name in recs[0].orders if recs else []:
            co = sum(correct_count(r.orders[name], r.oracle_order) for r in recs)
            ok = sum(r.outcomes[name].successes for r in recs)
            dmg = sum(len(r.outcomes[name].damaged) for r in recs)
            found = sum(r.detected for r in recs)
            false = sum(r.false_detections for r in recs)
            t = statistics.median(r.perception_seconds for r in recs)
            print(f"{fam:22s} {name:24s} {100 * co / total:6.2f} {ok:>5d}/{total:<6d} {dmg:4d} {found:>3d}/{total:<3d}"
                  f"{false:5d} {t:9.2f}")


def precision(records: Sequence[BatchRecord], method: str) -> float:
    """AP_i = CO_i / (ER_i + CO_i) (Eq 35) over all clusters of the records."""
    co = sum(correct_count(r.methods[method].order, r.oracle.order) for r in records)
    total = sum(len(r.ids) for r in records)
    return co / total if total else float("nan")


def factor_agreement(values: np.ndarray, ids: Sequence[int], reference: Sequence[int], effect: float) -> float:
    """Kendall tau over the pairs this factor separates: +1 when sorting by the factor's desirability
    (larger first for effect +1, smaller first for -1) always agrees with the reference; NaN if it
    separates no pair."""
    pos = {cid: k for k, cid in enumerate(reference)}
    u = effect * np.asarray(values, dtype=float)
    conc = disc = 0
    for i in range(len(ids)):
        for j in range(i + 1, len(ids)):
            if u[i] == u[j]:
                continue
            first_by_factor = i if u[i] > u[j] else j
            other = j if first_by_factor == i else i
            if pos[ids[first_by_factor]] < pos[ids[other]]:
                conc += 1
            else:
                disc += 1
    return (conc - disc) / (conc + disc) if conc + disc else float("nan")


def print_factor_analysis(by_family: dict[str, list[BatchRecord]], ctx: BenchContext) -> None:
    improved_name = "improved"
    improved = ctx.evaluators[improved_name]
    existing = ctx.evaluators["existing"]
    leaves = improved.leaves
    effects = improved.model.effects
    records = [r for recs in by_family.values() for r in recs if len(r.ids) > 1]

    def influence(method: str) -> np.ndarray:
        spans = [np.ptp(r.methods[method].leaf_contributions, axis=0) for r in records]
        return np.mean(spans, axis=0) if spans else np.full(len(leaves), np.nan)

    infl_i, infl_e = influence(improved_name), influence("existing")
    print("\nfactor agreement with the oracle (mean within-frame tau over the pairs the factor separates), "
          "leaf weights, and influence\n(mean within-frame range of the leaf's contribution to the score, "
          "all families) of the improved and existing FCE")
    fams = list(by_family)
    print(f"{'leaf':9s} {'effect':>6s} {'w_impr':>7s} {'w_exist':>7s} {'inf_imp':>7s} {'inf_ex':>7s} "
          + " ".join(f"{f[:14]:>14s}" for f in fams))
    for k, leaf in enumerate(leaves):
        cells = []
        for fam in fams:
            taus = [factor_agreement(r.values[:, k], r.ids, r.oracle.order, effects[k]) for r in by_family[fam]]
            taus = [t for t in taus if not math.isnan(t)]
            cells.append(f"{statistics.fmean(taus):+14.3f}" if taus else f"{'-':>14s}")
        w_i, w_e = improved.leaf_weights[k], existing.baseline_leaf_weights[k]
        print(f"{leaf:9s} {int(effects[k]):+6d} {w_i:7.3f} {w_e:7.3f} {infl_i[k]:7.3f} {infl_e[k]:7.3f} "
              + " ".join(cells))


def ap_difference(records: Sequence[BatchRecord], method: str, baseline: str, resamples: int = 2000,
                  seed: int = 0) -> tuple[float, float, float]:
    """AP(method) - AP(baseline) over the records and a 95 % bootstrap interval (batches resampled,
    paired: both methods see the same resampled batches)."""
    co_m = [correct_count(r.methods[method].order, r.oracle.order) for r in records]
    co_b = [correct_count(r.methods[baseline].order, r.oracle.order) for r in records]
    return paired_bootstrap(co_m, co_b, [len(r.ids) for r in records], resamples, seed)


def safety_difference(records: Sequence[BatchRecord], method: str, baseline: str, resamples: int = 2000,
                      seed: int = 0) -> tuple[float, float, float]:
    """First-pick safety(method) - (baseline), paired bootstrap over the batches that have a clean pick."""
    counted = [r for r in records if r.clean]
    a = [float(first_pick_safe(r.methods[method].order, r.clean)) for r in counted]
    b = [float(first_pick_safe(r.methods[baseline].order, r.clean)) for r in counted]
    return paired_bootstrap(a, b, [1.0] * len(counted), resamples, seed)


@dataclass
class MethodSummary:
    ap: float
    tau: float
    first: float
    first_pick_safety: float
    success_rate: float
    successes: int
    attempts: int
    damaged: int
    faults: int
    eval_ms: float


def summarise(records: Sequence[BatchRecord], method: str) -> MethodSummary:
    outs = [r.methods[method].outcome for r in records]
    attempts = sum(len(o.steps) for o in outs)
    succ = sum(o.successes for o in outs)
    times = [r.methods[method].eval_seconds for r in records if r.methods[method].eval_seconds > 0]
    return MethodSummary(
        ap=precision(records, method),
        tau=statistics.fmean(kendall_tau(r.methods[method].order, r.oracle.order) for r in records),
        first=statistics.fmean(float(r.methods[method].order[0] == r.oracle.order[0]) for r in records),
        first_pick_safety=_safety(records, method),
        success_rate=succ / attempts if attempts else float("nan"),
        successes=succ, attempts=attempts,
        damaged=sum(len(o.damaged) for o in outs),
        faults=sum(len(o.ordering_faults()) for o in outs),
        eval_ms=1000.0 * statistics.median(times) if times else float("nan"),
    )


def _safety(records: Sequence[BatchRecord], method: str) -> float:
    flags = [first_pick_safe(r.methods[method].order, r.clean) for r in records]
    counted = [f for f in flags if f is not None]
    return sum(counted) / len(counted) if counted else float("nan")


def _tool_pose(text: str) -> ToolPose:
    parts = [float(v) for v in text.split(",")]
    if len(parts) != 4:
        raise argparse.ArgumentTypeError("tool pose is x,y,z,yaw (m, m, m, rad)")
    return ToolPose(*parts)


def _seed_list(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError("seeds are integers separated by commas, e.g. 1,2,3") from None


def write_perceived_dataset(a: argparse.Namespace, families: Sequence[str], robot_files: Sequence[Path],
                            overrides: dict[str, object]) -> int:
    """--perceived-dataset: the closed-loop line's view of --batches batches per family and seed."""
    from grasp_fce_perception.perception_params import load_param_file as load_perception_params
    from grasp_fce_perception.perception_params import perception_config

    if a.perceived_states < 1:
        raise SystemExit("bench_prioritization: --perceived-states must be >= 1")
    pcfg = perception_config(load_perception_params(a.perception_config)) if a.perception_config.exists() else None
    frames: list[dict] = []
    t0 = time.perf_counter()
    progress = Progress(len(a.seed) * len(families) * a.batches, a.quiet)
    leaves: Sequence[str] = ()
    for seed in a.seed:
        ctx = make_context(seed, ["expected_grade"], a.evaluator_config, robot_files,
                           a.camera_config if a.camera_config.exists() else None, None, a.render_width, a.tool_pose,
                           overrides, None)
        leaves = ctx.evaluators["improved"].leaves
        for fam in families:
            for b in range(a.batches):
                frames.extend(perceived_frames(fam, b, ctx, pcfg, a.perceived_states))
                progress.step(f"{fam} seed {seed} batch {b}")
    labels = [o for f in frames for o in f["outcomes"].values()]
    write_dataset(a.perceived_dataset, leaves, frames,
                  source=f"bench_prioritization --perceived-dataset --seed {','.join(map(str, a.seed))} --batches "
                         f"{a.batches} --perceived-states {a.perceived_states} --families {','.join(families)}")
    print(f"wrote {len(frames)} perceived frames ({len(labels)} detections: {labels.count('success')} success, "
          f"{labels.count('damaged')} damaged, {labels.count('failed')} failed) to {a.perceived_dataset} in "
          f"{time.perf_counter() - t0:.0f} s")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, default=20, help="batches per family (batch ids 0..N-1)")
    p.add_argument("--seed", type=_seed_list, default=[1],
                   help="scene seed (generate_batch), also the random floor's; a comma list runs each seed")
    p.add_argument("--families", default=",".join(FAMILIES))
    p.add_argument("--orderings", default=",".join(ORDERINGS), help="improved-FCE ordering rules to compare")
    p.add_argument("--exhaustive-max", type=int, default=OracleConfig.exhaustive_max)
    p.add_argument("--noise-samples", type=int, default=OracleConfig.noise_samples)
    p.add_argument("--render-width", type=int, default=320, help="label render width for e24 (4:3)")
    p.add_argument("--tool-pose", type=_tool_pose, default=None, help="x,y,z,yaw for e211 (default: home)")
    p.add_argument("--evaluator-config", type=Path, default=ROOT / "config" / "evaluator.yaml",
                   help="parameter file of the methods improved / existing (hand-set, or any other file)")
    p.add_argument("--calibrated-config", default=str(DEFAULT_CALIBRATED),
                   help="parameter file of improved_calibrated / existing_calibrated ('none' to skip)")
    p.add_argument("--robot-config", type=Path, default=ROOT / "config" / "robot.yaml")
    p.add_argument("--gripper-config", type=Path, default=ROOT / "config" / "gripper.yaml")
    p.add_argument("--camera-config", type=Path, default=ROOT / "config" / "camera.yaml")
    p.add_argument("--travel-reference", choices=("robot", "start"), default="robot",
                   help="oracle travel tie-break from the robot after the previous pick, or from the evaluation pose")
    p.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE",
                   help="override an evaluator option (YAML value), e.g. pose_difference=magnitude")
    p.add_argument("--factor-analysis", action="store_true", help="print per-factor agreement with the oracle")
    p.add_argument("--perceived", type=int, default=0, metavar="N",
                   help="also run the first N batches per family through perception (slow: ~s per frame)")
    p.add_argument("--perception-config", type=Path, default=ROOT / "config" / "perception.yaml")
    p.add_argument("--per-batch", action="store_true", help="print every batch's orders")
    p.add_argument("--write-dataset", type=Path, default=None, metavar="FILE",
                   help="write the batches as a calibration data set for fce_calibrate")
    p.add_argument("--perceived-dataset", type=Path, default=None, metavar="FILE",
                   help="only write a calibration data set of PERCEIVED frames (perception on full renders, the "
                        "line's first-pick outcomes at the perceived grasp poses) for --batches per family and "
                        "seed, and stop")
    p.add_argument("--perceived-states", type=int, default=1, metavar="K",
                   help="with --perceived-dataset: per batch the pile and the piles after 1..K-1 clean picks")
    p.add_argument("--json", action="store_true", help="last stdout line: one JSON object with every figure")
    p.add_argument("--plot", type=Path, default=None, metavar="DIR",
                   help="write prioritization_ap.png and prioritization_first_pick.png into DIR")
    p.add_argument("-q", "--quiet", action="store_true", help="no k/N progress lines on stderr")
    a = p.parse_args(argv)
    families = [f for f in a.families.split(",") if f]
    orderings = [o for o in a.orderings.split(",") if o]
    if not orderings:
        p.error("--orderings needs at least one rule")
    if a.batches < 1 or not a.seed:
        p.error("--batches must be >= 1 and --seed must name at least one seed")
    print("bench_prioritization options: " + " ".join(f"--{k.replace('_', '-')}={v}" for k, v in vars(a).items()))
    overrides = {}
    for item in a.set:
        key, sep, text = item.partition("=")
        if not sep:
            p.error(f"--set {item!r}: expected OPTION=VALUE")
        overrides[key.strip()] = yaml.safe_load(text)
    calibrated = None if a.calibrated_config.lower() in ("", "none") else Path(a.calibrated_config)
    if calibrated is not None and not calibrated.is_file():
        if a.calibrated_config != str(DEFAULT_CALIBRATED):
            p.error(f"--calibrated-config {calibrated}: no such file")
        calibrated = None
    robot_files = [f for f in (a.robot_config, a.gripper_config) if f and f.exists()]
    if a.perceived_dataset is not None:
        return write_perceived_dataset(a, families, robot_files, overrides)
    by_family: dict[str, list[BatchRecord]] = {fam: [] for fam in families}
    dataset: list[dict] = []
    t0 = time.perf_counter()
    progress = Progress(len(a.seed) * len(families) * a.batches, a.quiet)
    for seed in a.seed:
        ctx = make_context(seed, orderings, a.evaluator_config, robot_files,
                           a.camera_config if a.camera_config.exists() else None, None, a.render_width, a.tool_pose,
                           overrides, calibrated)
        ctx.oracle = OracleConfig(exhaustive_max=a.exhaustive_max, noise_samples=a.noise_samples, seed=seed,
                                  start=ctx.oracle.start, match_tolerance=ctx.oracle.match_tolerance,
                                  match_mode=ctx.oracle.match_mode, travel_reference=a.travel_reference)
        leaves = ctx.evaluators["improved"].leaves
        for fam in families:
            for b in range(a.batches):
                rec = run_batch(fam, b, ctx)
                by_family[fam].append(rec)
                progress.step(f"{fam} seed {seed} batch {b}")
                if a.write_dataset is not None:
                    dataset.append(frame_record(f"{fam}/{seed}/{b}", f"seed{seed}", rec.ids, rec.values, leaves,
                                                rec.oracle.order, rec.first_outcomes))
                if a.per_batch:
                    print(f"{fam} seed {seed} batch {b} ({rec.oracle_method}, {len(rec.ids)} clusters, "
                          f"{rec.nan_filled} NaN): reference {rec.oracle.order} | improved "
                          f"{rec.methods['improved'].order} | existing {rec.methods['existing'].order} | "
                          f"clean first picks {sorted(rec.clean)}")
    wall = time.perf_counter() - t0
    methods = list(next(iter(by_family.values()))[0].methods) if families else []
    head = f"{'family':22s} {'method':24s} {'AP %':>6s} {'tau':>6s} {'first':>6s} {'safe1':>6s} {'ok %':>6s} " \
           f"{'ok/att':>8s} {'dmg':>4s} {'faults':>6s} {'eval ms':>8s}"
    print()
    print(head)
    print("-" * len(head))
    summaries: dict[str, dict[str, MethodSummary]] = {}
    for fam, recs in by_family.items():
        n_ex = sum(r.oracle_method == "exhaustive" for r in recs)
        nan = sum(r.nan_filled for r in recs)
        summaries[fam] = {}
        for m in methods:
            s = summarise(recs, m)
            summaries[fam][m] = s
            print(f"{fam:22s} {m:24s} {100 * s.ap:6.2f} {s.tau:6.3f} {s.first:6.2f} {100 * s.first_pick_safety:6.1f} "
                  f"{100 * s.success_rate:6.1f} {s.successes:>4d}/{s.attempts:<3d} {s.damaged:4d} {s.faults:6d} "
                  f"{s.eval_ms:8.3f}")
        n_clean = sum(bool(r.clean) for r in recs)
        print(f"{'':22s} ({len(recs)} batches, {sum(len(r.ids) for r in recs)} clusters, reference exhaustive in "
              f"{n_ex}, NaN factors filled: {nan}, batches with a clean first pick: {n_clean})")
    allrecs = [r for recs in by_family.values() for r in recs]
    totals = {m: summarise(allrecs, m) for m in methods}
    mean_ap = {m: statistics.fmean(v for v in (summaries[f][m].ap for f in families) if not math.isnan(v))
               for m in methods}
    print()
    print("mean AP over the families (article Table 6: improved 96.17 %, existing 68.38 %), "
          "first-pick safety and ok % over all batches:")
    for m in methods:
        t = totals[m]
        print(f"  {m:24s} AP {100 * mean_ap[m]:6.2f} %   safe1 {100 * t.first_pick_safety:6.1f} %   "
              f"ok {100 * t.success_rate:6.1f} %   dmg {t.damaged}")
    pairs = [("improved", "existing")]
    if "improved_calibrated" in methods:
        pairs = [("improved_calibrated", "improved"), ("improved_calibrated", "existing_calibrated"),
                 ("existing_calibrated", "existing"), ("improved", "existing")]
    comparisons: dict[str, dict] = {}
    seed0 = a.seed[0]
    for m, base in pairs:
        print(f"\n{m} - {base}, 95 % paired bootstrap interval over batches (AP in pp; safe1 in pp):")
        comp: dict[str, dict] = {}
        for fam, recs in [*by_family.items(), ("all clusters", allrecs)]:
            d, lo, hi = ap_difference(recs, m, base, seed=seed0)
            sd, slo, shi = safety_difference(recs, m, base, seed=seed0)
            comp[fam] = {"ap": [d, lo, hi], "first_pick_safety": [sd, slo, shi]}
            print(f"  {fam:22s} AP {100 * d:+6.2f} [{100 * lo:+6.2f}, {100 * hi:+6.2f}]   "
                  f"safe1 {100 * sd:+6.2f} [{100 * slo:+6.2f}, {100 * shi:+6.2f}]")
        comparisons[f"{m} - {base}"] = comp
    if a.factor_analysis:
        print_factor_analysis(by_family, ctx)
    if a.perceived > 0:
        from grasp_fce_perception.perception_params import load_param_file as load_perception_params
        from grasp_fce_perception.perception_params import perception_config

        pcfg = perception_config(load_perception_params(a.perception_config)) if a.perception_config.exists() \
            else None
        perceived = {fam: [run_perceived_batch(fam, b, ctx, pcfg) for b in range(a.perceived)] for fam in families}
        print_perceived(perceived)
    if a.write_dataset is not None:
        write_dataset(a.write_dataset, leaves, dataset,
                      source=f"bench_prioritization --seed {','.join(map(str, a.seed))} --batches {a.batches} "
                             f"--families {','.join(families)}")
        print(f"\nwrote {len(dataset)} labelled frames to {a.write_dataset}")
    print(f"\nwall time {wall:.1f} s")
    if a.json or a.plot is not None:
        out = {"methods": {m: {"mean_ap": mean_ap[m], "first_pick_safety": totals[m].first_pick_safety,
                               "ok_rate": totals[m].success_rate, "pooled_ap": totals[m].ap, "tau": totals[m].tau,
                               "damaged": totals[m].damaged, "successes": totals[m].successes,
                               "attempts": totals[m].attempts,
                               "per_family": {f: {"ap": summaries[f][m].ap,
                                                  "first_pick_safety": summaries[f][m].first_pick_safety,
                                                  "ok_rate": summaries[f][m].success_rate} for f in families}}
                           for m in methods},
               "comparisons": comparisons,
               "options": {"seeds": a.seed, "batches": a.batches, "families": families,
                           "evaluator_config": str(a.evaluator_config),
                           "calibrated_config": str(calibrated) if calibrated else None}}
        if a.plot is not None:
            import plots

            for path in plots.prioritization(strict_json(out), a.plot):
                print(f"wrote {path}")
        if a.json:
            print(json.dumps(strict_json(out), allow_nan=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

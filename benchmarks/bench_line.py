"""The closed-loop sorting line in one process, for fast A/B of perception and evaluator parameters.

    . scripts/setup_env.sh && python benchmarks/bench_line.py [--family position_constraints] [--seed 3]
        [--batches 5] [--methods improved_fce,ceiling] [--set stalk.split_regions=false] [--latency 1.0]
        [--frames] [--save-frames DIR] [--true-regions] [--explain-damage] [--json]

What runs: the robot's SortingLine (grasp_fce_robot_sim.robot), the renderer the robot node uses
(noise and shadows on), the perception pipeline with config/perception.yaml, and the FCE
evaluator with config/evaluator.yaml, joined by the nodes' own message conversions
(PerceptionNode._factor_msg, the evaluator's frame_from_message / targets_message, the robot's
targets_from_msg), driven by closed_loop_ceiling.run_line in simulated time. There is no DDS and
no process start, so one 5-batch run takes 15-40 s (2026-12-22) instead of main.sh's ~2 min, and --set changes
a perception parameter for this run only (perception.yaml names, JSON values).

How it differs from `bash scripts/main.sh`: the evaluation latency is a fixed --latency (main.sh
measures it, so Eq 37 here only checks that fixed latency) and the tool pose the perception sees
is the robot's sample at the frame (main.sh: the last /robot/state). With the same worlds and
time_scale 0 the sorted counts equal main.sh's: position_constraints seeds 3 and 11 gave 27 and
30 (of 48 and 40) in both before this benchmark's round, batch by batch, and 33 and 34 after it.
Quote main.sh for the line figures; use this to choose what to run main.sh on.

--true-regions runs perception on the renderer's true visible regions (its region splits off), the
line a perfect segmentation would give (ground truth used by perception: a bound, not a line).

--frames prints, per frame, the clusters present and the world clusters the targets name (the
ground truth is used for this print and for the counts only, never by the pipeline). --save-frames DIR
writes every frame the perception sees to DIR as one .npz (left, right: the rendered pair; label, part:
the renderer's true visible cluster ids and parts; present: the clusters on the belt; targets: the world
clusters the targets name, 0 = none; family, seed, belt ('' = config/world.yaml's), batch, frame,
method), for looking at a run frame by frame and for training the region net on the line's own frames
(scripts/region_net/make_data.py --frames). With --json
the last stdout line is {"methods": {method: {on_belt, sorted, damaged, attempts, successes,
refused, left_on_belt, eq37_held, pick_cycle_s, sorted_per_min, grasp_outcomes}}, "family", "seed", "batches",
"latency_s", "set", "true_regions", "frame_ms_median", "gap_to_ceiling"} (the keys of main.sh plus the run's options).

With the ceiling among --methods, "gap to the ceiling" lines (JSON "gap_to_ceiling": {method:
{category: clusters}}) count the clusters the ceiling sorted and the line left, by why the line
left them (ceiling_gap.py): never_seen, pinned, finger_collision, stalk_too_short, other_failure,
predicted_to_fail, refused_other, not_taken, unreachable, budget_spent; and
line_sorted_ceiling_left the other way round.

--explain-damage counts every damaged cluster by what the last frame before the pick showed of it
(damage_causes.py, ground truth for the count only): hidden, stalk_hidden, stalk_seen_no_target,
no_shared_border, border_step_small, stalk_over_it, seen_lying_on_it, picked_not_in_frame, moved_in_chain; a
"damaged clusters by cause" line per FCE method, and JSON "damage_causes": {method: {cause: clusters}}
(the causes sum to the method's damaged).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
from ceiling_gap import GAP_CATEGORIES, gap_to_ceiling
from damage_causes import DAMAGE_CAUSES, DamageLedger, FrameRecord
from progress import Progress

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
sys.path.insert(0, str(ROOT / "scripts"))

from bench_perception import MIN_STALK_PX, MIN_VISIBLE_PX  # noqa: E402  (one definition of a visible stalk)
from run_pipeline import CEILING, FCE_METHODS, MethodRun, json_line, print_comparison, print_method  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from grasp_fce_evaluator.evaluator import FceEvaluator  # noqa: E402
from grasp_fce_evaluator.model_config import load_parameter_file  # noqa: E402
from grasp_fce_evaluator.ros_messages import frame_from_message, targets_message  # noqa: E402
from grasp_fce_evaluator.settings import settings_from_mapping  # noqa: E402
from grasp_fce_perception.factors import ToolPose  # noqa: E402
from grasp_fce_perception.perception_node import PerceptionNode  # noqa: E402
from grasp_fce_perception.perception_params import (  # noqa: E402
    SPECS,
    check_params,
    gripper_geometry,
    load_param_file,
    perception_config,
)
from grasp_fce_perception.pipeline import _Scale, run_pipeline  # noqa: E402
from grasp_fce_perception.stereo_camera_model import StereoCameraModel  # noqa: E402
from grasp_fce_robot_sim.line_description import cycle_overrides  # noqa: E402
from grasp_fce_robot_sim.node import ros_messages as rm  # noqa: E402
from grasp_fce_robot_sim.robot.closed_loop_ceiling import run_ceiling, run_line  # noqa: E402
from grasp_fce_robot_sim.robot.grasp_outcome import match_cluster  # noqa: E402
from grasp_fce_robot_sim.robot.robot_config import ConfigError, CycleConfig, load_robot_config, validate  # noqa: E402
from grasp_fce_robot_sim.robot.target_queue import TargetBatch  # noqa: E402
from grasp_fce_robot_sim.world.renderer import PART_STALK, RenderOptions, StereoRenderer  # noqa: E402
from grasp_fce_robot_sim.world.scene_generator import generate_batch, load_world_config  # noqa: E402
from grasp_fce_robot_sim.world.shading import BELT_COLOURS  # noqa: E402

#: The ceiling restricted to what the camera sees: in each frame it may offer only the clusters whose stalk
#: shows more than MIN_STALK_PX pixels in the left image (bench_perception's "visible stalk").
CEILING_SEEN = "ceiling_seen"


def visible_stalk_ids(frame, world) -> set[int]:
    """The clusters of `world` whose stalk the rendered left image of `frame` shows with more than
    MIN_STALK_PX pixels, as bench_perception counts a visible stalk (ground truth of the renderer)."""
    px = np.bincount(frame.label_left[frame.part_left == PART_STALK].ravel())
    return {int(c) for c in np.nonzero(px > MIN_STALK_PX)[0] if c in world.clusters}


def visible_stalks(renderer: StereoRenderer):
    """offer(world) for run_ceiling: visible_stalk_ids of a fresh render (the ceiling is perfect information)."""
    return lambda world: visible_stalk_ids(renderer.render(world), world)


class _Glue:
    """What PerceptionNode._factor_msg reads from its node: the batch id and the grasp frame."""

    def __init__(self) -> None:
        self._batch_id = 0
        self._values = {"output.grasp_frame_id": "world"}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--family", default="mixed")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--batches", type=int, default=3)
    p.add_argument("--methods", default="improved_fce,ceiling",
                   help="improved_fce, existing_fce, ceiling, ceiling_seen (the ceiling offering only clusters "
                        f"whose stalk the frame shows with more than {MIN_STALK_PX} px)")
    p.add_argument("--latency", type=float, default=1.0, help="evaluation latency, s (main.sh measures it)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=JSON",
                   help="a perception parameter for this run (config/perception.yaml name), e.g. "
                        "stalk.split_regions=false; repeatable")
    p.add_argument("--cycle", action="append", default=[], metavar="NAME=JSON",
                   help="a robot cycle parameter for this run (config/robot.yaml cycle.NAME), e.g. "
                        "second_looks=0; repeatable")
    p.add_argument("--evaluator-config", default=str(CONFIG / "evaluator.yaml"))
    p.add_argument("--belt", default="", help="belt colour of the world (grasp_fce_robot_sim.world.shading."
                                              "BELT_COLOURS: grey, green, blue, white; default: config/world.yaml's)")
    p.add_argument("--frames", action="store_true", help="print every frame's present and targeted clusters")
    p.add_argument("--save-frames", type=Path, default=None, metavar="DIR",
                   help="write every frame (the rendered pair, the true labels, the targets' clusters) to DIR")
    p.add_argument("--true-regions", action="store_true",
                   help="perception on the renderer's true visible regions, its splits off (bench_perception.py "
                        "--true-regions): the line a perfect segmentation would give")
    p.add_argument("--explain-damage", action="store_true",
                   help="count every damaged cluster by what the frame before the pick showed of it "
                        "(damage_causes.py: hidden, stalk hidden, not seen lying on the picked one, its stalk "
                        "over it, ...)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    a.method_list = [m.strip() for m in a.methods.split(",") if m.strip()]
    bad = [m for m in a.method_list if m not in (*FCE_METHODS, CEILING, CEILING_SEEN)]
    if bad:
        p.error(f"--methods: unknown {', '.join(bad)}")
    if a.batches < 1:
        p.error("--batches must be >= 1")
    if a.belt and a.belt not in BELT_COLOURS:
        p.error(f"--belt: unknown {a.belt!r} (one of {', '.join(sorted(BELT_COLOURS))})")
    known = {f.name for f in fields(CycleConfig)}
    a.overrides = _name_values(p, "--set", a.set, SPECS, "a perception parameter name")
    a.cycle_overrides = _name_values(p, "--cycle", a.cycle, known,
                                     f"a cycle parameter name ({', '.join(sorted(known))})")
    return a


def _name_values(p: argparse.ArgumentParser, option: str, items: list[str], names, what: str) -> dict:
    """NAME=JSON items as a dict (a bare string where the value is no JSON, e.g. nearest_foot); an unknown
    name stops with the option and what it expects."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in names:
            p.error(f"{option} {item!r}: expected NAME=JSON with {what}")
        try:
            out[name] = json.loads(value)
        except json.JSONDecodeError:
            out[name] = value
    return out


def _frame_record(frame, world, res, targets, named: list[int], band_px: int) -> FrameRecord:
    """--explain-damage: what this frame showed (ground truth) and what perception made of it."""
    n = max(world.clusters, default=0) + 1
    vis = np.bincount(frame.label_left.ravel(), minlength=n)
    stalk = np.bincount(frame.label_left[frame.part_left == PART_STALK].ravel(), minlength=n)
    target_of: dict[int, int] = {}
    for t, w in zip(targets, named, strict=True):
        if w:
            target_of.setdefault(w, t.cluster_id)
    return FrameRecord(visible_px={c: int(vis[c]) for c in world.clusters},
                       stalk_px={c: int(stalk[c]) for c in world.clusters}, target_of=target_of,
                       lying_on={t.cluster_id: tuple(t.lying_on) for t in targets},
                       region_of={o.id: o.region_label for o in res.observations}, labels=res.labels,
                       band_px=band_px)


def run_fce_line(method: str, a: argparse.Namespace, config, world_factory, frame_ms: list[float],
                 stalk_seen: set[tuple[int, int]], damage: dict[str, dict[str, int]] | None = None) -> MethodRun:
    """The line with perception and the FCE `method`; with `damage` (--explain-damage) its damaged
    clusters by cause go into damage[method]."""
    values = load_param_file(CONFIG / "perception.yaml") | a.overrides
    errors = check_params(values)
    if errors:
        raise SystemExit(f"bench_line: --set: {'; '.join(errors)}")
    pcfg = perception_config(values)
    if a.true_regions:
        pcfg = pcfg.without_region_splits()     # the given regions are whole clusters
    gripper = gripper_geometry(values)
    cam = StereoCameraModel.load(CONFIG / "camera.yaml")
    renderer = StereoRenderer(cam, RenderOptions(noise=True, shadows=True))
    flat = dict(load_parameter_file(a.evaluator_config)) | {"method": method}
    evaluator = FceEvaluator.from_parameters(flat, settings_from_mapping(flat))
    glue = _Glue()
    ledger = DamageLedger(MIN_VISIBLE_PX, MIN_STALK_PX) if damage is not None else None
    band_px = max(round(_Scale(cam).px(pcfg.pile_order_band_mm)), 1)
    progress = Progress(a.batches, quiet=a.json)
    done = {"batch": 0}

    def answer(req, line) -> TargetBatch:
        if req.batch_id != done["batch"]:
            if done["batch"]:
                progress.step(f"{method} batch {done['batch']}")
            done["batch"] = req.batch_id
        frame = renderer.render(req.world, req.frame_index)
        # ground truth for the gap count only: the clusters whose stalk the camera saw in some frame of the batch
        stalk_seen.update((req.batch_id, cid) for cid in visible_stalk_ids(frame, req.world))
        p = line.sample()
        tool = ToolPose(float(p.position[0]), float(p.position[1]), float(p.position[2]), float(p.yaw))
        t0 = time.perf_counter()
        res = run_pipeline(frame.left, frame.right, cam, gripper, tool, pcfg,
                           regions=frame.label_left if a.true_regions else None)
        frame_ms.append((time.perf_counter() - t0) * 1000.0)
        glue._batch_id = req.batch_id
        header = Header()
        header.frame_id = "world"
        factors = PerceptionNode._factor_msg(glue, header, res.observations)
        table = frame_from_message(factors, evaluator.leaves)
        result = evaluator.evaluate(table.values) if len(table.clusters) else None
        targets, _ = rm.targets_from_msg(targets_message(factors, table, result, 0.0, method),
                                         config.geometry.base_height)
        named = ([match_cluster(req.world, t.cluster_id, t.grasp_point, config.cycle.grasp_match_tolerance,
                                config.cycle.match_mode)[0] for t in targets]
                 if a.frames or a.save_frames or ledger else [])
        if ledger is not None:
            ledger.frame = _frame_record(frame, req.world, res, targets, named, band_px)
        if a.save_frames:
            a.save_frames.mkdir(parents=True, exist_ok=True)
            name = f"{method}_{a.family}_{a.seed}_b{req.batch_id:02d}_f{req.frame_index:03d}.npz"
            np.savez_compressed(a.save_frames / name,
                                left=frame.left, right=frame.right, label=frame.label_left, part=frame.part_left,
                                present=np.array(sorted(req.world.clusters), np.int32),
                                targets=np.array(named, np.int32), family=a.family, seed=a.seed, belt=a.belt,
                                batch=req.batch_id, frame=req.frame_index, method=method)
        if a.frames:
            print(f"  batch {req.batch_id} frame {req.frame_index}: present {sorted(req.world.clusters)}, "
                  f"targets name {named} (0: no cluster), {frame_ms[-1]:.0f} ms", flush=True)
        return TargetBatch(req.batch_id, tuple(targets))

    factory = world_factory if ledger is None else (lambda b: ledger.watch(world_factory(b), b))
    line = run_line(config, factory, answer, latency=a.latency)
    progress.step(f"{method} batch {done['batch']}")
    if ledger is not None:
        damage[method] = ledger.counts
    return MethodRun(method, reports=list(line.reports))


def print_gaps(runs: list[MethodRun], stalk_seen: dict[str, set]) -> dict[str, dict[str, int]]:
    """Per FCE method: the clusters the ceiling sorted and the line left, by why the line left them
    (ceiling_gap.py; `stalk_seen`: per method, the (batch, cluster) whose stalk its frames showed); empty
    without the ceiling among the methods."""
    ceiling = next((r for r in runs if r.method == CEILING), None)
    if ceiling is None:
        return {}
    gaps = {r.method: gap_to_ceiling(r.reports, ceiling.reports, stalk_seen.get(r.method)) for r in runs
            if r.method not in (CEILING, CEILING_SEEN)}
    for method, gap in gaps.items():
        lost = sum(gap[c] for c in GAP_CATEGORIES)
        parts = ", ".join(f"{c} {gap[c]}" for c in GAP_CATEGORIES if gap[c]) or "none"
        if gap.get("never_seen.stalk_hidden"):
            parts += f" (never seen with no stalk in view: {gap['never_seen.stalk_hidden']})"
        under = ", ".join(f"{k.split('.', 1)[1]} {v}" for k, v in gap.items() if k.startswith("pinned_under."))
        print(f"gap to the ceiling, {method}: {lost} cluster(s) the ceiling sorted were left: {parts}; "
              f"{gap['line_sorted_ceiling_left']} sorted that the ceiling left"
              + (f"; the clusters resting on the pinned ones: {under}" if under else ""))
    return gaps


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    config = load_robot_config(CONFIG / "gripper.yaml", CONFIG / "robot.yaml")
    config = replace(config, cycle=replace(config.cycle, **cycle_overrides(a.batches, a.family, a.seed, 0, 0.0,
                                                                           True), **a.cycle_overrides))
    try:
        validate(config)
    except ConfigError as exc:
        raise SystemExit(f"bench_line: --cycle: {exc}") from exc
    world_config = load_world_config(CONFIG / "world.yaml")
    if a.belt:
        world_config = replace(world_config, belt_colour=a.belt)

    def world_factory(batch_id: int):
        return generate_batch(a.family, a.seed, batch_id, None, config=world_config)

    print(f"bench_line: {a.batches} batch(es), family {a.family}, seed {a.seed}, closed loop, latency "
          f"{a.latency:.2f} s, methods {', '.join(a.method_list)}"
          + (f", belt {a.belt}" if a.belt else "")
          + (", the TRUE regions instead of the segmentation" if a.true_regions else "")
          + (f", perception overrides {a.overrides}" if a.overrides else "")
          + (f", cycle overrides {a.cycle_overrides}" if a.cycle_overrides else ""))
    frame_ms: list[float] = []
    stalk_seen: dict[str, set[tuple[int, int]]] = {}
    damage: dict[str, dict[str, int]] = {}

    def run_method(m: str) -> MethodRun:
        if m == CEILING:
            return MethodRun(CEILING, reports=run_ceiling(config, world_factory))
        if m == CEILING_SEEN:
            cam = StereoCameraModel.load(CONFIG / "camera.yaml")
            offer = visible_stalks(StereoRenderer(cam, RenderOptions(noise=False, shadows=True)))
            return MethodRun(CEILING_SEEN, reports=run_ceiling(config, world_factory, offer=offer))
        return run_fce_line(m, a, config, world_factory, frame_ms, stalk_seen.setdefault(m, set()),
                            damage if a.explain_damage else None)

    runs = [run_method(m) for m in a.method_list]
    totals = {run.method: print_method(run) for run in runs}
    print_comparison(totals)
    gaps = print_gaps(runs, stalk_seen)
    for method, counts in damage.items():
        parts = ", ".join(f"{c} {counts[c]}" for c in DAMAGE_CAUSES if counts[c]) or "none"
        print(f"damaged clusters by cause, {method} ({sum(counts.values())}): {parts}")
    median = statistics.median(frame_ms) if frame_ms else None
    if median is not None:
        print(f"perception {median:.0f} ms per frame (median over {len(frame_ms)} frames, all OpenCV threads)")
    if a.json:
        out = json.loads(json_line(totals))
        out.update(family=a.family, seed=a.seed, batches=a.batches, latency_s=a.latency, set=a.overrides,
                   cycle=a.cycle_overrides, true_regions=a.true_regions,
                   frame_ms_median=median, gap_to_ceiling=gaps)
        if a.explain_damage:
            out["damage_causes"] = damage
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

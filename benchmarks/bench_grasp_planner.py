"""Grasp poses on the TRUE geometry: the midpoint vs the grasp planner vs a search judged by the outcome model.

Usage:
    python benchmarks/bench_grasp_planner.py [--seeds 1,2] [--batches 8] [--families a,b,...]
        [--methods midpoint,planner,search] [--no-order] [--perceived N] [--ceiling N] [--json]

For each family, seed and batch (world = scene_generator.generate_batch(family, seed, batch)) and each
grasp-pose method:
  midpoint  the article's: midpoint of A-B (E-B for stalk categories 5-6), yaw along it;
  planner   grasp_fce_perception.grasp_planner on the world's true stalk and berries
            (true_grasp_planning, the outcome model's thresholds; it never calls the judge);
  search    the issue's plain search, for scale: 9 points x 5 yaws (heading + -30..30 deg) along A-B
            (and E-B), the first pose evaluate_grasp calls a success, else the midpoint. It uses the
            judge itself, which perception cannot.
Counted (evaluate_grasp, config/robot.yaml defaults, as the judge):
  pick      every cluster judged once in the batch as generated (no cluster removed);
  order     the reference order (priority_oracle.oracle_order) run with those grasp poses: each pick
            changes the world; a failure is a failed attempt in that order.
--perceived N also renders the first N batches of each family and seed at full resolution, runs
perception (config/perception.yaml) and judges each detection's published grasp (the planner's, on what
stereo saw) and the article's midpoint of the same perceived stalk, for the world cluster the detection
overlaps most in the label image (duplicates and belt detections are left out).
--ceiling N also runs the closed-loop ceiling (robot/closed_loop_ceiling.run_ceiling: perfect
information, the outcome model as judge, safest pick first, poses planned again after every pick,
config/robot.yaml defaults) on batches 1..N of each family and seed, with midpoint and planner poses,
and prints the sorted share (the issue's "for scale" figure).
Columns: clusters, successes, FAILED_STALK_TOO_SHORT (short), FAILED_FINGER_COLLISION (coll),
FAILED_STALK_TOO_LOW (low), FAILED_PINNED (pinned), and short+coll. Planner time per cluster is printed.
With --json the last stdout line is one JSON object:
  {"families": {fam: {method: {"pick": {...}, "order": {...}}}}, "totals": {...}, "options": {...}}.
Reproducible: no randomness beyond the seeded worlds (the oracle's noise draws are seeded).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _pkg in ("grasp_fce_robot_sim", "grasp_fce_perception", "grasp_fce_common"):
    sys.path.insert(0, str(ROOT / "src" / _pkg))
sys.path.insert(0, str(ROOT / "benchmarks"))  # progress, plots (also when loaded by file path)

from progress import Progress  # noqa: E402

from grasp_fce_common.gripper import GripperGeometry  # noqa: E402
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult, evaluate_grasp  # noqa: E402
from grasp_fce_robot_sim.robot.priority_oracle import GraspPose, OracleConfig, oracle_order  # noqa: E402
from grasp_fce_robot_sim.robot.robot_config import OutcomeConfig  # noqa: E402
from grasp_fce_robot_sim.robot.true_grasp_planning import planned_poses  # noqa: E402
from grasp_fce_robot_sim.world.scene_generator import FAMILIES, generate_batch  # noqa: E402
from grasp_fce_robot_sim.world.true_factors import stalk_truth  # noqa: E402

METHODS = ("midpoint", "planner", "search")
KEYS = {"success": PickResult.SUCCESS, "short": PickResult.FAILED_STALK_TOO_SHORT,
        "coll": PickResult.FAILED_FINGER_COLLISION, "low": PickResult.FAILED_STALK_TOO_LOW,
        "pinned": PickResult.FAILED_PINNED, "not_found": PickResult.FAILED_NOT_FOUND}
SEARCH_POINTS = 9
SEARCH_YAWS_DEG = (-30.0, -15.0, 0.0, 15.0, 30.0)


def midpoint_poses(world: object, gripper: GripperGeometry) -> dict[int, GraspPose]:
    out = {}
    for cid, cl in world.clusters.items():
        st = stalk_truth(cl, gripper)
        out[cid] = GraspPose(np.asarray(st.grasp_point, dtype=float), float(st.grasp_yaw))
    return out


def search_poses(world: object, gripper: GripperGeometry, outcome: OutcomeConfig) -> dict[int, GraspPose]:
    """The issue's plain search judged by evaluate_grasp: 9 points x 5 yaws along A-B (and E-B)."""
    mids = midpoint_poses(world, gripper)
    out = {}
    for cid, cl in world.clusters.items():
        segments = [(cl.stalk_a, cl.stalk_b)]
        if cl.stalk_e is not None:
            segments.append((cl.stalk_e, cl.stalk_b))
        out[cid] = mids[cid]
        found = False
        for p0, p1 in segments:
            heading = math.atan2(float(p1[1] - p0[1]), float(p1[0] - p0[0]))
            for f in np.linspace(0.0, 1.0, SEARCH_POINTS):
                point = np.asarray(p0, dtype=float) + f * (np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float))
                for dyaw in SEARCH_YAWS_DEG:
                    yaw = heading + math.radians(dyaw)
                    if evaluate_grasp(world, cid, point, yaw, gripper, outcome).success:
                        out[cid] = GraspPose(point, yaw)
                        found = True
                        break
                if found:
                    break
            if found:
                break
    return out


def count(results: Sequence[PickResult]) -> dict[str, int]:
    c = Counter(results)
    row = {k: int(c.get(v, 0)) for k, v in KEYS.items()}
    row["clusters"] = len(results)
    row["short_coll"] = row["short"] + row["coll"]
    return row


def add(a: dict[str, int], b: dict[str, int]) -> dict[str, int]:
    return {k: a.get(k, 0) + b.get(k, 0) for k in set(a) | set(b)}


def run(families: Sequence[str], seeds: Sequence[int], batches: int, methods: Sequence[str],
        with_order: bool) -> tuple[dict, float, int]:
    gripper, outcome = GripperGeometry(), OutcomeConfig()
    table: dict[str, dict[str, dict[str, dict[str, int]]]] = {}
    plan_time, planned = 0.0, 0
    progress = Progress(len(families) * len(seeds) * batches)
    for fam in families:
        table[fam] = {m: {"pick": {}, "order": {}} for m in methods}
        for seed in seeds:
            for b in range(batches):
                world = generate_batch(fam, seed, b)
                progress.step(f"true geometry: {fam} seed {seed} batch {b}")
                for m in methods:
                    if m == "midpoint":
                        poses = midpoint_poses(world, gripper)
                    elif m == "planner":
                        t = time.perf_counter()
                        poses = {cid: GraspPose(p, y) for cid, (p, y) in planned_poses(world, gripper, outcome).items()}
                        plan_time += time.perf_counter() - t
                        planned += len(poses)
                    else:
                        poses = search_poses(world, gripper, outcome)
                    picks = [evaluate_grasp(world, cid, g.point, g.yaw, gripper, outcome).result
                             for cid, g in poses.items()]
                    rec = table[fam][m]
                    rec["pick"] = add(rec["pick"], count(picks))
                    if with_order:
                        res = oracle_order(world, gripper, outcome, poses, OracleConfig(seed=seed))
                        rec["order"] = add(rec["order"], count([s.result for s in res.steps]))
    return table, plan_time, planned


def perceived_midpoint(o: object) -> GraspPose:
    """The article's grasp of a perceived stalk: midpoint of A-B, of E-B for categories 5-6 (pipeline.py)."""
    from grasp_fce_perception import factors as fx

    a, b, e = (np.asarray(x, dtype=float) for x in (o.stalk_a, o.stalk_b, o.stalk_e))
    if o.category in (5, 6):
        return GraspPose(0.5 * (b + e), fx.grasp_yaw((b - e)[:2]))
    return GraspPose(0.5 * (a + b), fx.grasp_yaw((a - b)[:2]))


def run_perceived(families: Sequence[str], seeds: Sequence[int], batches: int) -> tuple[dict, list[float]]:
    """Perception's grasps on rendered frames, judged against the true world: planner vs perceived midpoint."""
    import cv2

    from grasp_fce_perception.factors import GripperGeometry, ToolPose
    from grasp_fce_perception.perception_params import load_param_file, perception_config
    from grasp_fce_perception.pipeline import run_pipeline
    from grasp_fce_perception.stereo_camera_model import StereoCameraModel
    from grasp_fce_robot_sim.world.renderer import StereoRenderer

    gripper, outcome = GripperGeometry(), OutcomeConfig()
    geometry = gripper      # one GripperGeometry type for the planner and the judge
    cfg = perception_config(load_param_file(ROOT / "config" / "perception.yaml"))
    renderer = StereoRenderer(StereoCameraModel.default())
    table: dict[str, dict[str, dict[str, int]]] = {}
    grasp_ms: list[float] = []
    progress = Progress(len(families) * len(seeds) * batches)
    for fam in families:
        table[fam] = {"perceived_midpoint": {}, "perceived_planner": {}}
        for seed in seeds:
            for b in range(batches):
                world = generate_batch(fam, seed, b)
                progress.step(f"perceived: {fam} seed {seed} batch {b}")
                frame = renderer.render(world)
                res = run_pipeline(frame.left, frame.right, frame.camera, geometry, ToolPose(0.0, 0.0, 0.45, 0.0), cfg)
                grasp_ms.append(1000.0 * res.timings.get("grasp", float("nan")))
                seen: set[int] = set()
                results: dict[str, list[PickResult]] = {"perceived_midpoint": [], "perceived_planner": []}
                for o in res.observations:
                    u, v = o.contour[:, 0], o.contour[:, 1]
                    box = frame.label_left[max(0, v.min()):v.max() + 1, max(0, u.min()):u.max() + 1]
                    inside = np.zeros_like(box, dtype=np.uint8)
                    poly = np.stack([u - max(0, u.min()), v - max(0, v.min())], axis=1).astype(np.int32)
                    cv2.fillPoly(inside, [poly], 1)
                    labels, counts = np.unique(box[(inside > 0) & (box > 0)], return_counts=True)
                    cid = int(labels[np.argmax(counts)]) if len(labels) else 0
                    if cid == 0 or cid in seen:
                        continue
                    seen.add(cid)
                    for name, g in (("perceived_midpoint", perceived_midpoint(o)),
                                    ("perceived_planner", GraspPose(np.asarray(o.grasp_point, float),
                                                                    float(o.grasp_yaw)))):
                        results[name].append(evaluate_grasp(world, cid, g.point, g.yaw, gripper, outcome).result)
                for name, rs in results.items():
                    table[fam][name] = add(table[fam][name], count(rs))
    return table, grasp_ms


def run_ceilings(families: Sequence[str], seeds: Sequence[int], batches: int) -> dict:
    """Sorted / on belt of the closed-loop ceiling per family and grasp method (midpoint, planner)."""
    from dataclasses import replace

    from grasp_fce_robot_sim.robot.closed_loop_ceiling import run_ceiling
    from grasp_fce_robot_sim.robot.robot_config import RobotConfig

    base = RobotConfig()
    config = replace(base, cycle=replace(base.cycle, batches=batches))
    out: dict[str, dict[str, dict[str, int]]] = {}
    progress = Progress(len(families) * 2 * len(seeds))
    for fam in families:
        out[fam] = {}
        for method in ("midpoint", "planner"):
            on_belt = sorted_n = 0
            for seed in seeds:
                progress.step(f"ceiling: {fam} {method} seed {seed}")
                reports = run_ceiling(config, lambda b, f=fam, s=seed: generate_batch(f, s, b), seed, method)
                on_belt += sum(r.on_belt for r in reports)
                sorted_n += sum(r.sorted for r in reports)
            out[fam][method] = {"on_belt": on_belt, "sorted": sorted_n}
    return out


def print_table(table: dict, with_order: bool) -> None:
    cols = ("clusters", "success", "short", "coll", "low", "pinned", "not_found", "short_coll")
    kinds = ("pick", "order") if with_order else ("pick",)
    for kind in kinds:
        print(f"\n[{kind}] " + ("every cluster judged once in the batch as generated" if kind == "pick"
                                else "the reference order run with these grasp poses"))
        print(f"{'family':<22}{'method':<20}" + "".join(f"{c:>11}" for c in cols))
        for fam, by_method in table.items():
            for m, rec in by_method.items():
                row = rec[kind]
                print(f"{fam:<22}{m:<20}" + "".join(f"{row.get(c, 0):>11}" for c in cols))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="1,2", help="comma-separated scene seeds")
    p.add_argument("--batches", type=int, default=8, help="batches per seed and family")
    p.add_argument("--families", default=",".join(FAMILIES), help="comma-separated scene families")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated: midpoint, planner, search")
    p.add_argument("--no-order", action="store_true", help="skip the reference-order runs (faster)")
    p.add_argument("--perceived", type=int, default=0, metavar="N",
                   help="also judge perception's grasps on the first N rendered batches per family and seed")
    p.add_argument("--ceiling", type=int, default=0, metavar="N",
                   help="also run the closed-loop ceiling on batches 1..N per family and seed (midpoint, planner)")
    p.add_argument("--json", action="store_true", help="last stdout line: one JSON object")
    a = p.parse_args(argv)
    try:
        seeds = [int(s) for s in a.seeds.split(",") if s.strip()]
    except ValueError:
        print(f"bench_grasp_planner: --seeds must be comma-separated integers, got {a.seeds!r}", file=sys.stderr)
        return 2
    families = [f.strip() for f in a.families.split(",") if f.strip()]
    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    bad = [f for f in families if f not in FAMILIES] + [m for m in methods if m not in METHODS]
    if bad or not seeds or a.batches < 1 or not methods or a.perceived < 0 or a.ceiling < 0:
        print(f"bench_grasp_planner: unknown family/method {bad} or empty seeds/batches/methods "
              f"(families {list(FAMILIES)}, methods {list(METHODS)})", file=sys.stderr)
        return 2
    print(f"options: seeds={seeds} batches={a.batches} families={families} methods={methods} "
          f"order={not a.no_order}")
    t0 = time.perf_counter()
    table, plan_time, planned = run(families, seeds, a.batches, methods, not a.no_order)
    print_table(table, not a.no_order)
    totals = {m: {k: {} for k in ("pick", "order")} for m in methods}
    for by_method in table.values():
        for m, rec in by_method.items():
            for k in ("pick", "order"):
                totals[m][k] = add(totals[m][k], rec[k])
    print("\ntotal short+coll (pick / order): " + ", ".join(
        f"{m} {totals[m]['pick'].get('short_coll', 0)} / {totals[m]['order'].get('short_coll', '-')}"
        for m in methods))
    perceived = None
    if a.perceived:
        ptable, grasp_ms = run_perceived(families, seeds, a.perceived)
        perceived = {"families": ptable, "grasp_stage_ms_median": float(np.median(grasp_ms))}
        print("\n[perceived] each detection's grasp judged against the true world (perception on rendered frames)")
        cols = ("clusters", "success", "short", "coll", "low", "pinned", "not_found", "short_coll")
        print(f"{'family':<22}{'method':<20}" + "".join(f"{c:>11}" for c in cols))
        for fam, by_method in ptable.items():
            for m, row in by_method.items():
                print(f"{fam:<22}{m:<20}" + "".join(f"{row.get(c, 0):>11}" for c in cols))
        print(f"perception's grasp stage: median {perceived['grasp_stage_ms_median']:.1f} ms per frame")
    ceiling = None
    if a.ceiling:
        ceiling = run_ceilings(families, seeds, a.ceiling)
        print(f"\n[ceiling] closed-loop ceiling, batches 1..{a.ceiling} per seed: sorted / on belt")
        for fam, by_method in ceiling.items():
            print(f"{fam:<22}" + "".join(
                f"{m:>10} {r['sorted']:>3}/{r['on_belt']:<3} {100.0 * r['sorted'] / max(r['on_belt'], 1):5.1f} %"
                for m, r in by_method.items()))
    per_cluster_ms = 1000.0 * plan_time / planned if planned else float("nan")
    print(f"planner time: {per_cluster_ms:.1f} ms per cluster (true geometry, all other clusters as neighbours); "
          f"bench {time.perf_counter() - t0:.0f} s")
    if a.json:
        print(json.dumps({"families": table, "totals": totals, "planner_ms_per_cluster": per_cluster_ms,
                          "perceived": perceived, "ceiling": ceiling,
                          "options": {"seeds": seeds, "batches": a.batches, "families": families,
                                      "methods": methods, "order": not a.no_order,
                                      "perceived": a.perceived, "ceiling": a.ceiling}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

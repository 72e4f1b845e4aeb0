"""Cycle time per cluster and per batch for the 3-4-5 profile (Eq 36) and the faster options.

Runs the pure sorting line (grasp_fce_robot_sim.robot.sorting_line) in simulated time on generated
batches, with targets at the true grasp points (stacking order: upper clusters first) and an
instant evaluation, once per profile, and prints one table. Also prints the article's A -> D time.

    . scripts/setup_env.sh && python benchmarks/bench_cycle.py [--batches 4] [--family mixed] [--seed 1]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from progress import Progress

from grasp_fce_common.gripper import GripperGeometry
from grasp_fce_robot_sim.robot.grasp_outcome import PickResult
from grasp_fce_robot_sim.robot.kinematics import ToolPose
from grasp_fce_robot_sim.robot.robot_config import load_robot_config
from grasp_fce_robot_sim.robot.sorting_line import BatchDone, EvaluationRequest, PickReport, SortingLine
from grasp_fce_robot_sim.robot.target_queue import Target, TargetBatch
from grasp_fce_robot_sim.robot.trajectory import pick_trajectory, poly345_path_time, segment_time_a_to_d
from grasp_fce_robot_sim.world.scene_generator import generate_batch
from grasp_fce_robot_sim.world.true_factors import stalk_truth

ROOT = Path(__file__).resolve().parents[1]
PROFILES = [
    ("poly345 (article)", "poly345", 60.0),
    ("ruckig jerk 60", "ruckig", 60.0),
    ("ruckig jerk 100", "ruckig", 100.0),
    ("ruckig no jerk limit", "ruckig", 0.0),
    ("ruckig_blended jerk 60", "ruckig_blended", 60.0),
    ("ruckig_blended jerk 100", "ruckig_blended", 100.0),
]


def targets_from_truth(world, gripper: GripperGeometry) -> TargetBatch:
    """Upper clusters first (reverse stacking order), at their true grasp points."""
    order = list(reversed(world.stacking_order()))
    ts = []
    for prio, cid in enumerate(order, start=1):
        st = stalk_truth(world.clusters[cid], gripper)
        ts.append(Target(cid, prio, st.grasp_point, st.grasp_yaw))
    return TargetBatch(world.batch_id, tuple(ts))


def run_profile(cfg, family: str, seed: int, batches: int) -> dict:
    cfg = replace(cfg, cycle=replace(cfg.cycle, batches=batches, family=family, seed=seed,
                                     reevaluate_after_each_pick=False))
    gripper = cfg.gripper      # the one GripperGeometry (grasp_fce_common.gripper)
    line = SortingLine(cfg, lambda b: generate_batch(family, seed, b))
    dt = 1.0 / cfg.motion.control_rate
    picks, done = [], []
    wall0 = time.perf_counter()
    while not line.finished:
        line.tick(dt, 0.0)
        events, line.events = line.events, []
        for ev in events:
            if isinstance(ev, EvaluationRequest):
                line.evaluation_published(0.0)
                line.submit_targets(targets_from_truth(ev.world, gripper), 0.0)
            elif isinstance(ev, PickReport) and ev.cycle_time > 0:
                picks.append(ev)
            elif isinstance(ev, BatchDone):
                done.append(ev)
    cycles = np.array([p.cycle_time for p in picks])
    ok = [p for p in picks if p.result == PickResult.SUCCESS]
    return {
        "picks": len(picks), "success": len(ok),
        "cycle_mean": float(cycles.mean()) if len(cycles) else float("nan"),
        "cycle_success": float(np.mean([p.cycle_time for p in ok])) if ok else float("nan"),
        "batch_mean": float(np.mean([d.timing.stop_duration for d in done])),
        "window": float(np.mean([c.window for d in done for c in d.timing.eq37])) if done else float("nan"),
        "wall": time.perf_counter() - wall0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=4)
    ap.add_argument("--family", default="mixed")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="one JSON object as the last stdout line")
    ap.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write cycle_breakdown.png into DIR")
    args = ap.parse_args()
    rows = []
    progress = Progress(len(PROFILES))
    cfg = load_robot_config(ROOT / "config" / "robot.yaml", ROOT / "config" / "gripper.yaml")
    m = cfg.motion
    print(f"Article A->D (0.4 + 1.0 + 0.4 m, a_max {m.a_max} m/s^2), 3-4-5: "
          f"{poly345_path_time([cfg.path.s_ab, cfg.path.s_bc, cfg.path.s_cd], m.a_max):.4f} s")
    home = ToolPose(*cfg.path.home, 0.0)
    print(f"\nfamily {args.family}, seed {args.seed}, {args.batches} batches, grasp {m.grasp_time} s, "
          f"release T_d {m.release_time} s, control rate {m.control_rate} Hz; evaluation instant, "
          "targets at the true grasp points, upper clusters first\n")
    head = (f"{'profile':<26}{'A->D s':>8}{'pick cycle s':>14}{'ok-pick s':>11}{'Eq37 win s':>12}"
            f"{'batch stop s':>14}{'picks':>7}{'ok':>5}{'sim wall s':>12}")
    print(head)
    print("-" * len(head))
    for label, profile, jerk in PROFILES:
        mc = replace(cfg, motion=replace(m, profile=profile, jerk_max=jerk))
        traj, _ = pick_trajectory(home, np.array([0.0, 0.0, 0.05]), 0.0, mc.path, mc.motion)
        r = run_profile(mc, args.family, args.seed, args.batches)
        rows.append({"profile": label, "a_to_d_s": segment_time_a_to_d(traj), "cycle_mean_s": r["cycle_mean"],
                     "cycle_success_s": r["cycle_success"], "eq37_window_s": r["window"],
                     "batch_stop_s": r["batch_mean"], "picks": r["picks"], "successes": r["success"]})
        progress.step(f"{label} done")
        print(f"{label:<26}{segment_time_a_to_d(traj):>8.3f}{r['cycle_mean']:>14.3f}{r['cycle_success']:>11.3f}"
              f"{r['window']:>12.3f}{r['batch_mean']:>14.3f}{r['picks']:>7d}{r['success']:>5d}{r['wall']:>12.2f}")
    print("\npick cycle: approach from C (or home) over B to A, grasp, lift, transfer, lower, release, return to C "
          "(failed grasps: lift back to B); batch stop: STOPPED_AT_EVALUATION to RESUMING.")
    result = {"profiles": rows, "family": args.family, "seed": args.seed, "batches": args.batches}
    if args.plot is not None:
        import plots

        for path in plots.cycle(result, args.plot):
            print(f"wrote {path}")
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()

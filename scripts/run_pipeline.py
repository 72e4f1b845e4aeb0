"""Run the simulated sorting line end to end and print what happened.

Starts robot_sim_node, perception_node and evaluator_node as separate
processes through their installed entry points (as a user starts them), with
the shipped parameter files, and watches the topics: conveyor state, the
ranked targets and the pick outcomes. Runs the same generated batches once per
method (improved FCE, then the existing-FCE baseline) and prints a comparison.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

from grasp_fce_msgs.msg import ConveyorState, GraspTargetArray, PickOutcome, SceneTruth

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
RESULT_NAMES = {
    getattr(PickOutcome, n): n for n in dir(PickOutcome)
    if n.isupper() and isinstance(getattr(PickOutcome, n), int)
}


@dataclass
class BatchRecord:
    batch_id: int
    targets: list[tuple[int, int]] = field(default_factory=list)  # (priority, cluster id)
    eval_time: float = float("nan")
    outcomes: list[PickOutcome] = field(default_factory=list)
    states: list[int] = field(default_factory=list)
    clusters_in_world: int = 0


def _exe(package: str, name: str) -> str:
    path = ROOT / "install" / package / "lib" / package / name
    if not path.is_file():
        sys.exit(f"run_pipeline: {path} is missing; run scripts/setup_env.sh first")
    return str(path)


def _params(*names: str) -> list[str]:
    args: list[str] = []
    for name in names:
        args += ["--params-file", str(CONFIG / name)]
    return args


def _override_file(path: Path, node: str, params: dict) -> Path:
    """The run's choices as a parameter file, given after the shipped ones.

    `-p name:=value` binds to /** and loses to a /node_name section of a
    parameter file (ROS precedence), so overrides go into a file of their own.
    """
    path.write_text(yaml.safe_dump({node: {"ros__parameters": params}}))
    return path


def _start(cmd: list[str], log_path: Path) -> subprocess.Popen:
    log = log_path.open("w")
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=os.environ.copy())


def run_method(method: str, args: argparse.Namespace, log_dir: Path) -> dict[int, BatchRecord]:
    """One full run of `args.batches` batches with the evaluator set to `method`."""
    evaluator_overrides = _override_file(log_dir / f"{method}_evaluator_overrides.yaml", "/evaluator_node",
                                         {"method": method})
    procs = {
        "evaluator_node": _start(
            [_exe("grasp_fce_evaluator", "evaluator_node"), "--ros-args", *_params("evaluator.yaml"),
             "--params-file", str(evaluator_overrides)], log_dir / f"{method}_evaluator.log"),
        "perception_node": _start(
            [_exe("grasp_fce_perception", "perception_node"), "--ros-args",
             *_params("gripper.yaml", "camera.yaml", "perception.yaml")], log_dir / f"{method}_perception.log"),
    }
    records: dict[int, BatchRecord] = {}
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("pipeline_observer", context=context)
    reliable = QoSProfile(depth=50, reliability=QoSReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    finished: set[int] = set()

    def record(batch_id: int) -> BatchRecord:
        return records.setdefault(batch_id, BatchRecord(batch_id))

    def on_state(msg: ConveyorState) -> None:
        rec = record(msg.batch_id)
        if not rec.states or rec.states[-1] != msg.state:
            rec.states.append(msg.state)
        if msg.state in (ConveyorState.RESUMING,) and msg.batch_id >= 1:
            finished.add(msg.batch_id)

    def on_targets(msg: GraspTargetArray) -> None:
        rec = record(msg.batch_id)
        rec.targets = [(t.priority, t.cluster_id) for t in msg.targets]
        rec.eval_time = msg.evaluation_time

    def on_truth(msg: SceneTruth) -> None:
        rec = record(msg.batch_id)
        rec.clusters_in_world = max(rec.clusters_in_world, len(msg.clusters))

    node.create_subscription(SceneTruth, "/sim/ground_truth", on_truth, latched)
    node.create_subscription(ConveyorState, "/conveyor/state", on_state, latched)
    node.create_subscription(GraspTargetArray, "/fce/grasp_targets", on_targets, reliable)
    node.create_subscription(PickOutcome, "/robot/pick_outcome", lambda m: record(m.batch_id).outcomes.append(m),
                             reliable)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    # Let perception and the evaluator join the graph before the line starts.
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        names = {n for n, _ in node.get_node_names_and_namespaces()}
        if {"evaluator_node", "perception_node"} <= names:
            break
        executor.spin_once(timeout_sec=0.1)
    overrides = _override_file(log_dir / "robot_sim_overrides.yaml", "/robot_sim_node", {"cycle": {
        "batches": args.batches, "family": args.family, "seed": args.seed,
        "n_clusters": args.clusters, "time_scale": args.time_scale,
        "reevaluate_after_each_pick": args.reevaluate}})
    procs["robot_sim_node"] = _start(
        [_exe("grasp_fce_robot_sim", "robot_sim_node"), "--ros-args",
         *_params("gripper.yaml", "camera.yaml", "world.yaml", "robot.yaml"), "--params-file", str(overrides)],
        log_dir / f"{method}_robot_sim.log")
    deadline = time.monotonic() + args.timeout
    try:
        while len(finished) < args.batches and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            for name, proc in procs.items():
                if proc.poll() is not None and proc.returncode != 0:
                    raise RuntimeError(f"{name} exited with {proc.returncode}; see {log_dir}/{method}_{name[:-5]}.log")
        # the outcome of the last pick may still be in flight
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        if len(finished) < args.batches:
            print(f"WARNING: only {len(finished)} of {args.batches} batches finished within {args.timeout:.0f} s")
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in procs.values():
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return {b: r for b, r in records.items() if b >= 1}


def summarise(method: str, records: dict[int, BatchRecord]) -> dict[str, float]:
    picks = [o for r in records.values() for o in r.outcomes]
    ok = sum(1 for o in picks if o.success)
    damaged = sum(len(o.damaged_cluster_ids) for o in picks)
    print(f"\n=== {method} ===")
    for batch_id in sorted(records):
        rec = records[batch_id]
        order = " ".join(f"{cid}" for _p, cid in sorted(rec.targets))
        results = ", ".join(
            f"{o.cluster_id}:{'ok' if o.success else RESULT_NAMES.get(o.result, o.result)}" for o in rec.outcomes)
        print(f"batch {batch_id}: {rec.clusters_in_world} clusters on the belt, {len(rec.targets)} ranked "
              f"[{order}] in {rec.eval_time * 1000:.1f} ms; picks {results}")
    rate = ok / len(picks) if picks else float("nan")
    cycle = [o.cycle_time for o in picks if o.cycle_time > 0]
    mean_cycle = sum(cycle) / len(cycle) if cycle else float("nan")
    on_belt = sum(r.clusters_in_world for r in records.values())
    print(f"clusters on the belt: {on_belt}, picks: {len(picks)}, successful: {ok} ({rate:.1%}), "
          f"clusters damaged: {damaged}, mean pick cycle {mean_cycle:.2f} s")
    return {"on_belt": on_belt, "picks": len(picks), "success_rate": rate, "damaged": damaged,
            "cycle": mean_cycle, "sorted": ok / on_belt if on_belt else float("nan")}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batches", type=int, default=3, help="conveyor batches per method (default 3)")
    parser.add_argument("--family", default="mixed",
                        help="scene family (see docs/world.md; default mixed)")
    parser.add_argument("--seed", type=int, default=1, help="world seed (default 1)")
    parser.add_argument("--clusters", type=int, default=0, help="clusters per batch, 0 = family default")
    parser.add_argument("--time-scale", type=float, default=0.0,
                        help="robot motion time scale: 1 = real time, 0 = as fast as possible (default 0)")
    parser.add_argument("--reevaluate", action="store_true",
                        help="evaluate again after every pick (default: once per batch, as the article)")
    parser.add_argument("--methods", default="improved_fce,existing_fce", help="comma-separated methods")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds per method (default 300)")
    parser.add_argument("--log-dir", default=str(ROOT / "log" / "pipeline"), help="node logs go here")
    args = parser.parse_args(argv)
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    print(f"grasp-fce pipeline: {args.batches} batch(es), family {args.family}, seed {args.seed}, "
          f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}; node logs in {log_dir}")
    summaries = {}
    for method in [m.strip() for m in args.methods.split(",") if m.strip()]:
        summaries[method] = summarise(method, run_method(method, args, log_dir))
    if len(summaries) > 1:
        print("\n=== comparison ===")
        print(f"{'method':<14} {'on belt':>7} {'picks':>5} {'success':>8} {'sorted':>7} {'damaged':>7} {'cycle s':>7}")
        for method, s in summaries.items():
            print(f"{method:<14} {s['on_belt']:>7} {s['picks']:>5} {s['success_rate']:>8.1%} {s['sorted']:>7.1%} "
                  f"{s['damaged']:>7} {s['cycle']:>7.2f}")
        print("success = successful picks / picks; sorted = successful picks / clusters on the belt")
    return 0 if all(s["picks"] > 0 for s in summaries.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())

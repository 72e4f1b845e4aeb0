"""Run the simulated sorting line end to end, once per method, and print what a line operator sees.

For each FCE method: starts evaluator_node, perception_node and robot_sim_node as separate
processes through their installed entry points (as a user starts them), with the shipped
parameter files, and reads the robot's per-batch reports from /diagnostics (counts, clusters
left on the belt by reason, Eq 37, times) and its pick outcomes. The method `ceiling` is the
closed-loop ceiling on the same worlds (grasp_fce_robot_sim.robot.closed_loop_ceiling: perfect
information, the outcome model as judge, safest pick first; pure, no processes). Closed loop by
default (re-image and re-rank after every pick); --open-loop for one evaluation per batch.

Prints per method the batches and the totals, then the comparison table with each method's
sorted share as a fraction of the ceiling's; with --json the last stdout line is
{"methods": {"<method>": {on_belt, sorted, damaged, attempts, successes, refused,
left_on_belt: {reason: count}, eq37_held, pick_cycle_s, sorted_per_min,
grasp_outcomes: {PickResult name: grasps}, grasp_outcomes_by_plan_score: {band: {PickResult name: grasps}}}}}
(the bands of the planner score of the grasped pose: batch_report.SCORE_BANDS).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import yaml

from grasp_fce_robot_sim.line_description import (
    NodeDescription,
    command,
    cycle_overrides,
    line_nodes,
    override_document,
)

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
FCE_METHODS = ("improved_fce", "existing_fce")
CEILING = "ceiling"
JSON_KEYS = ("on_belt", "sorted", "damaged", "attempts", "successes", "refused", "left_on_belt", "eq37_held",
             "pick_cycle_s", "sorted_per_min", "grasp_outcomes", "grasp_outcomes_by_plan_score")


@dataclass
class MethodRun:
    """What one method's run produced: the robot's batch reports and the outcomes per batch."""

    method: str
    reports: list = field(default_factory=list)           # BatchReport, in batch order
    outcomes: dict[int, list] = field(default_factory=dict)   # batch id -> PickOutcome (not refusals)
    complete: bool = True
    note: str = ""


# --- stage 1: options -------------------------------------------------------------------------------------
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batches", type=int, default=3, help="conveyor batches per method (default 3)")
    parser.add_argument("--family", default="mixed", help="scene family (see docs/world.md; default mixed)")
    parser.add_argument("--seed", type=int, default=1, help="world seed (default 1)")
    parser.add_argument("--clusters", type=int, default=0, help="clusters per batch, 0 = family default")
    parser.add_argument("--time-scale", type=float, default=0.0,
                        help="robot motion time scale: 1 = real time, 0 = as fast as possible (default 0; "
                             "line times are the same, docs/robot.md)")
    parser.add_argument("--open-loop", action="store_true",
                        help="one evaluation per batch (default: closed loop, re-ranked after every pick)")
    parser.add_argument("--methods", default=",".join((*FCE_METHODS, CEILING)),
                        help="comma-separated: improved_fce, existing_fce, ceiling (default all three)")
    parser.add_argument("--ceiling-grasp", choices=("planner", "midpoint"), default="planner",
                        help="the ceiling's grasp poses on the true geometry: the grasp planner (default) or the "
                             "article's A-B / E-B midpoint")
    parser.add_argument("--timeout", type=float, default=None,
                        help="wall seconds per method (default 90 per batch, at least 300)")
    parser.add_argument("--log-dir", default=str(ROOT / "log" / "pipeline"), help="node logs go here")
    parser.add_argument("--evaluator-config", default="evaluator.yaml",
                        help="evaluator parameter file: evaluator.yaml (article structure, hand-set judgements; "
                             "default), evaluator_calibrated.yaml (judgements fitted by fce_calibrate, "
                             "docs/fce.md), or a path of your own")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = parser.parse_args(argv)
    args.method_list = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in args.method_list if m not in (*FCE_METHODS, CEILING)]
    if unknown or not args.method_list:
        parser.error(f"--methods: unknown {unknown or 'empty list'}; choose from {', '.join((*FCE_METHODS, CEILING))}")
    if args.batches < 1:
        parser.error("--batches must be >= 1")
    if args.timeout is None:
        args.timeout = max(300.0, 90.0 * args.batches)
    if "/" in args.evaluator_config or not (CONFIG / args.evaluator_config).is_file():
        path = Path(args.evaluator_config).resolve()
        if not path.is_file():
            parser.error(f"--evaluator-config: no file {args.evaluator_config} (in config/ or as a path)")
        args.evaluator_config = str(path)
    return args


def robot_overrides(args: argparse.Namespace) -> dict:
    """The run's choices for robot_sim_node's cycle (the same for every method and the ceiling)."""
    return cycle_overrides(args.batches, args.family, args.seed, args.clusters, args.time_scale, not args.open_loop)


# --- stage 2: processes -----------------------------------------------------------------------------------
def _start_command(node: NodeDescription, log_dir: Path, method: str) -> list[str]:
    """The node's command line from the shared line description (the launch file uses the same)."""
    override = None
    if node.overrides:
        override = log_dir / f"{method}_{node.name}_overrides.yaml"
        override.write_text(yaml.safe_dump(override_document(node)))
    cmd = command(node, ROOT / "install", CONFIG, override)
    if not Path(cmd[0]).is_file():
        print(f"run_pipeline: {cmd[0]} is missing; run scripts/setup_env.sh first", file=sys.stderr)
        raise SystemExit(2)
    return cmd


def start_process(cmd: list[str], log_path: Path) -> subprocess.Popen:
    log = log_path.open("w")
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=os.environ.copy())


def start_evaluation_nodes(method: str, log_dir: Path, evaluator_config: str = "evaluator.yaml"
                           ) -> dict[str, subprocess.Popen]:
    nodes = {n.name: n for n in line_nodes(method, evaluator_config=evaluator_config)}
    return {name: start_process(_start_command(nodes[name], log_dir, method), log_dir / f"{method}_{name}.log")
            for name in ("evaluator_node", "perception_node")}


def start_robot(method: str, args: argparse.Namespace, log_dir: Path) -> subprocess.Popen:
    robot = next(n for n in line_nodes(method if method in FCE_METHODS else FCE_METHODS[0], robot_overrides(args))
                 if n.name == "robot_sim_node")
    return start_process(_start_command(robot, log_dir, method), log_dir / f"{method}_robot_sim.log")


def stop_processes(procs: dict[str, subprocess.Popen]) -> None:
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for proc in procs.values():
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()


# --- stage 3: observing the line ------------------------------------------------------------------------
class Observer:
    """A ROS node of its own context that collects the robot's batch reports and pick outcomes."""

    def __init__(self, run: MethodRun, total: int = 0) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, QoSReliabilityPolicy

        from grasp_fce_msgs.msg import PickOutcome
        from grasp_fce_robot_sim.node.ros_messages import batch_report_from_status

        self.run = run
        self.start = time.monotonic()
        self._refused = (PickOutcome.REFUSED_STALE, PickOutcome.REFUSED_UNREACHABLE, PickOutcome.REFUSED_DUPLICATE)
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("pipeline_observer", context=self.context)
        reliable = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                report = batch_report_from_status(st)
                if report is not None and all(r.batch_id != report.batch_id for r in run.reports):
                    run.reports.append(report)
                    spent = time.monotonic() - self.start
                    k = len(run.reports)
                    eta = f", ETA {spent / k * (total - k):.0f} s" if total else ""
                    print(f"  [{run.method} {k}/{total or '?'}] batch {report.batch_id}: sorted {report.sorted} of "
                          f"{report.on_belt}; elapsed {spent:.0f} s{eta}", file=sys.stderr, flush=True)

        def on_outcome(msg: PickOutcome) -> None:
            if msg.result not in self._refused:
                run.outcomes.setdefault(int(msg.batch_id), []).append(msg)

        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, reliable)
        self.node.create_subscription(PickOutcome, "/robot/pick_outcome", on_outcome, reliable)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, done: Callable[[], bool], timeout: float,
                   procs: dict[str, subprocess.Popen] | None = None) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.1)
            for name, proc in (procs or {}).items():
                if proc.poll() is not None and proc.returncode != 0:
                    raise RuntimeError(f"{name} exited with {proc.returncode}")
        return done()

    def nodes_present(self, names: set[str]) -> bool:
        return names <= {n for n, _ in self.node.get_node_names_and_namespaces()}

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def run_line_method(method: str, args: argparse.Namespace, log_dir: Path) -> MethodRun:
    """One full run of `args.batches` batches with the evaluator set to `method`."""
    run = MethodRun(method)
    procs = start_evaluation_nodes(method, log_dir, args.evaluator_config)
    observer = Observer(run, args.batches)
    try:
        # Let perception and the evaluator join the graph before the line starts (the robot also waits
        # for their subscriptions to match before it publishes a frame).
        observer.spin_until(lambda: observer.nodes_present({"evaluator_node", "perception_node"}), 20.0)
        procs["robot_sim_node"] = start_robot(method, args, log_dir)
        run.complete = observer.spin_until(lambda: len(run.reports) >= args.batches, args.timeout, procs)
        observer.spin_until(lambda: False, 0.5)          # the last outcome may still be in flight
        if not run.complete:
            run.note = f"only {len(run.reports)} of {args.batches} batches finished within {args.timeout:.0f} s"
    except RuntimeError as exc:
        run.complete = False
        run.note = f"{exc}; see the logs in {log_dir}"
    finally:
        stop_processes(procs)
        observer.close()
    run.reports.sort(key=lambda r: r.batch_id)
    return run


def run_ceiling_method(args: argparse.Namespace) -> MethodRun:
    """The closed-loop ceiling on the worlds robot_sim_node generates for the same options."""
    from grasp_fce_common.parameter_file import find_config
    from grasp_fce_robot_sim.robot.closed_loop_ceiling import run_ceiling
    from grasp_fce_robot_sim.robot.robot_config import load_robot_config
    from grasp_fce_robot_sim.world.scene_generator import generate_batch, load_world_config

    config = load_robot_config(CONFIG / "gripper.yaml", CONFIG / "robot.yaml")
    config = replace(config, cycle=replace(config.cycle, **robot_overrides(args)))
    world_file = find_config("world.yaml", "grasp_fce_robot_sim")
    world_config = load_world_config(world_file) if world_file else None
    c = config.cycle

    def world(batch_id: int):
        return generate_batch(c.family, c.seed, batch_id, c.n_clusters or None, config=world_config)

    return MethodRun(CEILING, reports=run_ceiling(config, world, grasp_method=args.ceiling_grasp))


# --- stage 4: reporting ----------------------------------------------------------------------------------
def _fmt(value: float | None, spec: str, missing: str = "n/a") -> str:
    return missing if value is None else format(value, spec)


def print_method(run: MethodRun) -> dict:
    from grasp_fce_robot_sim.robot.batch_report import LEFT_TEXT, aggregate, failed_grasps_text
    from grasp_fce_robot_sim.robot.grasp_outcome import PickResult

    print(f"\n=== {run.method} ===")
    for r in run.reports:
        picks = " ".join(f"{o.cluster_id}:{'ok' if o.success else PickResult(o.result).name.removeprefix('FAILED_')}"
                         for o in run.outcomes.get(r.batch_id, []))
        print(r.summary())
        if picks:
            print(f"  picks (target id:result): {picks}")
        for d in r.left_detail:
            print(f"  left: {d}")
    if run.note:
        print(f"WARNING: {run.method}: {run.note}")
    totals = aggregate(run.reports)
    left = ", ".join(f"{LEFT_TEXT[k]} {n}" for k, n in totals["left_on_belt"].items() if n) or "none"
    failed = failed_grasps_text(totals["grasp_outcomes"])
    print(f"total: {totals['on_belt']} clusters on the belt, sorted {totals['sorted']} "
          f"({_fmt(totals['sorted_share'], '.1%')}), damaged {totals['damaged']}, attempts {totals['attempts']} "
          f"(success per attempt {_fmt(totals['success_per_attempt'], '.1%')}"
          f"{f'; failed: {failed}' if failed else ''}), refused {totals['refused']}; "
          f"left on the belt: {left}; Eq 37 held {_fmt(totals['eq37_held'], '.0%')}; pick cycle "
          f"{_fmt(totals['pick_cycle_s'], '.2f')} s; {_fmt(totals['sorted_per_min'], '.1f')} sorted/min")
    bands = totals["grasp_outcomes_by_plan_score"]
    if set(bands) - {"none"}:
        print("grasps by the planner score of the grasped pose (mm): " + "; ".join(
            f"{band} {sum(g.values())} ({g.get('SUCCESS', 0)} succeeded)" for band, g in bands.items()))
    return totals


def print_comparison(totals: dict[str, dict]) -> None:
    ceiling = totals.get(CEILING, {}).get("sorted_share")
    print("\n=== comparison ===")
    head = (f"{'method':<13} {'on belt':>7} {'sorted':>6} {'share':>6} {'of ceil':>7} {'damaged':>7} {'attempts':>8} "
            f"{'ok/att':>6} {'refused':>7} {'left':>4} {'Eq37':>5} {'cycle s':>7} {'per min':>7}")
    print(head)
    print("-" * len(head))
    for method, t in totals.items():
        share = t["sorted_share"]
        of_ceiling = share / ceiling if share is not None and ceiling else None
        print(f"{method:<13} {t['on_belt']:>7} {t['sorted']:>6} {_fmt(share, '.1%'):>6} "
              f"{_fmt(of_ceiling, '.0%'):>7} {t['damaged']:>7} {t['attempts']:>8} "
              f"{_fmt(t['success_per_attempt'], '.0%'):>6} {t['refused']:>7} {sum(t['left_on_belt'].values()):>4} "
              f"{_fmt(t['eq37_held'], '.0%'):>5} {_fmt(t['pick_cycle_s'], '.2f'):>7} "
              f"{_fmt(t['sorted_per_min'], '.1f'):>7}")
    print("share = sorted / on belt; of ceil = share / the ceiling's share; ok/att = successes per attempt "
          "(grasps executed; refusals apart); Eq37 = share of evaluations within T_total + T_d; per min = sorted "
          "per minute of line time (belt moves included)")


def json_line(totals: dict[str, dict]) -> str:
    return json.dumps({"methods": {m: {k: t[k] for k in JSON_KEYS} for m, t in totals.items()}})


# --- main -------------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    print(f"grasp-fce pipeline: {args.batches} batch(es), family {args.family}, seed {args.seed}, "
          f"{'open' if args.open_loop else 'closed'} loop, methods {', '.join(args.method_list)}, "
          f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}; node logs in {log_dir}")
    runs = [run_ceiling_method(args) if m == CEILING else run_line_method(m, args, log_dir) for m in args.method_list]
    totals = {run.method: print_method(run) for run in runs}
    print_comparison(totals)
    if args.json:
        print(json_line(totals))
    return 0 if all(run.complete and run.reports for run in runs) else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""The closed-loop line over many worlds: bench_line.py for every family x seed, summed per family
against the closed-loop ceiling.

    . scripts/setup_env.sh && python benchmarks/bench_line_suite.py [--families mixed,position_constraints]
        [--seeds 2,3,5] [--batches 5] [--methods improved_fce,ceiling] [--jobs 2] [--set NAME=JSON]
        [--cycle NAME=JSON] [--explain-damage] [--json]

Why: issue 9 judges the line by its sorted share against the ceiling's, per family and on any
seed; one bench_line run is one world. This runs bench_line.py once per family and seed (each in
its own process, `--jobs` at a time; --set / --cycle / --latency / --batches are passed on) and
prints, per run and per family: clusters on the belt, sorted by each method, the line's sorted
count as a share of the ceiling's ("of ceiling"), damaged, grasps (attempts) and seconds of line
time per sorted cluster, plus the runs where a method sorts less than 80 % of the ceiling, and
the gap to the ceiling: the clusters the ceiling sorted and the line left, by why the line left
them (ceiling_gap.py: never seen, pinned, finger collision, predicted to fail, ...); with
--explain-damage also the damaged clusters by cause (damage_causes.py), summed per family.

With --json the last stdout line is one JSON object:
{"families": {family: {"runs": n, "methods": {method: TOTALS}, "of_ceiling": {method: share},
                       "gap_to_ceiling": {method: {category: clusters}}}},
 "all": {"runs": n, "methods": {method: TOTALS}, "of_ceiling": {method: share}, "gap_to_ceiling": {...}},
 (with --explain-damage each family and "all" also "damage_causes": {method: {cause: clusters}}, and each run its own)
 "below_80": {method: [[family, seed, sorted, ceiling_sorted], ...]},
 "runs": [{"family", "seed", "methods": {method: bench_line's keys}, "gap_to_ceiling"}, ...],
 "batches", "seeds", "set", "cycle", "belt", "true_regions"}
where TOTALS = {on_belt, sorted, damaged, attempts, refused, successes, line_time_s, s_per_sorted,
grasp_outcomes: {PickResult name: grasps}, grasp_outcomes_by_plan_score: {band: {PickResult name: grasps}}}
(line time = each run's sorted / sorted_per_min, belt moves included; grasp_outcomes: the grasps by outcome,
so the failed ones say where the time went; grasp_outcomes_by_plan_score: the same within each band of the
planner's score of the grasped pose, batch_report.SCORE_BANDS, so the table says how far the score foretells
the outcome). "of ceiling" needs ceiling in --methods. A run that fails stops the suite with its command and
stderr.

Run time: one 5-batch run takes 15-40 s per method on this machine (2026-12-22), the ceiling a
few seconds; --jobs runs that many at once (one core each).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ceiling_gap import GAP_CATEGORIES, add
from damage_causes import DAMAGE_CAUSES

from grasp_fce_robot_sim.robot.batch_report import SCORE_BANDS, failed_grasps_text

BENCH_LINE = Path(__file__).resolve().parent / "bench_line.py"
FAMILIES = ("mixed", "position_constraints", "cluster_features", "stalk_features", "robot_pose")
CEILING = "ceiling"
SUMMED = ("on_belt", "sorted", "damaged", "attempts", "refused", "successes")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--families", default="mixed,position_constraints",
                   help=f"comma-separated, of {', '.join(FAMILIES)}")
    p.add_argument("--seeds", default="2,3,5", help="comma-separated world seeds")
    p.add_argument("--batches", type=int, default=5)
    p.add_argument("--methods", default="improved_fce,ceiling", help="improved_fce, existing_fce, ceiling")
    p.add_argument("--latency", type=float, default=1.0, help="evaluation latency, s (bench_line --latency)")
    p.add_argument("--jobs", type=int, default=max(os.cpu_count() or 1, 1), help="runs at once")
    p.add_argument("--set", action="append", default=[], metavar="NAME=JSON", help="passed to bench_line")
    p.add_argument("--cycle", action="append", default=[], metavar="NAME=JSON", help="passed to bench_line")
    p.add_argument("--belt", default="", help="belt colour of the worlds, passed to bench_line")
    p.add_argument("--true-regions", action="store_true",
                   help="perception on the true visible regions (bench_line --true-regions)")
    p.add_argument("--explain-damage", action="store_true",
                   help="damaged clusters by cause (bench_line --explain-damage, damage_causes.py), summed")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    a.family_list = [f.strip() for f in a.families.split(",") if f.strip()]
    bad = [f for f in a.family_list if f not in FAMILIES]
    if bad or not a.family_list:
        p.error(f"--families: unknown {', '.join(bad)} (one of {', '.join(FAMILIES)})" if bad
                else "--families: none given")
    try:
        a.seed_list = [int(s) for s in a.seeds.split(",") if s.strip()]
    except ValueError:
        p.error(f"--seeds: expected comma-separated integers, got {a.seeds!r}")
    if not a.seed_list:
        p.error("--seeds: none given")
    if a.batches < 1:
        p.error("--batches must be >= 1")
    if a.jobs < 1:
        p.error("--jobs must be >= 1")
    return a


def run_command(a: argparse.Namespace, family: str, seed: int) -> list[str]:
    cmd = [sys.executable, str(BENCH_LINE), "--family", family, "--seed", str(seed), "--batches", str(a.batches),
           "--methods", a.methods, "--latency", str(a.latency), "--json"]
    for item in a.set:
        cmd += ["--set", item]
    for item in a.cycle:
        cmd += ["--cycle", item]
    if a.belt:
        cmd += ["--belt", a.belt]
    if a.true_regions:
        cmd.append("--true-regions")
    if a.explain_damage:
        cmd.append("--explain-damage")
    return cmd


def run_one(cmd: list[str]) -> dict:
    """bench_line's JSON object of one run; a failed run raises with its command and stderr."""
    out = subprocess.run(cmd, capture_output=True, text=True)
    lines = out.stdout.strip().splitlines()
    if out.returncode != 0 or not lines:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {out.returncode}):\n{out.stderr.strip()[-2000:]}")
    return json.loads(lines[-1])


def totals(runs: list[dict]) -> dict:
    """Per method: the summed counts, line time and seconds per sorted cluster; share of the ceiling."""
    methods: dict[str, dict] = {}
    for run in runs:
        for m, t in run["methods"].items():
            acc = methods.setdefault(m, {k: 0 for k in SUMMED} | {"line_time_s": 0.0, "grasp_outcomes": {},
                                                                   "grasp_outcomes_by_plan_score": {}})
            for k in SUMMED:
                acc[k] += int(t[k])
            acc["grasp_outcomes"] = add(acc["grasp_outcomes"], t.get("grasp_outcomes", {}))
            bands = acc["grasp_outcomes_by_plan_score"]
            for band, g in t.get("grasp_outcomes_by_plan_score", {}).items():
                bands[band] = add(bands.get(band, {}), g)
            if t["sorted"] and t.get("sorted_per_min"):
                acc["line_time_s"] += 60.0 * t["sorted"] / t["sorted_per_min"]
    for acc in methods.values():
        acc["s_per_sorted"] = round(acc["line_time_s"] / acc["sorted"], 3) if acc["sorted"] else None
        acc["line_time_s"] = round(acc["line_time_s"], 2)
    ceiling = methods.get(CEILING, {}).get("sorted")
    of_ceiling = {m: (t["sorted"] / ceiling if ceiling else None) for m, t in methods.items() if m != CEILING}
    gaps: dict[str, dict[str, int]] = {}
    damage: dict[str, dict[str, int]] = {}
    for run in runs:
        for m, g in run.get("gap_to_ceiling", {}).items():
            gaps[m] = add(gaps.get(m, {}), g)
        for m, c in run.get("damage_causes", {}).items():
            damage[m] = add(damage.get(m, {}), c)
    out = {"runs": len(runs), "methods": methods, "of_ceiling": of_ceiling, "gap_to_ceiling": gaps}
    if damage:
        out["damage_causes"] = damage
    return out


def below(runs: list[dict], share: float = 0.8) -> dict[str, list]:
    """Per method: the runs where it sorts less than `share` of the ceiling's sorted clusters."""
    out: dict[str, list] = {}
    for run in runs:
        ceiling = run["methods"].get(CEILING)
        if ceiling is None:
            continue
        for m, t in run["methods"].items():
            if m != CEILING and t["sorted"] < share * ceiling["sorted"]:
                out.setdefault(m, []).append([run["family"], run["seed"], t["sorted"], ceiling["sorted"]])
    return out


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{x:.1%}"


def print_tables(runs: list[dict], families: dict[str, dict], everything: dict, low: dict) -> None:
    methods = list(runs[0]["methods"]) if runs else []
    head = f"{'family':<21} {'seed':>5} {'on belt':>7} " + " ".join(f"{m:>13}" for m in methods)
    print("\n=== runs: sorted (damaged, grasps) ===")
    print(head)
    print("-" * len(head))
    for r in runs:
        cells = " ".join(f"{t['sorted']:>4} ({t['damaged']:>2},{t['attempts']:>3})" for t in r["methods"].values())
        on_belt = next(iter(r["methods"].values()))["on_belt"]
        print(f"{r['family']:<21} {r['seed']:>5} {on_belt:>7} {cells}")
    print("\n=== per family ===")
    head = (f"{'family':<21} {'runs':>4} {'method':<13} {'on belt':>7} {'sorted':>6} {'of ceil':>7} {'damaged':>7} "
            f"{'grasps':>6} {'s/sorted':>8}")
    print(head)
    print("-" * len(head))
    for fam, f in [*families.items(), ("all", everything)]:
        for m, t in f["methods"].items():
            s = "-" if t["s_per_sorted"] is None else f"{t['s_per_sorted']:.2f}"
            print(f"{fam:<21} {f['runs']:>4} {m:<13} {t['on_belt']:>7} {t['sorted']:>6} "
                  f"{_pct(f['of_ceiling'].get(m)):>7} {t['damaged']:>7} {t['attempts']:>6} {s:>8}")
    print("of ceil = sorted / the ceiling's sorted; grasps = attempts executed (refusals apart); s/sorted = line "
          "time (belt moves included) per sorted cluster")
    print("\n=== failed grasps by outcome ===")
    for fam, f in [*families.items(), ("all", everything)]:
        for m, t in f["methods"].items():
            print(f"{fam:<21} {m:<13} {failed_grasps_text(t['grasp_outcomes']) or 'none'}")
    print_score_bands(everything)
    gap_rows = _count_table(families, everything, "gap_to_ceiling", GAP_CATEGORIES, 11,
                            "gap to the ceiling: clusters the ceiling sorted and the line left, by why")
    if gap_rows:
        for fam, m, g in gap_rows:
            under = ", ".join(f"{k.split('.', 1)[1]} {v}" for k, v in g.items() if k.startswith("pinned_under."))
            if under:
                print(f"{fam} {m}: the clusters resting on the pinned ones: {under}")
    _count_table(families, everything, "damage_causes", DAMAGE_CAUSES, 12,
                 "damaged clusters by what the frame before the pick showed of them (damage_causes.py)")
    for m, rows in low.items():
        listed = ", ".join(f"{fam} {seed} ({s} / {c})" for fam, seed, s, c in rows)
        print(f"{m}: below 80 % of the ceiling in {len(rows)} of {len(runs)} runs: {listed}")
    if CEILING in methods and not low:
        print("every method reaches 80 % of the ceiling in every run")


def _count_table(families: dict, everything: dict, key: str, columns: tuple[str, ...], width: int,
                 title: str) -> list[tuple[str, str, dict]]:
    """Per family (and all) and method, the counts under `key` (gap_to_ceiling, damage_causes) as one
    table of `columns`; returns its rows (none: nothing printed)."""
    rows = [(fam, m, g) for fam, f in [*families.items(), ("all", everything)] for m, g in f.get(key, {}).items()]
    if rows:
        print(f"\n=== {title} ===")
        head = f"{'family':<21} {'method':<13} " + " ".join(f"{c[:width]:>{width}}" for c in columns)
        print(head)
        print("-" * len(head))
        for fam, m, g in rows:
            print(f"{fam:<21} {m:<13} " + " ".join(f"{g.get(c, 0):>{width}}" for c in columns))
    return rows


def print_score_bands(everything: dict) -> None:
    """All runs: grasps by the planner score of the grasped pose (band) and outcome, with each band's
    success share; methods without scores (the ceiling) are left out."""
    rows = [(m, t["grasp_outcomes_by_plan_score"]) for m, t in everything["methods"].items()
            if set(t.get("grasp_outcomes_by_plan_score", {})) - {"none"}]
    if not rows:
        return
    names = sorted({n for _, bands in rows for g in bands.values() for n in g},
                   key=lambda n: (n != "SUCCESS", n))
    print("\n=== grasps by the planner score of the grasped pose (mm) and outcome, all runs ===")
    label = {n: "succeeded" if n == "SUCCESS" else n.removeprefix("FAILED_").lower() for n in names}
    head = f"{'method':<13} {'score':<9} {'grasps':>6} {'share':>7} " + " ".join(f"{label[n]:>17}" for n in names)
    print(head)
    print("-" * len(head))
    for m, bands in rows:
        for band in (b for b in SCORE_BANDS if b in bands):
            g = bands[band]
            n = sum(g.values())
            print(f"{m:<13} {band:<9} {n:>6} {_pct(g.get('SUCCESS', 0) / n if n else None):>7} "
                  + " ".join(f"{g.get(k, 0):>17}" for k in names))
    print("score: the tightest margin's excess over its safety allowance (grasp_planner); below -5 = predicted to "
          "fail (cycle.predicted_failure_margin_mm 5, not grasped by default), -5_to_0 = no pose keeps every margin; "
          "share = succeeded / grasps")


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    jobs = [(fam, seed) for fam in a.family_list for seed in a.seed_list]
    print(f"bench_line_suite: {len(jobs)} run(s) of {a.batches} batch(es), families {', '.join(a.family_list)}, "
          f"seeds {', '.join(map(str, a.seed_list))}, methods {a.methods}, {a.jobs} at a time"
          + (f", --set {a.set}" if a.set else "") + (f", --cycle {a.cycle}" if a.cycle else ""), flush=True)
    runs: list[dict] = []
    with ThreadPoolExecutor(max_workers=a.jobs) as pool:
        futures = {job: pool.submit(run_one, run_command(a, *job)) for job in jobs}
        for k, (job, fut) in enumerate(futures.items(), start=1):
            try:
                runs.append(fut.result())
            except RuntimeError as exc:
                for other in futures.values():
                    other.cancel()
                print(f"bench_line_suite: {exc}", file=sys.stderr)
                return 1
            if not a.json:
                print(f"  {k}/{len(jobs)}: {job[0]} seed {job[1]} done", file=sys.stderr, flush=True)
    families = {fam: totals([r for r in runs if r["family"] == fam]) for fam in a.family_list}
    everything = totals(runs)
    low = below(runs)
    print_tables(runs, families, everything, low)
    if a.json:
        print(json.dumps({"families": families, "all": everything, "below_80": low,
                          "runs": [{"family": r["family"], "seed": r["seed"], "methods": r["methods"],
                                    "gap_to_ceiling": r.get("gap_to_ceiling", {}),
                                    **({"damage_causes": r["damage_causes"]} if "damage_causes" in r else {})}
                                   for r in runs],
                          "batches": a.batches, "seeds": a.seed_list, "set": a.set, "cycle": a.cycle,
                          "belt": a.belt or "world.yaml", "true_regions": a.true_regions}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

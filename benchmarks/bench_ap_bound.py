"""Upper bounds of the AP (Eq 34-35) that an evaluator seeing ONE frame can reach against the reference order.

Usage:
    python benchmarks/bench_ap_bound.py [--seed 1,2] [--batches 12] [--families a,b,...]
        [--exhaustive-max K] [--noise-samples K] [--render-width W] [--evaluator-config F]
        [--calibrated-config F|none] [--also NAME=FILE ...] [--search-steps N] [--save FILE] [--load FILE] [--json] [-q]

Why: issue 11 asks for a calibrated FCE with mean AP >= 45 % against the reference order of
robot/priority_oracle.py. That reference is a greedy (exhaustive up to 7 clusters) over the pile as it
is AFTER each pick: which cluster is clean now that the one on it is gone, how safe a grasp is under
pose noise once the neighbours are gone, how far the robot travels from where the previous pick left
it. The FCE ranks the clusters of one frame by a positive weighted sum of its 16 relative factors
(docs/fce.md decisions 7-8). This benchmark measures, on the same batches bench_prioritization uses
(same world, true factors, reference and oracle options), how much exact-position agreement is
reachable at all from one frame:

(a) fitted IN-SAMPLE on the very frames it is scored on (optimistic: a fit on its own test frames
    over-fits in its favour):
    a1 fce_linear   the best linear score on the 16 relative factors with weights >= 0, i.e. every
                    leaf-weight distribution the FCE's tree can express under M(., +): Plackett-Luce fit
                    (fce_calibrate's fitter, one flat subtree, ratio up to 1e6, no prior), then a direct
                    search on AP itself (random coordinate steps, accepted when AP does not drop);
    a2 signed_linear the same without the sign constraint (any weights, any sign);
    a3 oracle_features_linear signed linear score on the 16 factors PLUS the frame's true per-cluster
                    outcome features (clean / damaging one-hot, clusters it damages, success
                    probability under grasp noise, travel from the start pose).
(b) no fitting, perfect knowledge of the first frame (true geometry, the reference's own outcome model,
    noise draws and tie-break keys), the pile NOT re-simulated after each pick:
    b1 first_frame_sort   sort by the reference's own key evaluated on the pile as it lies: tier (clean <
                    damaging < failing), clusters damaged, -success probability, travel from the start,
                    id. This is the strongest PER-CLUSTER score (what the FCE is) that needs no fitting;
    b1t first_frame_sort_tray b1 with the travel measured from the drop point C of a pick at the start
                    pose (where every pick leaves the robot), still one key per cluster;
    b2 first_frame_planned the same key chosen greedily, with the travel measured from where the robot
                    will be after each planned pick (at C after a predicted success, at B after a
                    failure): a sequential planner with frame-0 knowledge, stronger than any sort;
    b3 first_frame_lookahead b2 with the exhaustive look-ahead value of each cluster as the first key
                    (best (successes, -damage) of every order that starts with it, computed on the true
                    world: what the reference uses for its first pick), then b2's key.
(c) diagnostic, MORE than one frame (re-simulated after each pick):
    c1 resimulated_start  the reference's own greedy on the true pile after each pick, but with the
                    travel from the start pose instead of the robot's position: what is lost to
                    "where the robot stands" alone.
Also scored on the same frames: improved (hand-set), improved_calibrated, existing (hand-set ranges),
random, and the improved FCE of any --also NAME=FILE. Printed per family and method: AP % (Eq 35
pooled over the family's clusters), the agreement at positions 1, 2, 3 and >= 4, and the mean AP over
the families (what the issue's target is on); a 95 % bootstrap interval (batches resampled) of the
pooled AP; safe1 = first-pick safety (the first cluster is clean on the pile as it lies, among the
frames that have a clean pick). --json: one JSON object as the last
stdout line. --save FILE writes every batch's frame (values, reference, first-frame outcome keys,
c1 order) as JSON; --load FILE reruns the analysis from such a file in seconds (no simulation).

The b bounds are computed with the oracle's own search class (priority_oracle._Search: identical
outcome model, memoised worlds, noise draws); the reference itself and c1 come from oracle_order (c1
with travel_reference start), and the benchmark checks that its outcome keys of the reference's first
pick equal oracle_order's.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import bench_prioritization as bp  # noqa: E402  (sets the package paths)
from progress import Progress  # noqa: E402

from grasp_fce_evaluator.calibration import (  # noqa: E402
    CalibrationOptions,
    FitData,
    WeightTree,
    fit_local_weights,
)
from grasp_fce_evaluator.cli import strict_json  # noqa: E402
from grasp_fce_evaluator.evaluator import FceEvaluator  # noqa: E402
from grasp_fce_evaluator.order_metrics import paired_bootstrap  # noqa: E402
from grasp_fce_robot_sim.robot.priority_oracle import (  # noqa: E402
    TIER_FAILING,
    OracleConfig,
    _after_pick,
    _Search,
    oracle_order,
    true_grasp_poses,
)
from grasp_fce_robot_sim.world.scene_generator import generate_batch  # noqa: E402

IN_SAMPLE = ("fce_linear", "signed_linear", "oracle_features_linear")
FIRST_FRAME = ("first_frame_sort", "first_frame_sort_tray", "first_frame_planned", "first_frame_lookahead")
RESIMULATED = ("resimulated_start",)
FCE_METHODS = ("improved", "improved_calibrated", "existing", "random")
ORACLE_FEATURES = ("clean", "damaging", "n_damaged", "success_probability", "travel_start")


@dataclass
class Frame:
    """One batch's first frame with everything the bounds need (JSON-serialisable for --save)."""

    family: str
    seed: int
    batch: int
    ids: list[int]
    values: list[list[float]]                 # true factors, rows in `ids` order
    reference: list[int]                      # the reference order (cluster ids)
    method: str                               # exhaustive | greedy
    tier: list[int]                           # per row, on the pile as it lies
    n_damaged: list[int]
    probability: list[float]
    travel_start: list[float]
    lookahead: list[list[int]] | None         # per row (successes, -damage) of the best order starting there
    orders: dict[str, list[int]] = field(default_factory=dict)   # first-frame and resimulated orders
    grasp_points: list[list[float]] | None = None   # per row, the true grasp point (m, world)


def _static_frame(world: object, ids: list[int], grasps: dict, ctx: bp.BenchContext) -> dict:
    r = ctx.robot
    search = _Search(world, grasps, r.gripper, r.outcome, ctx.oracle)
    empty: frozenset[int] = frozenset()
    start = np.asarray(ctx.oracle.start, dtype=float)
    all_ids = frozenset(ids)
    exhaustive = len(ids) <= ctx.oracle.exhaustive_max
    info = {
        "tier": [search.tier(empty, c) for c in ids],
        "n_damaged": [len(search.step(empty, c).damaged) for c in ids],
        "probability": [search.probability(empty, c) for c in ids],
        "travel_start": [float(np.linalg.norm(grasps[c].point - start)) for c in ids],
        "lookahead": [list(search.move_value(empty, empty, all_ids, c)) for c in ids] if exhaustive else None,
    }
    return info


def _key(info: dict, k: int, travel: float, cid: int, lookahead: bool) -> tuple:
    base = (info["tier"][k], info["n_damaged"][k], -info["probability"][k], round(travel, 9), cid)
    if lookahead and info["lookahead"] is not None:
        s, d = info["lookahead"][k]
        return (-s, -d, *base)
    return base


def first_frame_orders(info: dict, ids: list[int], grasps: dict, ctx: bp.BenchContext) -> dict[str, list[int]]:
    """b1-b3: orders from the first frame's per-cluster outcomes only (the pile is not re-simulated)."""
    rows = {c: k for k, c in enumerate(ids)}
    out = {"first_frame_sort": sorted(ids, key=lambda c: _key(info, rows[c], info["travel_start"][rows[c]], c,
                                                              False))}
    start = np.asarray(ctx.oracle.start, dtype=float)
    # b1 with the travel from the drop point C of a pick at the start pose: still one key per cluster,
    # but measured from where every pick leaves the robot (C = B + s_bc * place_direction)
    tray = _after_pick(start - np.array([0.0, 0.0, ctx.robot.path.s_ab]), True, ctx.robot.path)
    out["first_frame_sort_tray"] = sorted(ids, key=lambda c: _key(
        info, rows[c], float(np.linalg.norm(grasps[c].point - tray)), c, False))
    for name, look in (("first_frame_planned", False), ("first_frame_lookahead", True)):
        left, position, order = set(ids), start.copy(), []
        while left:
            def key(c: int, position: np.ndarray = position, look: bool = look) -> tuple:
                travel = float(np.linalg.norm(grasps[c].point - position))
                return _key(info, rows[c], travel, c, look)
            chosen = min(left, key=key)
            order.append(chosen)
            left.discard(chosen)
            position = _after_pick(grasps[chosen].point, info["tier"][rows[chosen]] != TIER_FAILING,
                                   ctx.robot.path)
        out[name] = order
    return out


def run_frame(family: str, batch: int, ctx: bp.BenchContext) -> Frame:
    world = generate_batch(family, ctx.seed, batch)
    grasps = true_grasp_poses(world, ctx.gripper)
    r = ctx.robot
    oracle = oracle_order(world, r.gripper, r.outcome, grasps, ctx.oracle, r.path)
    ids, values, _ = bp.factor_table(world, ctx)
    info = _static_frame(world, ids, grasps, ctx)
    first = int(oracle.order[0])
    row = ids.index(first)
    # the bounds' outcome keys must be the reference's own, else the bounds are off
    if (info["tier"][row], info["probability"][row]) != (oracle.tiers[first], oracle.success_probability[first]):
        raise RuntimeError(f"{family} seed {ctx.seed} batch {batch}: the outcome keys of cluster {first} "
                           f"(tier {info['tier'][row]}, p {info['probability'][row]}) differ from oracle_order's "
                           f"(tier {oracle.tiers[first]}, p {oracle.success_probability[first]})")
    orders = first_frame_orders(info, ids, grasps, ctx)
    # c1: the reference's own greedy, the travel measured from the start pose
    orders["resimulated_start"] = [int(c) for c in oracle_order(
        world, r.gripper, r.outcome, grasps, replace(ctx.oracle, travel_reference="start"), r.path).order]
    return Frame(family, ctx.seed, batch, [int(c) for c in ids], values.tolist(), [int(c) for c in oracle.order],
                 oracle.method, orders=orders, grasp_points=[[float(v) for v in grasps[c].point] for c in ids],
                 **info)


# ---------------------------------------------------------------- in-sample fits (the a bounds)

@dataclass
class Padded:
    """Frames as padded arrays: features (F, B, D), mask (F, B), reference row per position (F, B)."""

    x: np.ndarray
    mask: np.ndarray
    ref_rows: np.ndarray

    def correct(self, w: np.ndarray) -> np.ndarray:
        """CO per frame (Eq 34) of the order 'sort by x @ w descending, ties by row (id)'."""
        s = np.where(self.mask, self.x @ w, -np.inf)
        order = np.argsort(-s, axis=1, kind="stable")
        return ((order == self.ref_rows) & self.mask).sum(axis=1)


def pad(features: Sequence[np.ndarray], frames: Sequence[Frame]) -> Padded:
    width = max(len(f.ids) for f in frames)
    dim = features[0].shape[1]
    x = np.zeros((len(frames), width, dim))
    mask = np.zeros((len(frames), width), dtype=bool)
    ref = np.full((len(frames), width), -1)
    for k, (u, f) in enumerate(zip(features, frames, strict=True)):
        b = len(f.ids)
        x[k, :b] = u
        mask[k, :b] = True
        rows = {c: i for i, c in enumerate(f.ids)}
        ref[k, :b] = [rows[c] for c in f.reference]
    return Padded(x, mask, ref)


def plackett_luce(data: Padded, nonnegative: bool, ridge: float = 1e-4) -> np.ndarray:
    """Maximum-likelihood weights of the Plackett-Luce model of the reference orders (scale included)."""
    from scipy.optimize import minimize

    f, b, d = data.x.shape
    xr = np.take_along_axis(data.x, np.where(data.ref_rows >= 0, data.ref_rows, 0)[:, :, None], axis=1)
    suffix = np.triu(np.ones((b, b), dtype=bool))[None] & data.mask[:, None, :] & data.mask[:, :, None]

    def loss(w: np.ndarray) -> tuple[float, np.ndarray]:
        z = np.where(data.mask, xr @ w, -np.inf)
        with np.errstate(invalid="ignore"):
            lse = np.logaddexp.accumulate(z[:, ::-1], axis=1)[:, ::-1]
        val = np.where(data.mask, lse - np.where(data.mask, z, 0.0), 0.0).sum() / f + ridge * float(w @ w)
        diff = np.where(suffix, z[:, None, :] - np.where(data.mask, lse, 0.0)[:, :, None], -np.inf)
        dz = np.where(data.mask, -1.0 + np.exp(diff).sum(axis=1), 0.0) / f
        return float(val), np.einsum("fb,fbd->d", dz, xr) + 2.0 * ridge * w

    bounds = [(0.0, None)] * d if nonnegative else None
    res = minimize(loss, np.full(d, 0.1), jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": 2000})
    return np.asarray(res.x)


def fce_fit(data: Padded, leaves: Sequence[str]) -> np.ndarray:
    """fce_calibrate's own fitter (objective reference) on one flat subtree over all leaves: the best
    positive leaf-weight distribution by the Plackett-Luce likelihood, ratios up to 1e6, no prior."""
    tree = WeightTree("root", {"root": tuple(leaves)}, tuple(leaves))
    feats, refs = [], []
    for k in range(data.x.shape[0]):
        b = int(data.mask[k].sum())
        feats.append(data.x[k, :b])
        refs.append(data.ref_rows[k, :b])
    fit_in = FitData(feats, refs, [np.zeros(0, dtype=int)] * len(feats), [np.zeros(0)] * len(feats))
    options = CalibrationOptions(objective="reference", scale="continuous", max_ratio=1e6, regularisation=0.0,
                                 max_iterations=2000)
    prior = {"root": np.ones(len(leaves)) / len(leaves)}
    return fit_local_weights(tree, fit_in, "reference", prior, options).leaf_weights


def ap_search(data: Padded, starts: Sequence[np.ndarray], nonnegative: bool, steps: int, seed: int) -> np.ndarray:
    """Direct search on the in-sample AP: random single-coordinate and full-vector steps from each start,
    accepted when the number of correct positions does not drop (plateaus are crossed)."""
    rng = np.random.default_rng(seed)
    best_w, best = None, -1
    for w0 in starts:
        w = np.asarray(w0, dtype=float).copy()
        scale = max(float(np.abs(w).max()), 1e-6)
        cur = int(data.correct(w).sum())
        for step in range(steps):
            cand = w.copy()
            size = scale * (0.5 if step < steps // 2 else 0.1)
            if rng.random() < 0.7:
                j = int(rng.integers(w.size))
                cand[j] += rng.normal() * size
            else:
                cand += rng.normal(size=w.size) * size * 0.2
            if nonnegative:
                cand = np.maximum(cand, 0.0)
            got = int(data.correct(cand).sum())
            if got >= cur:
                w, cur = cand, got
        if cur > best:
            best_w, best = w, cur
    return best_w


def oracle_feature_matrix(f: Frame) -> np.ndarray:
    tier = np.asarray(f.tier)
    return np.stack([tier == 0, tier == 1, np.asarray(f.n_damaged), np.asarray(f.probability),
                     -np.asarray(f.travel_start)], axis=1).astype(float)


def in_sample_orders(frames: Sequence[Frame], improved: FceEvaluator, steps: int,
                     seed: int) -> tuple[dict[str, list[list[int]]], dict[str, dict[str, float]]]:
    """The a bounds: per bound the orders of every frame and the fitted weights."""
    u = [improved.leaf_desirability(np.asarray(f.values)) for f in frames]
    leaves = list(improved.leaves)
    relative = pad(u, frames)
    rich = pad([np.concatenate([x, oracle_feature_matrix(f)], axis=1) for x, f in zip(u, frames, strict=True)],
               frames)
    w_fce_pl = fce_fit(relative, leaves)
    w_fce = ap_search(relative, [w_fce_pl, improved.leaf_weights], True, steps, seed)
    w_signed_pl = plackett_luce(relative, nonnegative=False)
    w_signed = ap_search(relative, [w_signed_pl, w_fce], False, steps, seed + 1)
    w_rich_pl = plackett_luce(rich, nonnegative=False)
    w_rich = ap_search(rich, [w_rich_pl, np.concatenate([w_signed, np.zeros(len(ORACLE_FEATURES))])], False,
                       steps, seed + 2)
    names = leaves + list(ORACLE_FEATURES)
    fits = {"fce_linear": (relative, w_fce, leaves), "signed_linear": (relative, w_signed, leaves),
            "oracle_features_linear": (rich, w_rich, names)}
    orders, weights = {}, {}
    for name, (data, w, labels) in fits.items():
        s = np.where(data.mask, data.x @ w, -np.inf)
        rows = np.argsort(-s, axis=1, kind="stable")
        orders[name] = [[f.ids[int(i)] for i in rows[k, :len(f.ids)]] for k, f in enumerate(frames)]
        weights[name] = {lab: float(v) for lab, v in zip(labels, w, strict=True)}
    pl_ap = {"fce_linear": w_fce_pl, "signed_linear": w_signed_pl}
    for name, w in pl_ap.items():   # the likelihood optimum before the direct AP search, for the record
        weights[name]["_plackett_luce_only_ap"] = float(relative.correct(w).sum() / relative.mask.sum())
    weights["oracle_features_linear"]["_plackett_luce_only_ap"] = float(rich.correct(w_rich_pl).sum()
                                                                        / rich.mask.sum())
    return orders, weights


# ---------------------------------------------------------------- scoring

def position_agreement(orders: Sequence[Sequence[int]], frames: Sequence[Frame]) -> list[float]:
    """Agreement at positions 1, 2, 3 and >= 4 (share of frames/clusters with the reference's cluster there)."""
    hits, counts = [0, 0, 0, 0], [0, 0, 0, 0]
    for o, f in zip(orders, frames, strict=True):
        for k, (a, b) in enumerate(zip(o, f.reference, strict=True)):
            slot = min(k, 3)
            hits[slot] += a == b
            counts[slot] += 1
    return [h / c if c else float("nan") for h, c in zip(hits, counts, strict=True)]


def first_pick_safety(orders: Sequence[Sequence[int]], frames: Sequence[Frame]) -> float:
    """Share of frames whose first cluster is a clean pick (tier 0 on the pile as it lies), among the frames
    that have one: bench_prioritization's safe1."""
    flags = []
    for o, f in zip(orders, frames, strict=True):
        tier = dict(zip(f.ids, f.tier, strict=True))
        if 0 in f.tier:
            flags.append(tier[o[0]] == 0)
    return sum(flags) / len(flags) if flags else float("nan")


def score(orders: Sequence[Sequence[int]], frames: Sequence[Frame], seed: int) -> dict:
    co = [sum(a == b for a, b in zip(o, f.reference, strict=True)) for o, f in zip(orders, frames, strict=True)]
    n = [len(f.ids) for f in frames]
    ap, lo, hi = paired_bootstrap(co, [0.0] * len(co), n, seed=seed)
    return {"ap": ap, "ap_interval": [lo, hi], "positions": position_agreement(orders, frames),
            "correct": int(sum(co)), "clusters": int(sum(n)), "first_pick_safety": first_pick_safety(orders, frames)}


def fce_orders(frames: Sequence[Frame], evaluators: dict[str, FceEvaluator]) -> dict[str, list[list[int]]]:
    out = {}
    for name, ev in evaluators.items():
        out[name] = [[f.ids[int(i)] for i in ev.evaluate(np.asarray(f.values)).order] for f in frames]
    out["random"] = []
    for f in frames:   # the same seeded random order as bench_prioritization
        rng = np.random.default_rng([f.seed & 0xFFFFFFFF, f.batch, 0x72616E64])
        out["random"].append([int(c) for c in rng.permutation(f.ids)])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, default=12, help="batches per family and seed (batch ids 0..N-1)")
    p.add_argument("--seed", type=bp._seed_list, default=[1, 2], help="scene seeds, a comma list")
    p.add_argument("--families", default=",".join(bp.FAMILIES))
    p.add_argument("--exhaustive-max", type=int, default=OracleConfig.exhaustive_max)
    p.add_argument("--noise-samples", type=int, default=OracleConfig.noise_samples)
    p.add_argument("--render-width", type=int, default=320, help="label render width for e24 (4:3)")
    p.add_argument("--evaluator-config", type=Path, default=ROOT / "config" / "evaluator.yaml")
    p.add_argument("--calibrated-config", default=str(bp.DEFAULT_CALIBRATED),
                   help="parameter file of improved_calibrated ('none' to skip)")
    p.add_argument("--robot-config", type=Path, default=ROOT / "config" / "robot.yaml")
    p.add_argument("--gripper-config", type=Path, default=ROOT / "config" / "gripper.yaml")
    p.add_argument("--camera-config", type=Path, default=ROOT / "config" / "camera.yaml")
    p.add_argument("--also", action="append", default=[], metavar="NAME=FILE",
                   help="also score the improved FCE of another parameter file under NAME (repeatable)")
    p.add_argument("--search-steps", type=int, default=4000,
                   help="direct AP search steps per start for the in-sample bounds")
    p.add_argument("--save", type=Path, default=None, metavar="FILE", help="write the frames as JSON")
    p.add_argument("--load", type=Path, default=None, metavar="FILE",
                   help="read the frames of an earlier --save instead of simulating (seconds)")
    p.add_argument("--json", action="store_true", help="last stdout line: one JSON object with every figure")
    p.add_argument("-q", "--quiet", action="store_true", help="no k/N progress lines on stderr")
    a = p.parse_args(argv)
    families = [f for f in a.families.split(",") if f]
    if a.batches < 1 or not a.seed or not families:
        p.error("--batches must be >= 1, --seed and --families must name at least one")
    print("bench_ap_bound options: " + " ".join(f"--{k.replace('_', '-')}={v}" for k, v in vars(a).items()))
    calibrated = None if a.calibrated_config.lower() in ("", "none") else Path(a.calibrated_config)
    if calibrated is not None and not calibrated.is_file():
        p.error(f"--calibrated-config {calibrated}: no such file")
    robot_files = [f for f in (a.robot_config, a.gripper_config) if f and f.exists()]
    t0 = time.perf_counter()
    if a.load is not None:
        frames = [Frame(**d) for d in json.loads(a.load.read_text())["frames"]]
        frames = [f for f in frames if f.family in families]
        print(f"loaded {len(frames)} frames from {a.load}")
    else:
        frames = []
        progress = Progress(len(a.seed) * len(families) * a.batches, a.quiet)
        for seed in a.seed:
            ctx = bp.make_context(seed, ["expected_grade"], a.evaluator_config, robot_files,
                                  a.camera_config if a.camera_config.exists() else None, None, a.render_width,
                                  None, None, None)
            ctx.oracle = OracleConfig(exhaustive_max=a.exhaustive_max, noise_samples=a.noise_samples, seed=seed,
                                      start=ctx.oracle.start, match_tolerance=ctx.oracle.match_tolerance,
                                      match_mode=ctx.oracle.match_mode)
            for fam in families:
                for b in range(a.batches):
                    frames.append(run_frame(fam, b, ctx))
                    progress.step(f"{fam} seed {seed} batch {b}")
    sim_wall = time.perf_counter() - t0
    if a.save is not None:
        a.save.write_text(json.dumps({"format": "bench_ap_bound_frames", "frames": [asdict(f) for f in frames]}))
        print(f"wrote {len(frames)} frames to {a.save}")
    ctx = bp.make_context(a.seed[0], ["expected_grade"], a.evaluator_config, robot_files, None, None, 64, None,
                          None, calibrated)
    evaluators = {m: ev for m, ev in ctx.evaluators.items() if m in ("improved", "improved_calibrated", "existing")}
    extra = []
    for item in a.also:
        name, sep, path = item.partition("=")
        if not sep or not Path(path).is_file() or name in evaluators:
            p.error(f"--also {item!r}: expected NAME=FILE with an existing file and a new name")
        ev = bp._evaluator(Path(path), None)
        evaluators[name] = ev.with_settings(ev.settings.replace(method="improved_fce", grades=0))
        extra.append(name)
    t1 = time.perf_counter()
    orders = fce_orders(frames, evaluators)
    for name in FIRST_FRAME + RESIMULATED:
        if all(name in f.orders for f in frames):   # files saved before a bound existed lack it
            orders[name] = [f.orders[name] for f in frames]
    fitted, weights = in_sample_orders(frames, evaluators["improved"], a.search_steps, a.seed[0])
    orders.update(fitted)
    fit_wall = time.perf_counter() - t1
    methods = [m for m in (*FCE_METHODS, *extra, *IN_SAMPLE, *FIRST_FRAME, *RESIMULATED) if m in orders]
    idx = {fam: [k for k, f in enumerate(frames) if f.family == fam] for fam in families}
    results: dict[str, dict] = {}
    for m in methods:
        per_family = {}
        for fam, ks in idx.items():
            per_family[fam] = score([orders[m][k] for k in ks], [frames[k] for k in ks], a.seed[0])
        total = score(orders[m], frames, a.seed[0])
        results[m] = {"mean_ap": statistics.fmean(per_family[f]["ap"] for f in families), **total,
                      "per_family": per_family}
    kind = {**{m: "FCE / floor" for m in (*FCE_METHODS, *extra)}, **{m: "(a) in-sample fit" for m in IN_SAMPLE},
            **{m: "(b) first frame" for m in FIRST_FRAME}, **{m: "(c) re-simulated" for m in RESIMULATED}}
    head = f"{'method':24s} {'kind':18s} {'mean AP':>7s} " + " ".join(f"{f[:12]:>12s}" for f in families) + \
           f" {'pooled [95 %]':>22s} {'pos1':>5s} {'pos2':>5s} {'pos3':>5s} {'pos4+':>5s} {'safe1':>5s}"
    print()
    print(head)
    print("-" * len(head))
    for m in methods:
        r = results[m]
        lo, hi = r["ap_interval"]
        print(f"{m:24s} {kind[m]:18s} {100 * r['mean_ap']:7.2f} "
              + " ".join(f"{100 * r['per_family'][f]['ap']:12.2f}" for f in families)
              + f" {100 * r['ap']:6.2f} [{100 * lo:5.2f}, {100 * hi:5.2f}] "
              + " ".join(f"{100 * v:5.1f}" for v in r["positions"]) + f" {100 * r['first_pick_safety']:5.1f}")
    n_ex = sum(f.method == "exhaustive" for f in frames)
    sizes = [len(f.ids) for f in frames]
    print(f"\n{len(frames)} frames, {sum(sizes)} clusters ({min(sizes)}-{max(sizes)} per frame), reference "
          f"exhaustive in {n_ex}; positions: share of frames with the reference's cluster at position 1, 2, 3, "
          "and of clusters at 4 and later")
    best_one_frame = max(results[m]["mean_ap"] for m in IN_SAMPLE + FIRST_FRAME if m in results)
    print(f"best one-frame bound (a or b): mean AP {100 * best_one_frame:.2f} % (issue 11 target: 45 %)")
    print("fitted in-sample weights (a bounds), largest |w| first:")
    for name, w in weights.items():
        top = sorted(((k, v) for k, v in w.items() if not k.startswith("_")), key=lambda kv: -abs(kv[1]))[:6]
        print(f"  {name:24s} AP of the likelihood fit alone {100 * w['_plackett_luce_only_ap']:.2f} %; "
              + ", ".join(f"{k} {v:+.3g}" for k, v in top))
    print(f"\nwall time: simulation {sim_wall:.1f} s, fits and scoring {fit_wall:.1f} s")
    if a.json:
        out = {"methods": results, "kind": kind, "weights": weights, "best_one_frame_mean_ap": best_one_frame,
               "frames": len(frames), "clusters": int(sum(sizes)), "exhaustive": n_ex,
               "options": {"seeds": a.seed, "batches": a.batches, "families": families,
                           "evaluator_config": str(a.evaluator_config),
                           "calibrated_config": str(calibrated) if calibrated else None,
                           "loaded_from": str(a.load) if a.load else None}}
        print(json.dumps(strict_json(out), allow_nan=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Perception accuracy and speed on rendered scenes of every family, against the world's ground truth.

Usage:
    python benchmarks/bench_perception.py [--scenes N] [--families a,b] [--seed S] [--belt COLOUR]
                                          [--threads N] [--repeat R] [--factors] [--pick-test] [--explain]
                                          [--set FIELD=VALUE] [--ab FIELD=VALUE] [--perception-src DIR]
                                          [--true-regions] [--json] [-v]

Renders `--scenes` batches per family with the world's renderer (cached in
--cache), runs the perception pipeline on one core by default (OpenCV
threads = --threads, 1), and compares every published cluster with the world:

- own_stalk_recall: share of the clusters with a visible stalk (visible area
  >= 2000 px, stalk >= 150 px in the left image) that are published with their
  own stalk (A within 15 mm of the true A);
- false_detection_rate: share of the published clusters that are not a true
  cluster carrying its own stalk (no true cluster under the region, a second
  detection of the same cluster, or a stalk A farther than 15 mm from the
  matched cluster's A: a wrong stalk, which would send the gripper astray);
- stalk A / B errors (world, mm) of every found cluster (a published region
  matched to the true cluster it overlaps most; a wrong stalk counts with its error);
  where several regions overlap one cluster most, the one carrying its own stalk
  is the match (the nearest A), else the first published, and the others are its
  second detections: the figures do not depend on the order of publication;
- grasp_on_stalk_rate: share of the found clusters whose published grasp point
  lies within --on-stalk-mm (3-D) of their own stalk's centre line;
- seen but not graspable: regions reported with a hidden stalk or one too short to grasp, and how many
  true clusters with a hidden stalk were published anyway (a wrong stalk);
- per-stage times (median over the frames) and the frame time; with --repeat R each frame runs R
  times and its time (and each stage's) is the fastest of them, the steadier figure on a machine
  whose speed varies (the counts are those of every run: the pipeline is deterministic);
- the machine's speed before and after the frames (machine_speed.py: a Python loop and an OpenCV
  blur), so that frame times of different days can be compared;
- with --true-regions, the pipeline runs on the renderer's true visible regions instead of its
  segmentation (its three region splits off): what a perfect segmentation would buy;
- with --ab FIELD=VALUE, a second configuration runs on every frame right after the first, as often,
  and only its times are kept: a speed comparison in which both see the same machine moments (two
  runs of the benchmark minutes apart differ by 10-40 % on a shared VM).

Ground truth is used here only, never by the pipeline. With --json the last
stdout line is one JSON object:
{"families": {name: {"own_stalk_recall", "false_detection_rate", "stalk_a_p90_mm",
"stalk_b_p90_mm", "grasp_on_stalk_rate", "time_median_ms", ...}}, "time_median_ms": ...,
"stage_median_ms": {...}, "belt": ..., "seed": ..., "scenes": ...,
"machine_speed": {"python_loop_s": [before, after], "opencv_blur_ms": [before, after]}, "true_regions": ...,
with --ab also "ab": {"set", "time_median_ms", "time_median_ms_base", "ratio_median", "stage_median_ms"}}.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# --perception-src DIR: benchmark another perception tree (e.g. an older commit's, for before/after)
PERCEPTION_SRC = (Path(sys.argv[sys.argv.index("--perception-src") + 1]).resolve()
                  if "--perception-src" in sys.argv[:-1] else ROOT / "src" / "grasp_fce_perception")
sys.path.insert(0, str(PERCEPTION_SRC))
sys.path.insert(0, str(ROOT / "src" / "grasp_fce_robot_sim"))

from machine_speed import reference as machine_reference  # noqa: E402
from progress import Progress  # noqa: E402

from grasp_fce_perception.factors import FACTOR_NAMES, GripperGeometry, ToolPose  # noqa: E402
from grasp_fce_perception.pipeline import PerceptionConfig, run_pipeline  # noqa: E402
from grasp_fce_perception.stereo_camera_model import StereoCameraModel  # noqa: E402

#: rejection reasons of a cluster seen but not graspable (pipeline.SEEN_NOT_GRASPABLE; written out here so that
#: --perception-src can run an older tree)
SEEN_NOT_GRASPABLE = ("no stalk visible", "stalk too short to grasp")
FAMILIES = ("position_constraints", "cluster_features", "stalk_features", "robot_pose")
MIN_VISIBLE_PX = 2000      # a true cluster counts when this much of it is visible (1280 x 960)
MIN_STALK_PX = 150         # ... and its stalk is "visible" with this many stalk pixels
OWN_STALK_MM = 15.0        # a detection carries its own stalk when A is this close to the true A


def _belt_colours() -> dict[str, tuple[float, float, float]]:
    from grasp_fce_robot_sim.world.shading import BELT_COLOURS

    return BELT_COLOURS


def render_scene(family: str, seed: int, batch: int, cam: StereoCameraModel, cache: Path | None,
                 belt: str) -> dict:
    """Rendered pair + ground truth for one batch (cached as .npz, the world is regenerated cheaply)."""
    from grasp_fce_robot_sim.world.renderer import StereoRenderer
    from grasp_fce_robot_sim.world.scene_generator import generate_batch

    world = generate_batch(family, seed, batch, config={"belt_colour": belt})
    key = None
    if cache is not None:
        src = b"".join((ROOT / "src/grasp_fce_robot_sim/grasp_fce_robot_sim/world" / f).read_bytes()
                       for f in ("renderer.py", "scene_generator.py", "shading.py"))
        key = cache / f"{family}_{seed}_{batch}_{belt}_{hashlib.sha1(src).hexdigest()[:10]}_v3.npz"
        if key.exists():
            d = np.load(key)
            areas = {int(i): (float(v), float(t)) for i, v, t in d["areas"]}
            return {"world": world, "left": d["left"], "right": d["right"], "label": d["label"], "part": d["part"],
                    "areas": areas}
    frame = StereoRenderer(cam).render(world)
    areas = {int(i): (float(frame.visible_area_px.get(i, 0)), float(frame.total_area_px.get(i, 0)))
             for i in world.clusters}
    out = {"world": world, "left": frame.left, "right": frame.right, "label": frame.label_left,
           "part": frame.part_left, "areas": areas}
    if key is not None:
        cache.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(key, left=frame.left, right=frame.right, label=frame.label_left, part=frame.part_left,
                            areas=np.array([(i, v, t) for i, (v, t) in areas.items()], float).reshape(-1, 3))
    return out


def true_factor_table(world: object, cam: StereoCameraModel, gripper: GripperGeometry, tool: ToolPose,
                      frame: dict) -> dict[int, np.ndarray]:
    """True factors of every cluster (grasp_fce_robot_sim.world.true_factors), same gripper and tool pose."""
    from grasp_fce_robot_sim.world.true_factors import cluster_true_factors

    out = {}
    for cid in world.clusters:
        vis, tot = frame["areas"].get(cid, (0.0, 0.0))
        out[cid] = cluster_true_factors(world, cid, gripper, cam, vis, tot or None, tool)
    return out


def distance_to_polyline(p: np.ndarray, poly: np.ndarray) -> float:
    """Shortest 3-D distance (m) from point p to a polyline (k, 3)."""
    poly = np.asarray(poly, float).reshape(-1, 3)
    if len(poly) == 1:
        return float(np.linalg.norm(p - poly[0]))
    a, b = poly[:-1], poly[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


def distance_to_stalk(p: np.ndarray, stalk: object) -> float:
    """Distance from p to the stalk's centre line, its node branches included."""
    d = distance_to_polyline(p, stalk.points)
    for br in getattr(stalk, "branches", []) or []:
        d = min(d, distance_to_polyline(p, br))
    return d


def _pick_test(world: object, observations: list, gripper: GripperGeometry, picks: dict[str, int],
               true_picks: dict[str, int]) -> None:
    """Judge every published grasp with the robot's outcome model on the pile as it lies (the cluster
    grasped is the one whose true stalk passes nearest the grasp point, as robot_sim does), and the
    true-geometry planner's grasp of the same cluster: what the first pick of each target would do."""
    from grasp_fce_robot_sim.robot.grasp_outcome import evaluate_grasp
    from grasp_fce_robot_sim.robot.priority_oracle import true_grasp_poses
    from grasp_fce_robot_sim.robot.robot_config import OutcomeConfig

    outcome = OutcomeConfig()
    truth = true_grasp_poses(world, gripper, "planner", outcome)
    for o in observations:
        point = np.asarray(o.grasp_point, float)
        out = evaluate_grasp(world, 0, point, float(o.grasp_yaw), gripper, outcome, match_mode="nearest_stalk")
        picks[out.result.name] = picks.get(out.result.name, 0) + 1
        cid = out.cluster_id                        # the cluster the fingers closed on (0: none)
        if cid and cid in truth:
            t = evaluate_grasp(world, cid, truth[cid].point, truth[cid].yaw, gripper, outcome)
            true_picks[t.result.name] = true_picks.get(t.result.name, 0) + 1


def match_detections(observations: list, label: np.ndarray, region_labels: np.ndarray,
                     true_a: dict[int, np.ndarray]) -> tuple[dict[int, object], int, int]:
    """Each true cluster's detection: (cluster id -> observation, duplicates, no-cluster count).

    A detection belongs to the true cluster it overlaps most. Of several that overlap one
    cluster most, the one carrying that cluster's own stalk (A within OWN_STALK_MM, the nearest)
    is its match; without one, the first published; the rest are second detections. So a cluster
    split in two pieces, one with its stalk, is found whichever piece is published first."""
    by_cid: dict[int, list[tuple[float, int, object]]] = {}
    nothing = 0
    for k, o in enumerate(observations):
        ids, cnt = np.unique(label[region_labels == o.region_label], return_counts=True)
        cnt, ids = cnt[ids > 0], ids[ids > 0]
        if not len(ids):
            nothing += 1
            continue
        cid = int(ids[np.argmax(cnt)])
        ea = float(np.linalg.norm(o.stalk_a - true_a[cid])) * 1000.0
        by_cid.setdefault(cid, []).append((ea if ea < OWN_STALK_MM else np.inf, k, o))
    matched = {cid: min(group, key=lambda t: (t[0], t[1]))[2] for cid, group in by_cid.items()}
    duplicates = sum(len(group) - 1 for group in by_cid.values())
    return matched, duplicates, nothing


MISS_CAUSES = ("own stalk published on a region mostly another cluster",
               "its region holds its stalk but was published with another",
               "its region has no stalk candidate there (stalk over berries, or cut)",
               "its stalk lies in a region rejected as stalk-less", "its stalk lies in no kept region")
FALSE_CAUSES = ("a cut stalk or a sliver (A far from every true A)", "another cluster's whole stalk",
                "a second detection of one cluster", "no cluster under the region")


#: --explain: a stalk "runs alongside" another cluster's where this many of its pixels lie within
#: TOUCH_PX of that cluster's stalk pixels (the two merge into one appendage in the foreground mask).
TOUCH_MIN_PX = 30
TOUCH_PX = 2


def _touching_stalk(label: np.ndarray, part: np.ndarray, cid: int) -> bool:
    """Cluster cid's visible stalk runs alongside another cluster's stalk (TOUCH_MIN_PX within TOUCH_PX)."""
    stalk = part == 3
    own = (stalk & (label == cid)).astype(np.uint8)
    near = cv2.dilate(own, np.ones((2 * TOUCH_PX + 1,) * 2, np.uint8)).astype(bool)
    return int((near & stalk & (label != cid) & (label > 0)).sum()) >= TOUCH_MIN_PX


def _explain(world: object, label: np.ndarray, part: np.ndarray, res: object, cam: StereoCameraModel,
             cfg: PerceptionConfig, left: np.ndarray, match: tuple[dict[int, object], int, int],
             misses: dict[str, int], falses: dict[str, int], touching: dict[str, int] | None = None) -> None:
    """Why each cluster with a visible stalk was not found with it, and what each false detection is
    (docs/perception.md, "Fourth round"); the stalk candidates are the pipeline's own (stalk_candidates).
    `match`: the frame's match_detections result.
    `touching`: counts "found" / "missed" of the clusters whose stalk runs alongside another cluster's
    (a pattern across the causes: docs/accuracy.md, "Twelfth round")."""
    from grasp_fce_perception.cluster_segmentation import regions_from_labels
    from grasp_fce_perception.pipeline import _pixel_configs, _Scale
    from grasp_fce_perception.stalk_detection import stalk_candidates

    scale = _Scale(cam)
    _, stalk_cfg, _ = _pixel_configs(cfg, scale)
    light = cv2.cvtColor(cv2.GaussianBlur(left, (0, 0), 1.0), cv2.COLOR_RGB2Lab)[:, :, 0]
    true_a = {cid: np.asarray(cl.stalk_a, float) for cid, cl in world.clusters.items()}
    found: set[int] = set()
    matched, n_dup, n_nothing = match
    for k, n in ((FALSE_CAUSES[3], n_nothing), (FALSE_CAUSES[2], n_dup)):
        if n:
            falses[k] = falses.get(k, 0) + n
    for cid, o in matched.items():
        if float(np.linalg.norm(o.stalk_a - true_a[cid])) * 1000.0 < OWN_STALK_MM:
            found.add(cid)
            continue
        near_any = min(float(np.linalg.norm(o.stalk_a - a)) for a in true_a.values()) * 1000.0 < OWN_STALK_MM
        k = FALSE_CAUSES[1] if near_any else FALSE_CAUSES[0]
        falses[k] = falses.get(k, 0) + 1
    rejected = {r.region.label for r in res.rejected}
    published = {o.region_label for o in res.observations}
    regions = {r.label: r for r in regions_from_labels(res.labels)}
    for cid in world.clusters:
        own = (label == cid) & (part == 3)
        if (label == cid).sum() < MIN_VISIBLE_PX or own.sum() <= MIN_STALK_PX:
            continue
        if touching is not None and _touching_stalk(label, part, cid):
            key = "found" if cid in found else "missed"
            touching[key] = touching.get(key, 0) + 1
        if cid in found:
            continue
        if any(float(np.linalg.norm(o.stalk_a - true_a[cid])) * 1000.0 < OWN_STALK_MM for o in res.observations):
            k = MISS_CAUSES[0]
        else:
            regs, cnt = np.unique(res.labels[own], return_counts=True)
            r = int(regs[np.argmax(cnt)])
            if r == 0 or r not in regions:
                k = MISS_CAUSES[4]
            elif r in rejected and r not in published:
                k = MISS_CAUSES[3]
            else:
                reg = regions[r]
                a_px = cam.project_left(true_a[cid][None])[0]
                crop = (slice(reg.y, reg.y + reg.h), slice(reg.x, reg.x + reg.w))
                tips = [c.pixels[int(np.argmax(np.linalg.norm(c.pixels - c.foot, axis=1)))] + [reg.x, reg.y]
                        for c in stalk_candidates(reg.mask, stalk_cfg, light[crop])]
                has = any(float(np.linalg.norm(tp - a_px)) < scale.px(OWN_STALK_MM) for tp in tips)
                k = MISS_CAUSES[1] if has else MISS_CAUSES[2]
        misses[k] = misses.get(k, 0) + 1


def _ok_rate(counts: dict[str, int]) -> float:
    n = sum(counts.values())
    return counts.get("SUCCESS", 0) / n if n else float("nan")


def _spearman(pairs: list[tuple[float, float]]) -> float:
    """Rank correlation of the seen e24 with the true visible share (NaN below 3 pairs or no spread)."""
    if len(pairs) < 3:
        return float("nan")
    from scipy.stats import spearmanr

    a, b = np.array(pairs, float).T
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b)[0])


def _keep_fastest(best: dict[str, float], wall: float, cpu: float, timings: dict[str, float]) -> None:
    """--repeat: a frame's time, CPU time and each stage's are the fastest of its runs."""
    best["_wall"] = min(best.get("_wall", wall), wall)
    best["_cpu"] = min(best.get("_cpu", cpu), cpu)
    for name, sec in timings.items():
        best[name] = min(best.get(name, sec), sec)


def _stats(v: list[float], q: float) -> float:
    return float(np.percentile(v, q)) if len(v) else float("nan")


def evaluate_family(fam: str, a: argparse.Namespace, cam: StereoCameraModel, cfg: PerceptionConfig,
                    gripper: GripperGeometry, tool: ToolPose, cache: Path | None,
                    progress: Progress | None = None, cfg_b: PerceptionConfig | None = None) -> dict:
    """Run the pipeline on the family's scenes and score it against the world.

    `cfg_b` (--ab): a second configuration run on every frame right after `cfg`, as often, for its
    times only (the scores are `cfg`'s): the two see the same machine moment frame by frame."""
    times: list[float] = []
    cpu: list[float] = []
    stages: dict[str, list[float]] = {}
    times_b: list[float] = []                       # --ab: the second configuration's
    stages_b: dict[str, list[float]] = {}
    n_true = n_stalk = n_det = n_false = n_wrong = n_dup = n_nothing = n_own = n_grasp_on = 0
    n_seen_hidden = n_hidden_published = 0
    a_err, b_err, area_err, node_ok = [], [], [], []
    e24_pairs: list[tuple[float, float]] = []      # (seen e24, true visible share %) of the found clusters
    misses: dict[str, int] = {}                     # --explain: why a cluster was not found with its stalk
    falses: dict[str, int] = {}                     # --explain: what each false detection is
    touching: dict[str, int] = {"found": 0, "missed": 0}   # --explain: stalks alongside another cluster's
    picks: dict[str, int] = {}                      # published grasps judged on the pile as it lies
    true_picks: dict[str, int] = {}                 # the true-geometry planner's grasps of the same clusters
    fac_err: dict[str, list[float]] = {n: [] for n in FACTOR_NAMES}
    for k in range(a.scenes):
        fr = render_scene(fam, a.seed, k + 1, cam, cache, a.belt)
        world, label, part = fr["world"], fr["label"], fr["part"]
        # --repeat: the frame's time is its fastest of the repeats (the same output each time), so
        # a busy or noisy machine stretches fewer of them; each stage likewise
        best: dict[str, float] = {}
        best_b: dict[str, float] = {}
        for rep in range(a.repeat):
            # --ab: the two take turns first (a frame's first run fills caches, e.g. the thin parts', that the
            # next runs of that frame use), so each one's fastest run is one after the other's
            order = ((cfg, best), (cfg_b, best_b)) if rep % 2 == 0 else ((cfg_b, best_b), (cfg, best))
            for c, b in order:
                if c is None:
                    continue
                t0, c0 = time.perf_counter(), time.process_time()
                out = run_pipeline(fr["left"], fr["right"], cam, gripper, tool, c,
                                   regions=fr["label"] if a.true_regions else None)
                _keep_fastest(b, time.perf_counter() - t0, time.process_time() - c0, out.timings)
                if c is cfg:
                    res = out
        times.append(best.pop("_wall"))
        cpu.append(best.pop("_cpu"))
        for name, sec in best.items():
            stages.setdefault(name, []).append(sec * 1000.0)
        if cfg_b is not None:
            times_b.append(best_b.pop("_wall"))
            best_b.pop("_cpu")
            for name, sec in best_b.items():
                stages_b.setdefault(name, []).append(sec * 1000.0)
        truth_tab = true_factor_table(world, cam, gripper, tool, fr) if a.factors else {}
        visible = {cid: int((label == cid).sum()) for cid in world.clusters}
        stalk_visible = {cid: int(((label == cid) & (part == 3)).sum()) for cid in world.clusters}
        n_det += len(res.observations)
        true_a = {cid: np.asarray(cl.stalk_a, float) for cid, cl in world.clusters.items()}
        match = match_detections(res.observations, label, res.labels, true_a)
        matched, dup, nothing = match
        n_false += dup + nothing
        n_dup += dup
        n_nothing += nothing
        for cid, o in matched.items():
            cl = world.clusters[cid]
            ea = float(np.linalg.norm(o.stalk_a - cl.stalk_a)) * 1000.0
            if ea >= OWN_STALK_MM:
                n_false += 1
                n_wrong += 1
            if stalk_visible[cid] <= MIN_STALK_PX:
                n_hidden_published += 1
            # errors over every found (matched) cluster: a wrong stalk shows as a large error
            a_err.append(ea)
            b_err.append(float(np.linalg.norm(o.stalk_b - cl.stalk_b)) * 1000.0)
            area_err.append(abs(o.visible_area_px - visible[cid]) / max(visible[cid], 1))
            node_ok.append(bool(o.has_node) == bool(cl.has_node))
            vis_px, tot_px = fr["areas"].get(cid, (0.0, 0.0))
            if tot_px > 0:
                e24_pairs.append((float(o.values[FACTOR_NAMES.index("e24")]), 100.0 * vis_px / tot_px))
            n_grasp_on += distance_to_stalk(np.asarray(o.grasp_point, float), cl.stalk) * 1000.0 <= a.on_stalk_mm
            tv = truth_tab.get(cid)
            if tv is not None:
                for i, n in enumerate(FACTOR_NAMES):
                    if i < len(tv) and np.isfinite(tv[i]):
                        fac_err[n].append(abs(o.values[i] - tv[i]))
        if a.pick_test:
            _pick_test(world, res.observations, gripper, picks, true_picks)
        if a.explain:
            _explain(world, label, part, res, cam, cfg, fr["left"], match, misses, falses, touching)
        n_seen_hidden += sum(1 for r in res.rejected if r.reason.startswith(SEEN_NOT_GRASPABLE))
        for cid, cl in world.clusters.items():
            if visible[cid] < MIN_VISIBLE_PX:
                continue
            n_true += 1
            has_stalk = stalk_visible[cid] > MIN_STALK_PX
            n_stalk += has_stalk
            o = matched.get(cid)
            if o is not None and has_stalk:
                n_own += float(np.linalg.norm(o.stalk_a - cl.stalk_a)) * 1000.0 < OWN_STALK_MM
        if progress is not None:
            progress.step(f"{fam} scene {k + 1}: {times[-1] * 1000:.0f} ms")
        if a.verbose:
            print(f"  {fam} #{k + 1}: {len(world.clusters)} clusters, published {len(res.observations)}, "
                  f"rejected {[r.reason for r in res.rejected]}, {times[-1] * 1000:.0f} ms", flush=True)
    n_found = len(a_err)
    return {
        "own_stalk_recall": n_own / n_stalk if n_stalk else float("nan"),
        "false_detection_rate": n_false / n_det if n_det else 0.0,
        "stalk_a_p90_mm": _stats(a_err, 90), "stalk_b_p90_mm": _stats(b_err, 90),
        "stalk_a_median_mm": _stats(a_err, 50), "stalk_b_median_mm": _stats(b_err, 50),
        "grasp_on_stalk_rate": n_grasp_on / n_found if n_found else float("nan"),
        "time_median_ms": float(np.median(times)) * 1000.0, "time_max_ms": float(np.max(times)) * 1000.0,
        "cpu_median_ms": float(np.median(cpu)) * 1000.0,
        "clusters": n_true, "with_visible_stalk": n_stalk, "found_own_stalk": n_own, "found": n_found,
        "detections": n_det, "false_detections": n_false, "wrong_stalk": n_wrong, "duplicates": n_dup,
        "no_cluster": n_nothing, "seen_not_graspable": n_seen_hidden, "hidden_stalk_published": n_hidden_published,
        "visible_area_error_median": _stats(area_err, 50),
        "node_flag_correct": float(np.mean(node_ok)) if node_ok else float("nan"),
        "e24_spearman": _spearman(e24_pairs),
        "miss_causes": misses, "false_causes": falses, "touching_stalks": touching,
        "pick_results": picks, "pick_ok_rate": _ok_rate(picks),
        "true_planner_pick_results": true_picks, "true_planner_pick_ok_rate": _ok_rate(true_picks),
        "stage_median_ms": {s: float(np.median(v)) for s, v in stages.items()},
        "_times": times, "_cpu": cpu, "_stages": stages, "_times_b": times_b, "_stages_b": stages_b,
        "factor_error_median_p90": {n: (_stats(v, 50), _stats(v, 90)) for n, v in fac_err.items() if v},
    }


def print_family(fam: str, r: dict) -> None:
    print(f"\n[{fam}] time/frame median {r['time_median_ms']:.0f} ms, max {r['time_max_ms']:.0f} ms "
          f"(process CPU time median {r['cpu_median_ms']:.0f} ms)")
    print(f"  clusters (visible >= {MIN_VISIBLE_PX} px): {r['clusters']}, with a visible stalk: "
          f"{r['with_visible_stalk']}, found with their own stalk: {r['found_own_stalk']} "
          f"(own_stalk_recall {r['own_stalk_recall']:.1%})")
    print(f"  detections {r['detections']}: false {r['false_detections']} ({r['false_detection_rate']:.1%}: "
          f"wrong stalk {r['wrong_stalk']}, duplicate {r['duplicates']}, no cluster {r['no_cluster']})")
    print(f"  seen but not graspable (stalk hidden or too short to grasp): {r['seen_not_graspable']} regions; "
          "true clusters with a "
          f"hidden stalk published anyway: {r['hidden_stalk_published']}")
    print(f"  stalk A error median {r['stalk_a_median_mm']:.1f} mm, p90 {r['stalk_a_p90_mm']:.1f} mm; "
          f"B median {r['stalk_b_median_mm']:.1f} mm, p90 {r['stalk_b_p90_mm']:.1f} mm")
    print(f"  grasp point on the own stalk: {r['grasp_on_stalk_rate']:.1%} of the found; "
          f"visible area error median {r['visible_area_error_median']:.1%}; node flag correct "
          f"{r['node_flag_correct']:.1%}; e24 vs true visible share: Spearman {r['e24_spearman']:.2f}")
    if r["pick_results"]:
        print(f"  published grasps judged on the pile as it lies: success {r['pick_ok_rate']:.1%} "
              f"({', '.join(f'{k} {v}' for k, v in sorted(r['pick_results'].items()))}); the true-geometry "
              f"planner on the same clusters: success {r['true_planner_pick_ok_rate']:.1%} "
              f"({', '.join(f'{k} {v}' for k, v in sorted(r['true_planner_pick_results'].items()))})")
    if r["miss_causes"] or r["false_causes"]:
        print("  not found with their own stalk: " + (", ".join(f"{v} {k}" for k, v in r["miss_causes"].items())
                                                      or "none"))
        print("  false detections: " + (", ".join(f"{v} {k}" for k, v in r["false_causes"].items()) or "none"))
        t = r["touching_stalks"]
        if t["found"] + t["missed"]:
            print(f"  stalks running alongside another cluster's: {t['found'] + t['missed']}, of them "
                  f"{t['missed']} not found with their own stalk")
    if r["factor_error_median_p90"]:
        print("  factor |error| median / p90: " + ", ".join(
            f"{n} {m:.2f}/{p:.2f}" for n, (m, p) in r["factor_error_median_p90"].items()))


def apply_override(cfg: object, item: str) -> None:
    """Set `a.b=value` on a nested dataclass config (value parsed as YAML: numbers, true/false, lists)."""
    import yaml

    if "=" not in item:
        raise ValueError(f"{item!r} is not FIELD=VALUE")
    path, raw = item.split("=", 1)
    *parents, name = path.split(".")
    obj = cfg
    for p in parents:
        if not hasattr(obj, p):
            raise ValueError(f"no config field {path!r}")
        obj = getattr(obj, p)
    if not hasattr(obj, name):
        raise ValueError(f"no config field {path!r}")
    value = yaml.safe_load(raw)
    setattr(obj, name, tuple(value) if isinstance(value, list) else value)


def _overridden(cfg: PerceptionConfig, items: list[str], flag: str) -> PerceptionConfig:
    """`cfg` with the FIELD=VALUE `items` applied and validated; a bad one exits 2 with one line naming `flag`."""
    try:
        for item in items:
            apply_override(cfg, item)
        cfg.validate()
    except ValueError as e:
        print(f"bench_perception: {flag}: {e}", file=sys.stderr)
        sys.exit(2)
    return cfg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=4, help="batches per family")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--belt", default="grey", help="belt colour of the rendered world (grasp_fce_robot_sim "
                    "world.shading.BELT_COLOURS)")
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (1 = the one-core figure)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run each frame this many times and take its fastest (and each stage's fastest): "
                         "a steadier time figure on a shared or noisy machine; the counts do not change")
    ap.add_argument("--on-stalk-mm", type=float, default=10.0,
                    help="a grasp point within this 3-D distance of the true stalk line is on the stalk")
    ap.add_argument("--factors", action="store_true", help="also compare the 16 factors with true_factors")
    ap.add_argument("--pick-test", action="store_true",
                    help="judge every published grasp with the robot's outcome model on the pile as it lies, "
                         "next to the true-geometry planner's grasp of the same cluster")
    ap.add_argument("--explain", action="store_true",
                    help="classify why each cluster was not found with its own stalk and what each false "
                         "detection is (miss_causes, false_causes in --json)")
    ap.add_argument("--true-regions", action="store_true",
                    help="the renderer's true visible regions instead of the segmentation, the height, stalk and "
                         "overlying splits off: what a perfect segmentation would buy (run_pipeline regions=)")
    ap.add_argument("--cache", default="/tmp/grasp_fce_bench_cache", help="rendered-scene cache ('' = none)")
    ap.add_argument("--ab", action="append", default=[], metavar="FIELD=VALUE",
                    help="also time a second configuration (the --set one with this override too) on every frame, "
                         "right after the first and as often (--repeat): a speed A/B in the same machine moments, "
                         "frame by frame (the scores stay the first configuration's; JSON key \"ab\")")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a PerceptionConfig field, e.g. depth_split.scale=0.25 (repeatable)")
    ap.add_argument("--perception-src", default=str(PERCEPTION_SRC),
                    help="directory holding the grasp_fce_perception package to run (default: this checkout's); "
                    "e.g. `git archive <commit> src/grasp_fce_perception | tar -x -C /tmp/before`")
    ap.add_argument("--json", action="store_true", help="one JSON object as the last stdout line")
    ap.add_argument("--plot", type=Path, default=None, metavar="DIR",
                    help="write perception_errors.png and perception_stages.png into DIR")
    ap.add_argument("-q", "--quiet", action="store_true", help="no k/N progress lines on stderr")
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args()
    families = [f for f in a.families.split(",") if f]
    bad = [f for f in families if f not in FAMILIES and f != "mixed"]
    if bad or a.scenes < 1 or a.threads < 0 or a.repeat < 1 or a.belt not in _belt_colours():
        what = (f"unknown family {bad[0]!r}" if bad else f"--scenes must be >= 1, got {a.scenes}" if a.scenes < 1
                else f"--threads must be >= 0, got {a.threads}" if a.threads < 0
                else f"--repeat must be >= 1, got {a.repeat}" if a.repeat < 1
                else f"unknown belt {a.belt!r} (one of {', '.join(_belt_colours())})")
        print(f"bench_perception: {what}", file=sys.stderr)
        sys.exit(2)
    cv2.setNumThreads(a.threads)
    cam = StereoCameraModel.load(ROOT / "config" / "camera.yaml")
    gripper = GripperGeometry()
    tool = ToolPose(0.0, 0.0, 0.30, 0.0)
    cfg = PerceptionConfig()
    if a.true_regions:
        cfg = cfg.without_region_splits()       # the given regions are whole clusters
    _overridden(cfg, a.set, "--set")
    if a.ab and a.repeat < 2:
        print("bench_perception: --ab needs --repeat 2 or more: a frame's first run fills caches that the next "
              "runs of the frame use, so the two configurations take turns first", file=sys.stderr)
        sys.exit(2)
    cfg_b = _overridden(copy.deepcopy(cfg), a.ab, "--ab") if a.ab else None
    cache = Path(a.cache) if a.cache else None
    print(f"perception benchmark: {a.scenes} scene(s) per family, seed {a.seed}, belt {a.belt}, "
          f"{cam.width}x{cam.height}, OpenCV threads {cv2.getNumThreads()}, "
          f"{'each frame the fastest of ' + str(a.repeat) + ' runs, ' if a.repeat > 1 else ''}"
          f"{'the TRUE regions instead of the segmentation, ' if a.true_regions else ''}"
          f"perception from {PERCEPTION_SRC}")
    # the machine's speed before and after the frames (machine_speed.py): it drifts on shared VMs
    speed_before = machine_reference()
    results = {}
    progress = Progress(len(families) * a.scenes, a.quiet)
    for fam in families:
        results[fam] = evaluate_family(fam, a, cam, cfg, gripper, tool, cache, progress, cfg_b)
        print_family(fam, results[fam])
    all_times_b = [t for r in results.values() for t in r.pop("_times_b")]
    stage_b: dict[str, list[float]] = {}
    for r in results.values():
        for st, v in r.pop("_stages_b").items():
            stage_b.setdefault(st, []).extend(v)
    all_times = [t for r in results.values() for t in r.pop("_times")]
    all_cpu = [t for r in results.values() for t in r.pop("_cpu")]
    stage_all: dict[str, list[float]] = {}
    for r in results.values():
        for s, v in r.pop("_stages").items():
            stage_all.setdefault(s, []).extend(v)
    stage_med = {s: float(np.median(v)) for s, v in stage_all.items()}
    print(f"\nall families: time/frame median {np.median(all_times) * 1000:.0f} ms "
          f"(mean {np.mean(all_times) * 1000:.0f} ms, process CPU time median {np.median(all_cpu) * 1000:.0f} ms) "
          f"over {len(all_times)} frames")
    print("per-stage time, median over all frames (ms):")
    print("| " + " | ".join(stage_med) + " |")
    print("| " + " | ".join(f"{v:.1f}" for v in stage_med.values()) + " |")
    speed_after = machine_reference()
    speed = {k: [speed_before[k], speed_after[k]] for k in speed_before}
    print(f"machine speed (benchmarks/machine_speed.py), before / after the frames: Python loop of 10^7 additions "
          f"{speed['python_loop_s'][0]:.2f} / {speed['python_loop_s'][1]:.2f} s, OpenCV blur of a 1280x960 "
          f"image {speed['opencv_blur_ms'][0]:.2f} / {speed['opencv_blur_ms'][1]:.2f} ms")
    for r in results.values():
        r.pop("factor_error_median_p90", None)
    result = {"families": results, "time_median_ms": float(np.median(all_times)) * 1000.0,
              "cpu_median_ms": float(np.median(all_cpu)) * 1000.0,
              "stage_median_ms": stage_med, "belt": a.belt, "seed": a.seed, "scenes": a.scenes,
              "threads": a.threads, "repeat": a.repeat, "machine_speed": speed, "true_regions": a.true_regions}
    if cfg_b is not None:
        ratio = np.asarray(all_times_b) / np.asarray(all_times)
        result["ab"] = {"set": list(a.ab), "time_median_ms": float(np.median(all_times_b)) * 1000.0,
                        "time_median_ms_base": result["time_median_ms"], "ratio_median": float(np.median(ratio)),
                        "stage_median_ms": {st: float(np.median(v)) for st, v in stage_b.items()}}
        ab = result["ab"]
        print(f"A/B (--ab {' '.join(a.ab)}), the two run frame by frame: {ab['time_median_ms_base']:.1f} ms "
              f"without, {ab['time_median_ms']:.1f} ms with it, median per frame; per-frame ratio median "
              f"{ab['ratio_median']:.3f}")
        print("| " + " | ".join(ab["stage_median_ms"]) + " |")
        print("| " + " | ".join(f"{v:.1f}" for v in ab["stage_median_ms"].values()) + " |")
    if a.plot is not None:
        import plots

        for path in plots.perception(result, a.plot):
            print(f"wrote {path}")
    if a.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()

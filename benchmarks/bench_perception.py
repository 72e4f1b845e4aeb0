"""Perception accuracy and speed on rendered scenes of every family, against the world's ground truth.

Usage:
    python benchmarks/bench_perception.py [--scenes N] [--families a,b] [--seed S] [--cache DIR]

Prints per-frame processing time (median, max) and, per family: detection rate
(true clusters whose stalk is visible and that were found), false detections,
cluster-count error, visible-area error, berry count error (against the berries
visible in the left image), stalk end point errors in mm (A, B, world frame),
node flag accuracy, and per-factor errors against true_factors (when the world
package provides it).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "grasp_fce_perception"))
sys.path.insert(0, str(ROOT / "src" / "grasp_fce_robot_sim"))

from grasp_fce_perception.factors import FACTOR_NAMES, GripperGeometry, ToolPose  # noqa: E402
from grasp_fce_perception.pipeline import PerceptionConfig, run_pipeline  # noqa: E402
from grasp_fce_perception.stereo_camera_model import StereoCameraModel  # noqa: E402

FAMILIES = ("position_constraints", "cluster_features", "stalk_features", "robot_pose")


def render_scene(family: str, seed: int, batch: int, cam: StereoCameraModel, cache: Path | None) -> dict:
    """Rendered pair + ground truth for one batch (cached as .npz, the world is regenerated cheaply)."""
    from grasp_fce_robot_sim.world.renderer import StereoRenderer
    from grasp_fce_robot_sim.world.scene_generator import generate_batch

    world = generate_batch(family, seed, batch)
    key = None
    if cache is not None:
        src = (ROOT / "src/grasp_fce_robot_sim/grasp_fce_robot_sim/world/renderer.py").read_bytes()
        src += (ROOT / "src/grasp_fce_robot_sim/grasp_fce_robot_sim/world/scene_generator.py").read_bytes()
        key = cache / f"{family}_{seed}_{batch}_{hashlib.sha1(src).hexdigest()[:10]}_v2.npz"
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


def evaluate(families: list[str], scenes: int, seed: int, cache: Path | None, verbose: bool) -> None:
    cam = StereoCameraModel.load(ROOT / "config" / "camera.yaml")
    gripper = GripperGeometry()
    tool = ToolPose(0.0, 0.0, 0.30, 0.0)
    cfg = PerceptionConfig()
    all_times = []
    print(f"perception benchmark: {scenes} scene(s) per family, seed {seed}, {cam.width}x{cam.height}")
    for fam in families:
        times, n_true, n_found, n_false, area_err, berry_err, a_err, b_err, node_ok, n_stalk = (
            [], 0, 0, 0, [], [], [], [], [], 0)
        fac_err: dict[str, list[float]] = {n: [] for n in FACTOR_NAMES}
        for k in range(scenes):
            fr = render_scene(fam, seed, k + 1, cam, cache)
            world, label, part = fr["world"], fr["label"], fr["part"]
            t0 = time.perf_counter()
            res = run_pipeline(fr["left"], fr["right"], cam, gripper, tool, cfg)
            times.append(time.perf_counter() - t0)
            truth_tab = true_factor_table(world, cam, gripper, tool, fr)
            # which truth cluster each detection is (most overlapping label)
            matched: dict[int, object] = {}
            for o in res.observations:
                m = res.labels == o.region_label
                ids, cnt = np.unique(label[m], return_counts=True)
                cnt = cnt[ids > 0]
                ids = ids[ids > 0]
                if len(ids) == 0:
                    n_false += 1
                    continue
                cid = int(ids[np.argmax(cnt)])
                if cid in matched:
                    n_false += 1
                    continue
                matched[cid] = o
            for cid, cl in world.clusters.items():
                vis = int((label == cid).sum())
                stalk_vis = int(((label == cid) & (part == 3)).sum())
                if vis < 2000:
                    continue
                n_true += 1
                if stalk_vis > 150:
                    n_stalk += 1
                o = matched.get(cid)
                if o is None:
                    continue
                n_found += 1
                area_err.append(abs(o.visible_area_px - vis) / vis)
                berry_err.append(o.berry_count / max(cl.berry_count, 1))
                a_err.append(float(np.linalg.norm(o.stalk_a - cl.stalk_a)) * 1000.0)
                b_err.append(float(np.linalg.norm(o.stalk_b - cl.stalk_b)) * 1000.0)
                node_ok.append(bool(o.has_node) == bool(cl.has_node))
                if truth_tab is not None and cid in truth_tab:
                    tv = truth_tab[cid]
                    for i, n in enumerate(FACTOR_NAMES):
                        if i < len(tv) and np.isfinite(tv[i]):
                            fac_err[n].append(abs(o.values[i] - tv[i]))
            if verbose:
                print(f"  {fam} #{k + 1}: {len(world.clusters)} clusters, found {len(res.observations)}, "
                      f"rejected {[r.reason for r in res.rejected]}, {times[-1] * 1000:.0f} ms")
        all_times += times
        med = lambda v: float(np.median(v)) if len(v) else float("nan")  # noqa: E731
        p90 = lambda v: float(np.percentile(v, 90)) if len(v) else float("nan")  # noqa: E731
        print(f"\n[{fam}] time/frame median {med(times) * 1000:.0f} ms, max {max(times) * 1000:.0f} ms")
        print(f"  clusters (visible >= 2000 px): {n_true}, with a visible stalk: {n_stalk}, found: {n_found} "
              f"(detection rate {n_found / max(n_true, 1):.1%}, of stalk-visible {n_found / max(n_stalk, 1):.1%}),"
              f" false/duplicate: {n_false}")
        right = int(sum(e < 15.0 for e in a_err))
        print(f"  found with their own stalk (A within 15 mm): {right} ({right / max(n_stalk, 1):.1%} of the clusters "
              f"with a visible stalk)")
        print(f"  visible area rel. error median {med(area_err):.1%}, p90 {p90(area_err):.1%}")
        print(f"  berries found / berries in the cluster (hidden ones included): median {med(berry_err):.2f}, "
              f"p10-p90 {np.percentile(berry_err, 10) if berry_err else float('nan'):.2f}-{p90(berry_err):.2f}")
        print(f"  stalk A error median {med(a_err):.1f} mm, p90 {p90(a_err):.1f} mm; "
              f"B error median {med(b_err):.1f} mm, p90 {p90(b_err):.1f} mm")
        print(f"  node flag correct: {np.mean(node_ok) if node_ok else float('nan'):.1%}")
        if any(fac_err.values()):
            print("  factor |error| median / p90: " + ", ".join(
                f"{n} {med(v):.2f}/{p90(v):.2f}" for n, v in fac_err.items() if v))
    print(f"\nall families: time/frame median {np.median(all_times) * 1000:.0f} ms "
          f"(mean {np.mean(all_times) * 1000:.0f} ms) over {len(all_times)} frames")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--cache", default="/tmp/grasp_fce_bench_cache", help="rendered-scene cache ('' = none)")
    ap.add_argument("-v", "--verbose", action="store_true")
    a = ap.parse_args()
    evaluate([f for f in a.families.split(",") if f], a.scenes, a.seed, Path(a.cache) if a.cache else None,
             a.verbose)


if __name__ == "__main__":
    main()

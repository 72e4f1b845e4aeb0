"""How far the SGBM height map (depth_split.height_map) lies from the true surface, on rendered scenes.

Usage:
    python benchmarks/bench_height_map.py [--families a,b] [--seed S] [--scenes N] [--json]

The grasp planner tests the finger sweep against heights from this map (the neighbours' berry
spheres and the height-map points, seen_grasp.py), so a bias of the map is a bias of the predicted
clearances. Compared with the renderer's depth (`depth_left`, ground truth, used here only) over
three sets of left pixels where SGBM matched: the belt, all foreground, and the berry tops (pixels
of a berry that are the highest of the true surface within 4 px, where the fingers meet a berry
first). Prints per family the median and the 10th / 90th percentiles of SGBM - true (mm); with
--json the last stdout line is one JSON object {"families": {name: {set: {"median_mm", "p10_mm",
"p90_mm", "n"}}}, "all": {...}}.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "grasp_fce_perception"))
sys.path.insert(0, str(ROOT / "src" / "grasp_fce_robot_sim"))

from grasp_fce_perception.depth_split import height_map  # noqa: E402
from grasp_fce_perception.perception_params import load_param_file, perception_config  # noqa: E402
from grasp_fce_perception.stereo_camera_model import StereoCameraModel  # noqa: E402

FAMILIES = ("position_constraints", "cluster_features", "stalk_features", "robot_pose")
SETS = ("belt", "foreground", "berry_tops")


def differences(world: object, cam: StereoCameraModel, cfg: object) -> dict[str, np.ndarray]:
    """SGBM height - true height (mm) over the three pixel sets of one rendered frame."""
    from grasp_fce_robot_sim.world.renderer import PART_BERRY, RenderOptions, StereoRenderer

    frame = StereoRenderer(cam, RenderOptions(noise=True, shadows=True)).render(world)
    h_img, w_img = frame.label_left.shape
    sgbm = height_map(frame.left, frame.right, cam, cfg.max_height_mm, cfg.depth_split, (0, 0, w_img, h_img))
    true = (cam.belt_depth() - frame.depth_left.astype(np.float64)) * 1000.0
    ok = np.isfinite(sgbm)
    fg = ok & (frame.label_left > 0) & (true > 5.0)
    peak = cv2.dilate(true.astype(np.float32), np.ones((9, 9), np.uint8))
    tops = fg & (frame.part_left == PART_BERRY) & (true >= peak - 0.2)
    d = sgbm - true
    return {"belt": d[ok & (frame.label_left == 0)], "foreground": d[fg], "berry_tops": d[tops]}


def summary(values: list[np.ndarray]) -> dict[str, float]:
    v = np.concatenate(values) if values else np.zeros(0)
    if not len(v):
        return {"median_mm": float("nan"), "p10_mm": float("nan"), "p90_mm": float("nan"), "n": 0}
    return {"median_mm": float(np.median(v)), "p10_mm": float(np.percentile(v, 10)),
            "p90_mm": float(np.percentile(v, 90)), "n": len(v)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--scenes", type=int, default=2, help="batches per family")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    from grasp_fce_robot_sim.world.scene_generator import generate_batch

    cfg = perception_config(load_param_file(ROOT / "config" / "perception.yaml"))
    cam = StereoCameraModel.load(ROOT / "config" / "camera.yaml")
    out: dict[str, dict] = {}
    pooled: dict[str, list[np.ndarray]] = {s: [] for s in SETS}
    print(f"{'family':22s} {'set':11s} {'median':>8s} {'p10':>8s} {'p90':>8s} {'pixels':>9s}   (SGBM - true, mm)")
    for fam in [f for f in a.families.split(",") if f]:
        per: dict[str, list[np.ndarray]] = {s: [] for s in SETS}
        for b in range(1, a.scenes + 1):
            for s, v in differences(generate_batch(fam, a.seed, b), cam, cfg).items():
                per[s].append(v)
                pooled[s].append(v)
        out[fam] = {s: summary(per[s]) for s in SETS}
        for s in SETS:
            r = out[fam][s]
            print(f"{fam:22s} {s:11s} {r['median_mm']:8.1f} {r['p10_mm']:8.1f} {r['p90_mm']:8.1f} {r['n']:9d}")
    result = {"families": out, "all": {s: summary(pooled[s]) for s in SETS}, "seed": a.seed, "scenes": a.scenes}
    for s in SETS:
        r = result["all"][s]
        print(f"{'all':22s} {s:11s} {r['median_mm']:8.1f} {r['p10_mm']:8.1f} {r['p90_mm']:8.1f} {r['n']:9d}")
    if a.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()

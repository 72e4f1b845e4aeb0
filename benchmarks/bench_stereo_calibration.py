"""Stereo calibration accuracy on rendered plates (issue 14's figures), over seeds and plate kinds.

    python benchmarks/bench_stereo_calibration.py                      # 3 seeds x 3 plates, 1280 x 960
    python benchmarks/bench_stereo_calibration.py --seeds 5 --json     # last stdout line: one JSON object

Each seed draws a rig (distortion, unequal intrinsics, relative rotation,
tilt over the belt: calibration_plate.example_raw_rig), renders calibration
views with blur, noise, a lighting gradient and vignetting, holds some views
out, and compares the calibration with the truth: worst relative error of
fx, fy, cx, cy over both cameras, baseline error, RMS reprojection error, the
median rectified row difference on the held-out views, belt height and tilt.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from grasp_fce_perception.belt_plane import belt_plane, plate_pose_stereo
from grasp_fce_perception.calibration_pattern import PatternSpec
from grasp_fce_perception.stereo_calibration import calibrate_stereo, detect_pairs, rectified_row_errors
from grasp_fce_robot_sim.world.calibration_plate import (
    PlateLighting,
    example_raw_rig,
    render_calibration_session,
    true_belt_in_left_raw,
    true_extrinsics,
)

PLATES = {
    "chessboard": PatternSpec("chessboard", 9, 6, 0.035),
    "circles": PatternSpec("circles", 7, 7, 0.04),
    "acircles": PatternSpec("acircles", 4, 11, 0.02),
}


def run_one(kind: str, seed: int, views: int, holdout: int, belt: int, light: PlateLighting) -> dict:
    rng = np.random.default_rng(seed)
    rig = example_raw_rig(rng, tilt_deg=rng.uniform(2.0, 8.0))
    spec = PLATES[kind]
    t0 = time.perf_counter()
    session = render_calibration_session(rig, spec, views + holdout, belt, rng, light)
    t1 = time.perf_counter()
    dets = detect_pairs(session.views, spec)
    cal = calibrate_stereo(dets[:views], spec)
    t2 = time.perf_counter()
    rel = []
    for est, true in ((cal.K1, rig.left.K), (cal.K2, rig.right.K)):
        rel += [abs(est[i, j] - true[i, j]) / true[i, j] for i, j in ((0, 0), (1, 1), (0, 2), (1, 2))]
    _, T_true = true_extrinsics(rig)
    rows = rectified_row_errors(cal, dets[views:])
    belt_dets = [d for d in detect_pairs(session.belt_views, spec) if d.usable]
    poses = [plate_pose_stereo(spec.object_points(), d.left, d.right, cal)[:2] for d in belt_dets]
    plane = belt_plane(poses)
    n_true, h_true = true_belt_in_left_raw(rig)
    return {
        "plate": kind, "seed": seed, "views_used": len(cal.views_used), "views_rejected": len(cal.views_rejected),
        "intrinsics_max_rel_err_pct": 100 * max(rel),
        "baseline_err_mm": 1000 * abs(cal.baseline_m - float(np.linalg.norm(T_true))),
        "rms_px": cal.rms_px,
        "rect_row_median_px_holdout": float(np.median(rows)) if len(rows) else None,
        "belt_height_err_mm": 1000 * abs(plane.height_m - h_true),
        "belt_tilt_err_deg": abs(plane.tilt_raw_deg - math.degrees(math.acos(-n_true[2]))),
        "render_s": t1 - t0, "detect_calibrate_s": t2 - t1,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--first-seed", type=int, default=100)
    p.add_argument("--plates", default="chessboard,circles,acircles")
    p.add_argument("--views", type=int, default=14, help="calibration views per run")
    p.add_argument("--holdout", type=int, default=4, help="views kept out for the rectification check")
    p.add_argument("--belt", type=int, default=2, help="views of the plate lying on the belt")
    p.add_argument("--noise", type=float, default=2.0, help="sensor noise (grey levels)")
    p.add_argument("--blur", type=float, default=0.8, help="blur sigma (px)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    light = PlateLighting(noise_sigma=a.noise, blur_sigma_px=a.blur, gradient=(0.3, -0.2), vignetting=0.2)
    results = []
    header = (f"{'plate':10s} {'seed':>4s} {'used':>4s} {'K err %':>8s} {'B err mm':>8s} {'rms px':>7s} "
              f"{'row px':>7s} {'h err mm':>8s} {'tilt err':>8s}")
    print(header)
    for kind in a.plates.split(","):
        for seed in range(a.first_seed, a.first_seed + a.seeds):
            r = run_one(kind, seed, a.views, a.holdout, a.belt, light)
            results.append(r)
            print(f"{kind:10s} {seed:4d} {r['views_used']:4d} {r['intrinsics_max_rel_err_pct']:8.3f} "
                  f"{r['baseline_err_mm']:8.3f} {r['rms_px']:7.3f} {r['rect_row_median_px_holdout']:7.3f} "
                  f"{r['belt_height_err_mm']:8.3f} {r['belt_tilt_err_deg']:8.3f}", flush=True)
    worst = {k: max(r[k] for r in results) for k in ("intrinsics_max_rel_err_pct", "baseline_err_mm", "rms_px",
                                                     "rect_row_median_px_holdout", "belt_height_err_mm",
                                                     "belt_tilt_err_deg")}
    print("worst: " + ", ".join(f"{k} {v:.3f}" for k, v in worst.items()))
    print("limits (issue 14): intrinsics 0.5 %, baseline 0.5 mm, rms 0.3 px, belt height 1 mm, tilt 0.2 deg")
    if a.json:
        print(json.dumps({"runs": results, "worst": worst}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

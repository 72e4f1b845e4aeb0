"""stereo_calibrate: calibrate the user's two cameras and where they are above the belt (docs/calibration.md).

    stereo_calibrate --left 'calib/left*.png' --right 'calib/right*.png' --pattern chessboard --grid 8x5 \\
        --spacing 0.025 --belt-left 'calib/belt_left*.png' --belt-right 'calib/belt_right*.png' --out calib/result

Writes OUT/left.yaml and OUT/right.yaml (ROS camera calibration YAML, for the
camera driver's camera_info), OUT/camera.yaml (the project's camera parameter
file: the same calibration plus the belt pose world_from_left_optical, for
perception_node --params-file), OUT/camera_rectified.yaml (the same rig as a
driver publishing rectified images describes it) and OUT/report.json. Prints
the report; with --json its last stdout line is one JSON object. Bad input:
one line on stderr, exit 2, no file written.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from grasp_fce_common.parameter_file import find_config
from grasp_fce_perception.belt_plane import belt_plane, plate_pose_stereo, world_from_left_optical
from grasp_fce_perception.calibration_files import (
    camera_info_yaml,
    camera_parameter_file,
    rectified_model,
    write_atomically,
)
from grasp_fce_perception.calibration_inputs import InputError, bag_pairs, file_pairs
from grasp_fce_perception.calibration_pattern import PATTERNS, PatternError, PatternSpec, parse_grid
from grasp_fce_perception.stereo_calibration import (
    CalibrationError,
    CalibrationOptions,
    StereoCalibration,
    calibrate_stereo,
    detect_pairs,
    rectified_row_errors,
)
from grasp_fce_perception.stereo_camera_model import CameraModelError, StereoCameraModel

PROG = "stereo_calibrate"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_argument_group("calibration views (two globs or folders, or a bag)")
    src.add_argument("--left", help="left images: a folder or a quoted glob ('calib/left*.png')")
    src.add_argument("--right", help="right images, paired with the left ones in file-name order")
    src.add_argument("--bag", help="rosbag2 bag directory with the two image topics")
    src.add_argument("--left-topic", default="/stereo/left/image_raw", help="left image topic in --bag")
    src.add_argument("--right-topic", default="/stereo/right/image_raw", help="right image topic in --bag")
    src.add_argument("--slop", type=float, default=0.005, help="largest left/right stamp difference in a bag (s)")
    src.add_argument("--every", type=int, default=1, help="take every n-th pair of a bag (video has near-duplicates)")
    pat = p.add_argument_group("plate")
    pat.add_argument("--pattern", required=True, choices=PATTERNS,
                     help="chessboard, circles (symmetric grid) or acircles (asymmetric grid)")
    pat.add_argument("--grid", required=True, help="COLSxROWS inner points (corners or circle centres), e.g. 8x5")
    pat.add_argument("--spacing", required=True, type=float,
                     help="square size / circle pitch (m); for acircles the row pitch (half the in-row distance)")
    belt = p.add_argument_group("belt pose (the plate lying flat on the belt)")
    belt.add_argument("--belt-left", help="left images of the plate on the belt (folder or glob)")
    belt.add_argument("--belt-right", help="right images of the plate on the belt")
    belt.add_argument("--belt-bag", help="bag with the plate on the belt (same topics as --bag)")
    belt.add_argument("--plate-thickness", type=float, default=0.0, help="plate thickness (m): its top is above "
                      "the belt by this")
    belt.add_argument("--belt-axes", choices=("baseline", "plate"), default="baseline",
                      help="world x along the baseline with the origin under the rig (default, as config/camera.yaml),"
                           " or along the plate's rows with the origin under its first point")
    belt.add_argument("--camera", help="camera parameter file whose world_from_left_optical is kept when no belt "
                      "view is given (default config/camera.yaml)")
    cal = p.add_argument_group("calibration")
    cal.add_argument("--k-coefficients", type=int, choices=(1, 2, 3), default=2,
                     help="radial distortion terms (2: k3 = 0, as ROS camera_calibration; 3 for wide lenses)")
    cal.add_argument("--fix-aspect", action="store_true", help="impose square pixels (fx = fy)")
    cal.add_argument("--zero-tangential", action="store_true", help="impose p1 = p2 = 0")
    cal.add_argument("--max-view-error", type=float, default=1.0,
                     help="reject a view whose RMS error (px) exceeds this and 3x the median")
    cal.add_argument("--min-views", type=int, default=5, help="refuse with fewer usable views")
    cal.add_argument("--holdout-every", type=int, default=5,
                     help="keep every n-th usable view out of the calibration to check the rectification (0: none)")
    cal.add_argument("--alpha", type=float, default=0.0,
                     help="rectification scaling: 0 keeps only valid pixels, 1 keeps all source pixels")
    out = p.add_argument_group("output")
    out.add_argument("--out", required=True, help="output directory (left.yaml, right.yaml, camera.yaml, ...)")
    out.add_argument("--camera-yaml", help="where to write the camera parameter file (default OUT/camera.yaml; "
                     "config/camera.yaml to update the project's)")
    out.add_argument("--left-name", default="stereo_left", help="camera_name in left.yaml")
    out.add_argument("--right-name", default="stereo_right", help="camera_name in right.yaml")
    out.add_argument("--json", action="store_true", help="last stdout line: the report as one JSON object")
    return p


class UsageError(ValueError):
    """Bad arguments (one line, exit 2)."""


def _pairs(args: argparse.Namespace, left: str | None, right: str | None, bag: str | None, what: str,
           warn: Callable[[str], None]) -> list | None:
    if bag and (left or right):
        raise UsageError(f"{what}: give either a bag or left/right images, not both")
    if bag:
        return bag_pairs(bag, args.left_topic, args.right_topic, args.slop, args.every, warn)
    if bool(left) != bool(right):
        raise UsageError(f"{what}: left and right images must be given together")
    if not left:
        return None
    return file_pairs(left, right, what)


def _summary_json(cal: StereoCalibration, extra: dict[str, Any]) -> dict[str, Any]:
    return {
        "rms_px": cal.rms_px,
        "views_used": len(cal.views_used),
        "views_rejected": len(cal.views_rejected),
        "baseline_m": cal.baseline_m,
        "mono_rms_px": {"left": cal.mono_rms_px[0], "right": cal.mono_rms_px[1]},
        "left": {"fx": cal.K1[0, 0], "fy": cal.K1[1, 1], "cx": cal.K1[0, 2], "cy": cal.K1[1, 2],
                 "d": [float(x) for x in cal.D1]},
        "right": {"fx": cal.K2[0, 0], "fy": cal.K2[1, 1], "cx": cal.K2[0, 2], "cy": cal.K2[1, 2],
                  "d": [float(x) for x in cal.D2]},
        "T_right_from_left_m": [float(x) for x in cal.T],
        "max_tilt_deg": cal.max_tilt_deg,
        "view_errors_px": {k: list(v) for k, v in cal.view_errors_px.items()},
        "rejected": [{"view": n, "reason": r} for n, r in cal.views_rejected],
        "warnings": list(cal.warnings),
        **extra,
    }


def _fmt_report(rep: dict[str, Any]) -> str:
    lines = [f"views used: {rep['views_used']}, rejected: {rep['views_rejected']}, held out: "
             f"{rep['views_held_out']}", "", f"{'view':40s} {'left px':>8s} {'right px':>9s}"]
    for name, (el, er) in rep["view_errors_px"].items():
        lines.append(f"{name:40s} {el:8.3f} {er:9.3f}")
    for r in rep["rejected"]:
        lines.append(f"rejected {r['view']}: {r['reason']}")
    lines.append("")
    lines.append(f"reprojection error (RMS): stereo {rep['rms_px']:.3f} px; mono left "
                 f"{rep['mono_rms_px']['left']:.3f} px, right {rep['mono_rms_px']['right']:.3f} px")
    for side in ("left", "right"):
        c = rep[side]
        lines.append(f"{side:5s}: fx {c['fx']:.2f}  fy {c['fy']:.2f}  cx {c['cx']:.2f}  cy {c['cy']:.2f}  D "
                     f"[{', '.join(f'{x:.5f}' for x in c['d'])}]")
    lines.append(f"baseline: {1000 * rep['baseline_m']:.2f} mm (T = "
                 f"[{', '.join(f'{1000 * x:.2f}' for x in rep['T_right_from_left_m'])}] mm)")
    if rep.get("rect_row_median_px_holdout") is not None:
        lines.append(f"rectified row difference, held-out views: median {rep['rect_row_median_px_holdout']:.3f} px, "
                     f"95th percentile {rep['rect_row_p95_px_holdout']:.3f} px")
    lines.append(f"rectified row difference, calibration views: median {rep['rect_row_median_px_used']:.3f} px")
    if rep.get("belt_height_m") is not None:
        lines.append(f"belt: {1000 * rep['belt_height_m']:.1f} mm below the left camera, tilt "
                     f"{rep['belt_tilt_deg']:.2f} deg from the rectified optical axis ({rep['belt_views']} view(s),"
                     f" spread {1000 * rep['belt_height_spread_m']:.2f} mm)")
    else:
        lines.append("belt: no belt view given; world_from_left_optical kept from " + str(rep["pose_source"]))
    t = rep["world_from_left_optical"]
    lines.append(f"world_from_left_optical: translation [{', '.join(f'{x:.4f}' for x in t['translation'])}] m, "
                 f"rotation_rpy [{', '.join(f'{x:.5f}' for x in t['rotation_rpy'])}] rad")
    for w in rep["warnings"]:
        lines.append(f"WARNING: {w}")
    lines.append("written: " + ", ".join(rep["files"]))
    return "\n".join(lines)


def run(args: argparse.Namespace, warn: Callable[[str], None]) -> dict[str, Any]:
    try:
        cols, rows = parse_grid(args.grid)
        spec = PatternSpec(args.pattern, cols, rows, args.spacing)
    except PatternError as exc:
        raise UsageError(str(exc)) from exc
    if not (0.0 <= args.plate_thickness < 1.0):
        raise UsageError(f"--plate-thickness {args.plate_thickness}: expected metres, 0 <= t < 1")
    if not (0.0 <= args.alpha <= 1.0):
        raise UsageError(f"--alpha {args.alpha}: expected 0 ... 1")
    if args.min_views < 3:
        raise UsageError(f"--min-views {args.min_views}: at least 3")
    pairs = _pairs(args, args.left, args.right, args.bag, "--left/--right", warn)
    if pairs is None:
        raise UsageError("no calibration views: give --left and --right, or --bag")
    belt_pairs = _pairs(args, args.belt_left, args.belt_right, args.belt_bag, "--belt-left/--belt-right", warn)

    detections = detect_pairs(pairs, spec)
    usable = [d for d in detections if d.usable]
    held_out = []
    k = args.holdout_every
    if k > 0 and len(usable) - len(usable) // k >= max(args.min_views, 2 * k):
        held_out = usable[k - 1::k]
    held_names = {d.name for d in held_out}
    calib_views = [d for d in detections if d.name not in held_names]
    options = CalibrationOptions(k_coefficients=args.k_coefficients, fix_aspect_ratio=args.fix_aspect,
                                 zero_tangential=args.zero_tangential, max_view_error_px=args.max_view_error,
                                 min_views=args.min_views, alpha=args.alpha)
    cal = calibrate_stereo(calib_views, spec, options)
    if belt_pairs is not None and (belt_pairs[0][1].shape[1], belt_pairs[0][1].shape[0]) != cal.size:
        raise InputError(f"belt images are {belt_pairs[0][1].shape[1]}x{belt_pairs[0][1].shape[0]}, the calibration "
                         f"images {cal.size[0]}x{cal.size[1]}")
    extra: dict[str, Any] = {"views_held_out": len(held_out), "pattern": spec.kind, "grid": f"{cols}x{rows}",
                             "spacing_m": spec.spacing}
    used_rows = rectified_row_errors(cal, [d for d in detections if d.name in set(cal.views_used)])
    extra["rect_row_median_px_used"] = float(np.median(used_rows))
    if held_out:
        rows_h = rectified_row_errors(cal, held_out)
        extra["rect_row_median_px_holdout"] = float(np.median(rows_h))
        extra["rect_row_p95_px_holdout"] = float(np.percentile(rows_h, 95))
    else:
        extra["rect_row_median_px_holdout"] = None
    reordered = [d.name for d in detections if d.reordered]
    if reordered:
        extra["reordered_right_views"] = reordered

    if belt_pairs is not None:
        belt_dets = detect_pairs(belt_pairs, spec)
        ok = [d for d in belt_dets if d.usable]
        for d in belt_dets:
            if not d.usable:
                cal.warnings.append(f"belt view {d.name} skipped: {d.reason}")
        if not ok:
            raise CalibrationError("no belt view shows the plate: the belt pose cannot be measured ("
                                   + "; ".join(f"{d.name}: {d.reason}" for d in belt_dets[:3]) + ")")
        poses = []
        obj = spec.object_points()
        for d in ok:
            Rm, t, err = plate_pose_stereo(obj, d.left, d.right, cal)
            if err > max(1.0, 5 * cal.rms_px):
                cal.warnings.append(f"belt view {d.name}: the plate pose reprojects with {err:.2f} px: is the plate "
                                    "flat and the same plate?")
            poses.append((Rm, t))
        plane = belt_plane(poses, args.plate_thickness)
        T = world_from_left_optical(plane, cal, args.belt_axes)
        tilts = [math.degrees(math.acos(min(1.0, abs(float(Rm[2, 2]))))) for Rm, _ in poses]
        if max(tilts) > 20.0:
            cal.warnings.append(f"a belt view is tilted {max(tilts):.0f} deg against the camera: is the plate lying "
                                "flat on the belt?")
        extra.update(belt_height_m=plane.height_m, belt_tilt_deg=plane.tilt_rectified_deg(cal.R1),
                     belt_tilt_raw_deg=plane.tilt_raw_deg, belt_views=len(ok),
                     belt_height_spread_m=float(np.ptp(plane.view_heights_m)),
                     belt_normal_rectified=[float(x) for x in plane.normal_rectified(cal.R1)],
                     pose_source="belt views")
    else:
        src = Path(args.camera) if args.camera else find_config("camera.yaml", "grasp_fce_perception")
        if src is None:
            raise UsageError("no belt view and no camera.yaml to keep world_from_left_optical from: give --belt-left/"
                             "--belt-right or --camera")
        try:
            T = StereoCameraModel.load(src).world_from_left_optical
        except CameraModelError as exc:
            raise InputError(str(exc)) from exc
        extra.update(belt_height_m=None, pose_source=str(src))
        cal.warnings.append("no belt view: the camera pose over the belt (world_from_left_optical) is the one of "
                            f"{src}, not measured")

    model = cal.stereo_model(T)
    params = model.to_params()
    extra["world_from_left_optical"] = params["world_from_left_optical"]
    out = Path(args.out)
    cam_yaml = Path(args.camera_yaml) if args.camera_yaml else out / "camera.yaml"
    header = (f"Written by stereo_calibrate ({spec.kind} {cols}x{rows}, {spec.spacing} m; "
              f"{len(cal.views_used)} views, RMS {cal.rms_px:.3f} px, baseline {1000 * cal.baseline_m:.2f} mm).\n"
              "Raw-image calibration (K, D of each camera; R, P of the rectification): for a driver publishing\n"
              "unrectified images; perception_node rectifies them. world_from_left_optical: the rectified left\n"
              "optical frame over the belt (" + str(extra["pose_source"]) + ").")
    rect_header = header.split("\n")[0] + ("\nRectified form (D = 0, R = I, K = P): for images already rectified "
                                           "(simulation, stereo heads that rectify).")
    files = {
        out / "left.yaml": camera_info_yaml(model.left, args.left_name),
        out / "right.yaml": camera_info_yaml(model.right, args.right_name),
        cam_yaml: camera_parameter_file(model, header),
        out / "camera_rectified.yaml": camera_parameter_file(rectified_model(model), rect_header),
    }
    extra["files"] = [str(f) for f in files] + [str(out / "report.json")]
    report = _summary_json(cal, extra)
    files[out / "report.json"] = json.dumps(report, indent=1, default=float) + "\n"
    write_atomically(files)
    return report


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def warn(text: str) -> None:
        print(f"{PROG}: warning: {text}", file=sys.stderr)

    try:
        report = run(args, warn)
    except (UsageError, InputError, CalibrationError, PatternError, CameraModelError) as exc:
        print(f"{PROG}: error: {exc}; nothing written", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{PROG}: error: cannot write the results ({exc}); nothing written", file=sys.stderr)
        return 2
    print(_fmt_report(report))
    if args.json:
        print(json.dumps(report, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())

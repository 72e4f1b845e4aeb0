"""Stereo calibration from detected plate views: mono calibration of each camera, then the pair, then rectification.

Why in this order: each camera's intrinsics and distortion come first from its
own views (cv2.calibrateCamera), and seed the joint refinement of both cameras
and their relative pose (cv2.stereoCalibrate with CALIB_USE_INTRINSIC_GUESS);
cv2.stereoRectify then gives the R and P a ROS driver publishes. A view whose
reprojection error is far above the others (a mis-detection, motion blur) is
rejected with its reason and the calibration is repeated without it. The
report says what the data cannot pin (few views, no tilt, non-square pixels).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from grasp_fce_perception.calibration_pattern import PatternSpec, detect_pattern, match_order
from grasp_fce_perception.stereo_camera_model import PinholeCamera, StereoCameraModel


class CalibrationError(ValueError):
    """The views cannot give a calibration (the message says which and why)."""


@dataclass
class PairDetection:
    """One left/right view: its points in plate order, or why it is unusable."""

    name: str
    left: np.ndarray | None
    right: np.ndarray | None
    size: tuple[int, int]
    reordered: bool = False
    reason: str | None = None

    @property
    def usable(self) -> bool:
        return self.reason is None


@dataclass(frozen=True)
class CalibrationOptions:
    k_coefficients: int = 2          # radial terms of plumb_bob (2: k3 fixed at 0, as ROS camera_calibration)
    fix_aspect_ratio: bool = False   # fx = fy (square pixels) imposed instead of estimated
    zero_tangential: bool = False    # p1 = p2 = 0
    max_view_error_px: float = 1.0   # a view whose RMS error exceeds this (and 3x the median) is rejected
    min_views: int = 3               # fewer usable views: refuse
    recommended_views: int = 10      # fewer: warn
    min_tilt_deg: float = 15.0       # largest plate tilt below this: warn that the focal length is loose
    alpha: float = 0.0               # stereoRectify free scaling: 0 = only valid pixels, 1 = all source pixels


@dataclass
class StereoCalibration:
    """The calibrated pair and its report figures (errors in pixels, lengths in metres)."""

    size: tuple[int, int]
    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray           # right camera from left camera (raw optical frames)
    T: np.ndarray
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    rms_px: float
    mono_rms_px: tuple[float, float]
    view_errors_px: dict[str, tuple[float, float]]
    views_used: list[str]
    views_rejected: list[tuple[str, str]]
    max_tilt_deg: float
    std_intrinsics: dict[str, float]
    warnings: list[str] = field(default_factory=list)

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.T))

    def stereo_model(self, world_from_left_optical: np.ndarray) -> StereoCameraModel:
        return stereo_model_from_raw(self.size, self.K1, self.D1, self.K2, self.D2, self.R1, self.R2, self.P1,
                                     self.P2, world_from_left_optical)


def stereo_model_from_raw(size: tuple[int, int], K1: np.ndarray, D1: np.ndarray, K2: np.ndarray, D2: np.ndarray,
                          R1: np.ndarray, R2: np.ndarray, P1: np.ndarray, P2: np.ndarray,
                          world_from_left_optical: np.ndarray) -> StereoCameraModel:
    """The rig as CameraInfo describes it (raw K, D; rectification R, P); the pose is of the rectified left frame."""
    w, h = size
    left = PinholeCamera(w, h, K1, np.asarray(D1).ravel(), R1, P1, "plumb_bob", "stereo_left_optical")
    right = PinholeCamera(w, h, K2, np.asarray(D2).ravel(), R2, P2, "plumb_bob", "stereo_right_optical")
    return StereoCameraModel(left, right, world_from_left_optical)


def rectify(size: tuple[int, int], K1: np.ndarray, D1: np.ndarray, K2: np.ndarray, D2: np.ndarray, R: np.ndarray,
            T: np.ndarray, alpha: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """R1, R2, P1, P2 of cv2.stereoRectify with zero disparity at infinity (cx equal in both P)."""
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(K1, D1, K2, D2, size, R, T, flags=cv2.CALIB_ZERO_DISPARITY,
                                                alpha=alpha)
    return R1, R2, P1, P2


def detect_pairs(pairs: Sequence[tuple[str, np.ndarray, np.ndarray]], spec: PatternSpec) -> list[PairDetection]:
    """Detect the plate in both images of every pair and give the right points the left's order."""
    out = []
    for name, left_img, right_img in pairs:
        lsize = (left_img.shape[1], left_img.shape[0])
        rsize = (right_img.shape[1], right_img.shape[0])
        if lsize != rsize:
            out.append(PairDetection(name, None, None, lsize, reason=f"left image is {lsize[0]}x{lsize[1]}, right "
                                     f"{rsize[0]}x{rsize[1]}"))
            continue
        lp = detect_pattern(left_img, spec)
        rp = detect_pattern(right_img, spec)
        missing = [side for side, p in (("left", lp), ("right", rp)) if p is None]
        if missing:
            out.append(PairDetection(name, lp, rp, lsize, reason=f"{spec.kind} {spec.cols}x{spec.rows} not found in "
                                     f"the {' and '.join(missing)} image"))
            continue
        rp, changed = match_order(lp, rp, spec)
        out.append(PairDetection(name, lp, rp, lsize, reordered=changed))
    return out


def _flags(options: CalibrationOptions) -> int:
    flags = 0
    if options.k_coefficients <= 2:
        flags |= cv2.CALIB_FIX_K3
    if options.k_coefficients <= 1:
        flags |= cv2.CALIB_FIX_K2
    if options.fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if options.zero_tangential:
        flags |= cv2.CALIB_ZERO_TANGENT_DIST
    return flags


_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


def _view_rms(obj: np.ndarray, img: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, K: np.ndarray,
              D: np.ndarray) -> float:
    uv, _ = cv2.projectPoints(obj, rvec, tvec, K, D)
    return float(np.sqrt(np.mean(np.sum((uv.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))


def _mono(obj: list[np.ndarray], img: list[np.ndarray], size: tuple[int, int], flags: int):
    rms, K, D, rvecs, tvecs, std_in, _, _ = cv2.calibrateCameraExtended(
        [o.astype(np.float32) for o in obj], [i.astype(np.float32).reshape(-1, 1, 2) for i in img], size, None,
        None, flags=flags, criteria=_CRITERIA)
    return rms, K, D.ravel(), rvecs, tvecs, std_in.ravel()


def _tilt_deg(rvec: np.ndarray) -> float:
    """Angle between the plate normal and the optical axis."""
    Rm, _ = cv2.Rodrigues(rvec)
    return math.degrees(math.acos(min(1.0, abs(float(Rm[2, 2])))))


def calibrate_stereo(detections: Sequence[PairDetection], spec: PatternSpec,
                     options: CalibrationOptions | None = None) -> StereoCalibration:
    """Calibrate the pair from the usable detections; CalibrationError if too few remain."""
    try:
        return _calibrate_stereo(detections, spec, options or CalibrationOptions())
    except cv2.error as exc:  # degenerate views (all alike, collinear points) make OpenCV give up
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise CalibrationError(f"OpenCV cannot calibrate these views ({reason}): are they all alike?") from exc


def _calibrate_stereo(detections: Sequence[PairDetection], spec: PatternSpec,
                      o: CalibrationOptions) -> StereoCalibration:
    rejected = [(d.name, d.reason) for d in detections if not d.usable]
    views = [d for d in detections if d.usable]
    sizes = {d.size for d in detections}
    if len(sizes) > 1:
        listed = ", ".join(f"{w}x{h}" for w, h in sorted(sizes))
        raise CalibrationError(f"the images have different sizes ({listed}); one calibration needs one size")
    if len(views) < o.min_views:
        why = "; ".join(f"{n}: {r}" for n, r in rejected[:3])
        raise CalibrationError(f"{len(views)} usable view pair(s) of {len(detections)}, at least {o.min_views} "
                               f"needed" + (f" ({why}{'; ...' if len(rejected) > 3 else ''})" if why else ""))
    size = views[0].size
    obj_pts = spec.object_points()
    flags = _flags(o)
    while True:
        obj = [obj_pts] * len(views)
        rms1, K1, D1, rv1, tv1, std1 = _mono(obj, [v.left for v in views], size, flags)
        rms2, K2, D2, rv2, tv2, std2 = _mono(obj, [v.right for v in views], size, flags)
        errs = np.array([[_view_rms(obj_pts, v.left, rv1[i], tv1[i], K1, D1),
                          _view_rms(obj_pts, v.right, rv2[i], tv2[i], K2, D2)] for i, v in enumerate(views)])
        worst = errs.max(axis=1)
        limit = max(o.max_view_error_px, 3.0 * float(np.median(worst)))
        bad = int(np.argmax(worst))
        if worst[bad] <= limit or len(views) <= o.min_views:
            break
        rejected.append((views[bad].name, f"reprojection error {worst[bad]:.2f} px (left {errs[bad, 0]:.2f}, right "
                         f"{errs[bad, 1]:.2f}) above {limit:.2f} px: a mis-detection or a blurred view"))
        views.pop(bad)
    sflags = flags | cv2.CALIB_USE_INTRINSIC_GUESS
    res = cv2.stereoCalibrateExtended(
        [obj_pts.astype(np.float32)] * len(views), [v.left.astype(np.float32).reshape(-1, 1, 2) for v in views],
        [v.right.astype(np.float32).reshape(-1, 1, 2) for v in views], K1, D1, K2, D2, size, None, None,
        flags=sflags, criteria=_CRITERIA)
    rms, K1, D1, K2, D2, R, T = res[:7]
    per_view = res[-1]  # OpenCV 4 and 5 differ in the outputs between (rvecs, tvecs in 5)
    D1, D2 = D1.ravel(), D2.ravel()
    R1, R2, P1, P2 = rectify(size, K1, D1, K2, D2, R, T, o.alpha)
    tilts = [_tilt_deg(r) for r in rv1]
    std = {"fx_left": float(std1[0]), "fy_left": float(std1[1]), "cx_left": float(std1[2]), "cy_left": float(std1[3]),
           "fx_right": float(std2[0]), "fy_right": float(std2[1]), "cx_right": float(std2[2]),
           "cy_right": float(std2[3])}
    cal = StereoCalibration(
        size=size, K1=K1, D1=D1, K2=K2, D2=D2, R=R, T=T.ravel(), R1=R1, R2=R2, P1=P1, P2=P2, rms_px=float(rms),
        mono_rms_px=(float(rms1), float(rms2)),
        view_errors_px={v.name: (float(per_view[i][0]), float(per_view[i][1])) for i, v in enumerate(views)},
        views_used=[v.name for v in views], views_rejected=rejected, max_tilt_deg=float(max(tilts)),
        std_intrinsics=std)
    cal.warnings = _warnings(cal, views, o)
    return cal


def _coverage(points: list[np.ndarray], size: tuple[int, int]) -> float:
    """Fraction of a 4 x 4 grid of image cells that some detected point falls in (distortion needs the corners)."""
    w, h = size
    cells = set()
    for p in points:
        cx = np.clip((p[:, 0] / w * 4).astype(int), 0, 3)
        cy = np.clip((p[:, 1] / h * 4).astype(int), 0, 3)
        cells.update(zip(cx.tolist(), cy.tolist(), strict=True))
    return len(cells) / 16.0


def _warnings(cal: StereoCalibration, views: Sequence[PairDetection], o: CalibrationOptions) -> list[str]:
    out = []
    n = len(cal.views_used)
    if n < o.recommended_views:
        out.append(f"only {n} views used (at least {o.recommended_views} recommended): distortion and principal "
                   "point are loosely pinned")
    if cal.max_tilt_deg < o.min_tilt_deg:
        out.append(f"the plate is never tilted more than {cal.max_tilt_deg:.1f} deg: without tilted views the focal "
                   "length trades against the plate distance and stays loose; add views tilted 20-40 deg")
    for side, K, key in (("left", cal.K1, "left"), ("right", cal.K2, "right")):
        fx, fy = K[0, 0], K[1, 1]
        if abs(fx - fy) / fx > 0.01:
            out.append(f"{side} camera: fx {fx:.1f} and fy {fy:.1f} differ by {100 * abs(fx - fy) / fx:.1f} %: the "
                       "pixels are not square, or the data cannot tell; check the sensor data sheet (--fix-aspect "
                       "imposes fx = fy)")
        rel = cal.std_intrinsics[f"fx_{key}"] / fx
        if rel > 0.005:
            out.append(f"{side} camera: fx is uncertain by +-{100 * rel:.2f} % (1 sigma): add views at other tilts "
                       "and distances")
    for side, pts in (("left", [v.left for v in views]), ("right", [v.right for v in views])):
        cov = _coverage(pts, cal.size)
        if cov < 0.75:
            out.append(f"{side} camera: the plate reached only {100 * cov:.0f} % of the image (4 x 4 cells): "
                       "distortion is extrapolated near the edges; add views with the plate in the corners")
    return out


UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def undistort(uv: np.ndarray, K: np.ndarray, D: np.ndarray, R: np.ndarray | None = None,
              P: np.ndarray | None = None) -> np.ndarray:
    """Raw pixels -> ideal (normalised, or through R and P) coordinates, iterated to convergence.

    OpenCV's default of 5 iterations leaves tenths of a pixel in the image corners of a strongly distorted lens.
    """
    pts = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
    return cv2.undistortPoints(pts, K, D, R=R, P=P, criteria=UNDISTORT_CRITERIA).reshape(-1, 2)


def rectified_row_errors(cal: StereoCalibration, views: Sequence[PairDetection]) -> np.ndarray:
    """|v_left - v_right| (px) of every point after rectification: zero for a perfect calibration."""
    out = []
    for v in views:
        if not v.usable:
            continue
        ul = undistort(v.left, cal.K1, cal.D1, cal.R1, cal.P1)
        ur = undistort(v.right, cal.K2, cal.D2, cal.R2, cal.P2)
        out.append(np.abs(ul[:, 1] - ur[:, 1]))
    return np.concatenate(out) if out else np.zeros(0)

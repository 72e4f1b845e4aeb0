"""Raw (distorted) stereo images of a calibration plate at a known pose, for testing the calibration chain.

Why a separate renderer: the scene renderer draws ideal rectified images, but
a calibration must be tested against a rig whose intrinsics, distortion and
relative pose are known and not trivial. Every pixel is traced backwards
through the camera's own K and D (the inverse of cv2.projectPoints, iterated
to convergence), meets the plate plane through its homography, and takes the
plate's reflectance averaged over the pixel's footprint on the plate
(analytic anti-aliasing: the footprint's extent along u and v, or along the
radius of the nearest circle). Lighting (gain, gradient, vignetting), blur and
sensor noise are applied afterwards.

The plate: white paper with a margin around the pattern, lying on a grey belt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from grasp_fce_perception.calibration_pattern import PatternSpec
from grasp_fce_perception.stereo_camera_model import PinholeCamera, StereoCameraModel, rotation_from_rpy

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass(frozen=True)
class PlateLook:
    """Reflectances (0-1) and the paper margin around the pattern (in spacings)."""

    paper: float = 0.88
    ink: float = 0.08
    belt: float = 0.27
    margin: float = 1.0
    circle_diameter: float | None = None   # m; default half the nearest-neighbour centre distance


@dataclass(frozen=True)
class PlateLighting:
    """Illumination and sensor: gain, linear gradient across the image, vignetting, blur (px), noise (grey levels)."""

    gain: float = 255.0
    gradient: tuple[float, float] = (0.0, 0.0)   # relative change from the left to the right / top to bottom edge
    vignetting: float = 0.0                       # relative loss at the image corners
    blur_sigma_px: float = 0.0
    noise_sigma: float = 0.0


def plate_pose(position: tuple[float, float, float], rpy: tuple[float, float, float]) -> np.ndarray:
    """4 x 4 transform with rotation Rz Ry Rx (rad) and translation (m)."""
    T = np.eye(4)
    T[:3, :3] = rotation_from_rpy(*rpy)
    T[:3, 3] = position
    return T


def pixel_rays(camera: PinholeCamera) -> np.ndarray:
    """H x W x 2 normalised ideal coordinates (x/z, y/z) of every raw pixel centre of `camera`."""
    key = (camera.width, camera.height, tuple(camera.K.ravel()), tuple(camera.D.ravel()))
    if key not in _RAY_CACHE:
        u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
        uv = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        xy = cv2.undistortPoints(uv, camera.K, camera.D, criteria=_UNDISTORT_CRITERIA)
        if len(_RAY_CACHE) > 4:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = xy.reshape(camera.height, camera.width, 2)
    return _RAY_CACHE[key]


_RAY_CACHE: dict[tuple, np.ndarray] = {}


def _box_mean_sq(x: np.ndarray, w: np.ndarray, lo: float, hi: float, period: float | None) -> np.ndarray:
    """Mean over [x - w/2, x + w/2] of the indicator of [lo, hi], times a +-1 square wave of half period `period`.

    The square wave is +1 on [0, s), -1 on [s, 2s) (s = period); its integral is a triangle wave.
    """
    a = np.maximum(x - w / 2, lo)
    b = np.minimum(x + w / 2, hi)
    if period is None:
        return np.clip((b - a) / w, 0.0, 1.0)

    def tri(t: np.ndarray) -> np.ndarray:
        return period - np.abs(np.mod(t, 2 * period) - period)

    return np.where(b > a, (tri(b) - tri(a)) / w, 0.0)


def _reflectance(u: np.ndarray, v: np.ndarray, fu: np.ndarray, fv: np.ndarray, ju: tuple, spec: PatternSpec,
                 look: PlateLook) -> np.ndarray:
    """Pixel-averaged reflectance at plate coordinates (u, v) with footprint extents fu, fv (m)."""
    s = spec.spacing
    m = look.margin * s
    pts = spec.object_points()
    umin, vmin = pts[:, 0].min(), pts[:, 1].min()
    umax, vmax = pts[:, 0].max(), pts[:, 1].max()
    if spec.kind == "chessboard":
        lo_u, hi_u, lo_v, hi_v = umin - s, umax + s, vmin - s, vmax + s
    else:
        lo_u, hi_u, lo_v, hi_v = umin - s / 2, umax + s / 2, vmin - s / 2, vmax + s / 2
    paper = (_box_mean_sq(u, fu, lo_u - m, hi_u + m, None) * _box_mean_sq(v, fv, lo_v - m, hi_v + m, None))
    if spec.kind == "chessboard":
        # black = [in board] (1 + sq(u) sq(v)) / 2, separable: the square at (-s..0, -s..0) is black.
        inside = _box_mean_sq(u, fu, lo_u, hi_u, None) * _box_mean_sq(v, fv, lo_v, hi_v, None)
        checks = _box_mean_sq(u, fu, lo_u, hi_u, s) * _box_mean_sq(v, fv, lo_v, hi_v, s)
        black = 0.5 * (inside + checks)
    else:
        nn = s if spec.kind == "circles" else s * math.sqrt(2.0)
        radius = 0.5 * (look.circle_diameter if look.circle_diameter is not None else 0.5 * nn)
        if spec.kind == "circles":
            cu = np.clip(np.round(u / s), 0, spec.cols - 1) * s
            cv = np.clip(np.round(v / s), 0, spec.rows - 1) * s
        else:
            best = np.full(u.shape, np.inf)
            cu = np.zeros_like(u)
            cv = np.zeros_like(v)
            r0 = np.floor(v / s)
            for dr in (-1, 0, 1, 2):
                r = np.clip(r0 + dr, 0, spec.rows - 1)
                c = np.clip(np.round((u / s - np.mod(r, 2)) / 2), 0, spec.cols - 1)
                pu, pv = (2 * c + np.mod(r, 2)) * s, r * s
                d2 = (u - pu) ** 2 + (v - pv) ** 2
                closer = d2 < best
                best = np.where(closer, d2, best)
                cu, cv = np.where(closer, pu, cu), np.where(closer, pv, cv)
        du, dv = u - cu, v - cv
        dist = np.hypot(du, dv)
        nu, nv = du / np.maximum(dist, 1e-12), dv / np.maximum(dist, 1e-12)
        (au, av), (bu, bv) = ju
        width = np.abs(au * nu + av * nv) + np.abs(bu * nu + bv * nv)   # footprint extent along the radius
        black = np.clip(0.5 - (dist - radius) / np.maximum(width, 1e-12), 0.0, 1.0)
    return look.belt + (look.paper - look.belt) * paper - (look.paper - look.ink) * black


def _plate_window(camera: PinholeCamera, camera_from_plate: np.ndarray, spec: PatternSpec,
                  look: PlateLook) -> tuple[slice, slice]:
    """The image rows/columns the paper can cover (its projected outline, padded); the whole image if unsure."""
    full = (slice(0, camera.height), slice(0, camera.width))
    outline = plate_outline(spec, look)
    edges = np.concatenate([a + (b - a) * np.linspace(0, 1, 16)[:, None]
                            for a, b in zip(outline, np.roll(outline, -1, axis=0), strict=True)])
    pc = edges @ camera_from_plate[:3, :3].T + camera_from_plate[:3, 3]
    if np.any(pc[:, 2] <= 1e-3):
        return full
    uv = camera.project_raw(pc)
    if not np.all(np.isfinite(uv)):
        return full
    pad = 4
    x0, y0 = (np.floor(uv.min(axis=0)) - pad).astype(int)
    x1, y1 = (np.ceil(uv.max(axis=0)) + pad + 1).astype(int)
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, camera.width), min(y1, camera.height)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return full
    return slice(y0, y1), slice(x0, x1)


def render_plate_image(camera: PinholeCamera, camera_from_plate: np.ndarray, spec: PatternSpec,
                       look: PlateLook | None = None, lighting: PlateLighting | None = None,
                       rng: np.random.Generator | None = None) -> np.ndarray:
    """H x W x 3 uint8 RGB raw image of the plate (pose of the plate in this camera's raw optical frame)."""
    look = look or PlateLook()
    light = lighting or PlateLighting()
    T = np.asarray(camera_from_plate, dtype=float)
    H = np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]])   # plate (u, v, 1) -> normalised image (x, y, 1)
    Hinv = np.linalg.inv(H)
    hh, ww = camera.height, camera.width
    rows, cols = _plate_window(camera, T, spec, look)
    xy = pixel_rays(camera)[rows, cols]
    w = Hinv[2, 0] * xy[..., 0] + Hinv[2, 1] * xy[..., 1] + Hinv[2, 2]
    u = (Hinv[0, 0] * xy[..., 0] + Hinv[0, 1] * xy[..., 1] + Hinv[0, 2]) / w
    v = (Hinv[1, 0] * xy[..., 0] + Hinv[1, 1] * xy[..., 1] + Hinv[1, 2]) / w
    # A ray meets the plate in front of the camera where the depth s = 1 / w is positive (plate seen from its front).
    front = w > 0
    du_dx, du_dy = np.gradient(u, axis=1), np.gradient(u, axis=0)
    dv_dx, dv_dy = np.gradient(v, axis=1), np.gradient(v, axis=0)
    fu = np.abs(du_dx) + np.abs(du_dy) + 1e-12
    fv = np.abs(dv_dx) + np.abs(dv_dy) + 1e-12
    refl = np.full((hh, ww), look.belt)
    refl[rows, cols] = np.where(front, _reflectance(u, v, fu, fv, ((du_dx, dv_dx), (du_dy, dv_dy)), spec, look),
                                look.belt)
    hh, ww = camera.height, camera.width
    yy, xx = np.mgrid[0:hh, 0:ww]
    gx, gy = light.gradient
    illum = light.gain * (1.0 + gx * (xx / (ww - 1) - 0.5) + gy * (yy / (hh - 1) - 0.5))
    if light.vignetting:
        r2 = ((xx - ww / 2) ** 2 + (yy - hh / 2) ** 2) / ((ww / 2) ** 2 + (hh / 2) ** 2)
        illum = illum * (1.0 - light.vignetting * r2)
    img = (refl * illum).astype(np.float32)
    if light.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), light.blur_sigma_px)
    if light.noise_sigma > 0:
        gen = rng if rng is not None else np.random.default_rng(0)
        img = img + gen.normal(0.0, light.noise_sigma, img.shape).astype(np.float32)
    grey = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


def raw_camera_from_world(rig: StereoCameraModel, side: str) -> np.ndarray:
    """4 x 4 transform world -> the raw (unrectified) optical frame of one camera of `rig`.

    The rig's pose is of the rectified left frame; a raw frame differs from its
    rectified frame by the rectification rotation R (x_rect = R x_raw), and the
    right rectified frame sits the baseline along x from the left one.
    """
    rect_left_from_world = rig.left_optical_from_world
    cam = rig.left if side == "left" else rig.right
    shift = np.eye(4)
    if side == "right":
        shift[0, 3] = -rig.baseline
    raw_from_rect = np.eye(4)
    raw_from_rect[:3, :3] = cam.R.T
    return raw_from_rect @ shift @ rect_left_from_world


def render_plate_pair(rig: StereoCameraModel, world_from_plate: np.ndarray, spec: PatternSpec,
                      look: PlateLook | None = None, lighting: PlateLighting | None = None,
                      rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Raw left and right images of the plate at `world_from_plate`."""
    gen = rng if rng is not None else np.random.default_rng(0)
    out = []
    for side, cam in (("left", rig.left), ("right", rig.right)):
        T = raw_camera_from_world(rig, side) @ np.asarray(world_from_plate, dtype=float)
        out.append(render_plate_image(cam, T, spec, look, lighting, gen))
    return out[0], out[1]


def plate_points_image(rig: StereoCameraModel, world_from_plate: np.ndarray, spec: PatternSpec,
                       side: str) -> np.ndarray:
    """True raw pixel positions of the plate's points (pattern order) in one camera: the ground truth."""
    T = raw_camera_from_world(rig, side) @ np.asarray(world_from_plate, dtype=float)
    cam = rig.left if side == "left" else rig.right
    pts = spec.object_points() @ T[:3, :3].T + T[:3, 3]
    return cam.project_raw(pts)


def raw_rig(size: tuple[int, int], K1: np.ndarray, D1: np.ndarray, K2: np.ndarray, D2: np.ndarray, R: np.ndarray,
            T: np.ndarray, world_from_left_raw: np.ndarray) -> StereoCameraModel:
    """A rig from raw intrinsics, distortion and right-from-left extrinsics (x_right = R x_left + T).

    Rectified as stereo_calibrate rectifies (cv2.stereoRectify, zero disparity,
    alpha 0), so the model's pose is of the rectified left frame:
    world_from_rect = world_from_left_raw R1^T.
    """
    from grasp_fce_perception.stereo_calibration import rectify, stereo_model_from_raw

    K1, D1, K2, D2 = (np.asarray(a, dtype=float) for a in (K1, D1, K2, D2))
    R, T = np.asarray(R, dtype=float), np.asarray(T, dtype=float).reshape(3, 1)
    R1, R2, P1, P2 = rectify(size, K1, D1, K2, D2, R, T)
    raw_from_rect = np.eye(4)
    raw_from_rect[:3, :3] = R1.T
    return stereo_model_from_raw(size, K1, D1, K2, D2, R1, R2, P1, P2,
                                 np.asarray(world_from_left_raw, dtype=float) @ raw_from_rect)


def example_raw_rig(rng: np.random.Generator | None = None, size: tuple[int, int] = (1280, 960),
                    tilt_deg: float = 4.0) -> StereoCameraModel:
    """The project's rig (config/camera.yaml: 1280 x 960, fx 1108.5, B 90.2 mm, 0.80 m above the belt) as real
    cameras would be: lens distortion, unequal intrinsics, a small relative rotation, tilted over the belt.

    With `rng` every number is drawn around these values, so tests are not tuned to one rig.
    """
    def jit(value: float, spread: float) -> float:
        return value + (rng.uniform(-spread, spread) if rng is not None else 0.0)

    sx, sy = size[0] / 1280.0, size[1] / 960.0
    K1 = np.array([[jit(1108.5, 20) * sx, 0, jit(642.3, 12) * sx], [0, 0, jit(481.1, 12) * sy], [0, 0, 1]])
    K1[1, 1] = K1[0, 0] * sy / sx * jit(1.0, 0.002)
    K2 = np.array([[jit(1101.0, 20) * sx, 0, jit(636.9, 12) * sx], [0, 0, jit(485.2, 12) * sy], [0, 0, 1]])
    K2[1, 1] = K2[0, 0] * sy / sx * jit(1.0, 0.002)
    D1 = np.array([jit(-0.12, 0.04), jit(0.06, 0.02), jit(0.0008, 0.0005), jit(-0.0005, 0.0005), 0.0])
    D2 = np.array([jit(-0.10, 0.04), jit(0.045, 0.02), jit(-0.0004, 0.0005), jit(0.0006, 0.0005), 0.0])
    R = rotation_from_rpy(math.radians(jit(0.4, 0.5)), math.radians(jit(-0.6, 0.5)), math.radians(jit(0.3, 0.5)))
    T = np.array([-jit(0.0902, 0.01), jit(0.0008, 0.001), jit(-0.0012, 0.001)])
    tilt = math.radians(tilt_deg)
    direction = rng.uniform(0, 2 * math.pi) if rng is not None else 0.6
    world_from_left_raw = plate_pose((-0.045, 0.0, 0.80),
                                     (math.pi + tilt * math.cos(direction), tilt * math.sin(direction), 0.0))
    return raw_rig(size, K1, D1, K2, D2, R, T, world_from_left_raw)


def centred_plate_pose(spec: PatternSpec, centre_world: tuple[float, float, float],
                       rpy: tuple[float, float, float]) -> np.ndarray:
    """world_from_plate with the pattern's centre at `centre_world`."""
    pts = spec.object_points()
    offset = np.eye(4)
    offset[:3, 3] = -(pts.min(axis=0) + pts.max(axis=0)) / 2
    return plate_pose(centre_world, rpy) @ offset


def plate_outline(spec: PatternSpec, look: PlateLook | None = None) -> np.ndarray:
    """The four corners of the paper (plate frame, m)."""
    look = look or PlateLook()
    pts = spec.object_points()
    m = (look.margin + 1.0) * spec.spacing
    lo, hi = pts.min(axis=0) - m, pts.max(axis=0) + m
    return np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])


def plate_fits(rig: StereoCameraModel, world_from_plate: np.ndarray, outline: np.ndarray, border_px: float) -> bool:
    """True when the paper's outline lies in front of both cameras and `border_px` inside both images."""
    corners = outline @ world_from_plate[:3, :3].T + world_from_plate[:3, 3]
    for side, cam in (("left", rig.left), ("right", rig.right)):
        C = raw_camera_from_world(rig, side)
        pc = corners @ C[:3, :3].T + C[:3, 3]
        if np.any(pc[:, 2] <= 0.05):
            return False
        uv = cam.project_raw(pc)
        if (np.any(uv < border_px) or np.any(uv[:, 0] > rig.width - border_px)
                or np.any(uv[:, 1] > rig.height - border_px)):
            return False
    return True


def sample_plate_poses(rig: StereoCameraModel, spec: PatternSpec, count: int, rng: np.random.Generator,
                       max_tilt_deg: float = 40.0, height_range: tuple[float, float] = (0.08, 0.35),
                       look: PlateLook | None = None, border_px: float = 15.0) -> list[np.ndarray]:
    """Plate poses held over the belt (world z in `height_range`, m), tilted up to `max_tilt_deg` about a random
    axis and turned up to +-30 deg, spread over the view, each fully inside both images."""
    outline = plate_outline(spec, look)
    poses: list[np.ndarray] = []
    tries = 0
    while len(poses) < count:
        tries += 1
        if tries > 200 * count:
            raise RuntimeError(f"no plate pose fits both images after {tries} tries: plate too large for the view")
        z = rng.uniform(*height_range)
        half = (0.8 - z) * 0.5 * np.array([rig.width / rig.left.fx, rig.height / rig.left.fy])
        centre = (rng.uniform(-half[0], half[0]) * 0.8, rng.uniform(-half[1], half[1]) * 0.8, z)
        tilt = math.radians(rng.uniform(0.0, max_tilt_deg))
        axis = rng.uniform(0.0, 2 * math.pi)
        yaw = math.radians(rng.uniform(-30.0, 30.0))
        # roll pi: the printed side faces up, the plate's z axis points down (OpenCV's plate convention)
        rpy = (math.pi + tilt * math.cos(axis), tilt * math.sin(axis), yaw)
        T = centred_plate_pose(spec, centre, rpy)
        ok = plate_fits(rig, T, outline, border_px)
        if ok:
            poses.append(T)
    return poses


@dataclass
class CalibrationSession:
    """What a user records: plate views held over the belt, and views of the plate lying on it."""

    rig: StereoCameraModel
    spec: PatternSpec
    views: list[tuple[str, np.ndarray, np.ndarray]]
    view_poses: list[np.ndarray]
    belt_views: list[tuple[str, np.ndarray, np.ndarray]]
    belt_poses: list[np.ndarray]


def render_calibration_session(rig: StereoCameraModel, spec: PatternSpec, n_views: int, n_belt: int,
                               rng: np.random.Generator, lighting: PlateLighting | None = None,
                               look: PlateLook | None = None, max_tilt_deg: float = 40.0) -> CalibrationSession:
    """Rendered views of one plate: `n_views` at random poses, `n_belt` lying flat on the belt (z = 0)."""
    poses = sample_plate_poses(rig, spec, n_views, rng, max_tilt_deg=max_tilt_deg, look=look)
    views = [(f"view{i:02d}", *render_plate_pair(rig, T, spec, look, lighting, rng)) for i, T in enumerate(poses)]
    outline = plate_outline(spec, look)
    belt_poses: list[np.ndarray] = []
    for _ in range(200 * max(n_belt, 1)):
        if len(belt_poses) == n_belt:
            break
        T = centred_plate_pose(spec, (rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.15), 0.0),
                               (math.pi, 0.0, rng.uniform(-0.6, 0.6)))
        if plate_fits(rig, T, outline, 15.0):
            belt_poses.append(T)
    if len(belt_poses) < n_belt:
        raise RuntimeError("the plate does not fit the view lying on the belt")
    belt = [(f"belt{i:02d}", *render_plate_pair(rig, T, spec, look, lighting, rng)) for i, T in enumerate(belt_poses)]
    return CalibrationSession(rig, spec, views, poses, belt, belt_poses)


def true_extrinsics(rig: StereoCameraModel) -> tuple[np.ndarray, np.ndarray]:
    """R, T with x_right = R x_left + T between the raw optical frames (what stereoCalibrate estimates)."""
    M = raw_camera_from_world(rig, "right") @ np.linalg.inv(raw_camera_from_world(rig, "left"))
    return M[:3, :3].copy(), M[:3, 3].copy()


def true_belt_in_left_raw(rig: StereoCameraModel) -> tuple[np.ndarray, float]:
    """The belt (world z = 0) in the raw left frame: unit normal towards the camera and the camera's height."""
    C = raw_camera_from_world(rig, "left")
    n = C[:3, :3] @ np.array([0.0, 0.0, 1.0])
    return n, -float(n @ C[:3, 3])


def disc_centroids_image(rig: StereoCameraModel, world_from_plate: np.ndarray, spec: PatternSpec, side: str,
                         look: PlateLook | None = None, samples: int = 256) -> np.ndarray:
    """Area centroids (raw pixels) of the circles' images: what a centroid detector finds.

    A projected circle's centroid is not the projection of its centre (the
    perspective bias of circle targets); the difference to `plate_points_image`
    is that bias, and this is the truth for the detector alone.
    """
    look = look or PlateLook()
    nn = spec.spacing if spec.kind == "circles" else spec.spacing * math.sqrt(2.0)
    radius = 0.5 * (look.circle_diameter if look.circle_diameter is not None else 0.5 * nn)
    T = raw_camera_from_world(rig, side) @ np.asarray(world_from_plate, dtype=float)
    cam = rig.left if side == "left" else rig.right
    a = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
    ring = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.zeros(samples)])
    out = []
    for c in spec.object_points():
        uv = cam.project_raw((ring + c) @ T[:3, :3].T + T[:3, 3])
        x, y = uv[:, 0], uv[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        cross = x * yn - xn * y
        area = cross.sum() / 2
        out.append([((x + xn) * cross).sum() / (6 * area), ((y + yn) * cross).sum() / (6 * area)])
    return np.array(out)

"""Calibration plates (circle grids, chessboard): their geometry and their sub-pixel detection in one image.

Why one module: the detector, the object points and the grid's symmetries must
agree on one point order, or a pair is calibrated with mismatched points. The
order is OpenCV's: row by row, `cols` points per row; point (r, c) of a
symmetric grid or chessboard lies at (c * s, r * s, 0) on the plate, point
(r, c) of an asymmetric circle grid at ((2c + r % 2) * s, r * s, 0), so `s`
(--spacing) is the row pitch and half the centre distance within a row, as in
OpenCV's calibration sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

PATTERNS = ("chessboard", "circles", "acircles")


class PatternError(ValueError):
    """A pattern description that cannot be used (names the part that is wrong)."""


@dataclass(frozen=True)
class PatternSpec:
    """A plate: kind, inner points per row (cols) and rows, spacing (m)."""

    kind: str
    cols: int
    rows: int
    spacing: float

    def __post_init__(self) -> None:
        if self.kind not in PATTERNS:
            raise PatternError(f"pattern {self.kind!r}: expected one of {', '.join(PATTERNS)}")
        if self.cols < 2 or self.rows < 2:
            raise PatternError(f"grid {self.cols}x{self.rows}: needs at least 2 points in each direction")
        if self.cols * self.rows < 6:
            raise PatternError(f"grid {self.cols}x{self.rows}: fewer than 6 points cannot give a camera pose")
        if not (self.spacing > 0 and np.isfinite(self.spacing)):
            raise PatternError(f"spacing {self.spacing}: must be a positive length in metres")

    @property
    def size(self) -> tuple[int, int]:
        return self.cols, self.rows

    @property
    def count(self) -> int:
        return self.cols * self.rows

    def object_points(self) -> np.ndarray:
        """N x 3 plate coordinates (m) in detection order, z = 0."""
        r, c = np.divmod(np.arange(self.count), self.cols)
        x = (2 * c + r % 2) * self.spacing if self.kind == "acircles" else c * self.spacing
        return np.column_stack([x, r * self.spacing, np.zeros(self.count)]).astype(np.float64)

    def symmetries(self) -> list[np.ndarray]:
        """Index permutations (identity first) under which the plate's points map onto themselves.

        Every rotation or reflection of the plane that keeps the point set is a
        rigid motion of the plate in space (a reflection is a half turn about an
        in-plane axis), so a detector may return any of these orders; which one
        it chose cannot be told from one image, only by comparing the two
        images of a pair.
        """
        pts = self.object_points()[:, :2]
        centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
        q = pts - centre
        tol = 1e-6 * self.spacing
        perms = []
        for swap in (False, True):
            for sx in (1.0, -1.0):
                for sy in (1.0, -1.0):
                    m = (q[:, ::-1] if swap else q) * (sx, sy)
                    d = np.linalg.norm(m[:, None, :] - q[None, :, :], axis=2)
                    perm = d.argmin(axis=1)
                    if np.all(d[np.arange(len(q)), perm] < tol) and len(set(perm.tolist())) == len(q):
                        perms.append(perm)
        return perms


def parse_grid(text: str) -> tuple[int, int]:
    """'8x5' -> (8, 5); PatternError naming the text otherwise."""
    parts = text.lower().replace("*", "x").split("x")
    try:
        cols, rows = (int(p) for p in parts)
    except ValueError:
        raise PatternError(f"--grid {text!r}: expected COLSxROWS inner points, e.g. 8x5") from None
    return cols, rows


def to_gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] in (3, 4):
        return cv2.cvtColor(image[:, :, :3], cv2.COLOR_RGB2GRAY)
    raise PatternError(f"image of shape {image.shape}: expected grey or RGB")


def _blob_detector(image_shape: tuple[int, ...]) -> cv2.SimpleBlobDetector:
    p = cv2.SimpleBlobDetector_Params()
    p.minArea = 8.0  # small circles far away (the article's 3.5 mm circles at 0.8 m are ~5 px wide)
    p.maxArea = 0.05 * image_shape[0] * image_shape[1]
    p.minDistBetweenBlobs = 3.0
    p.filterByConvexity = True
    p.minConvexity = 0.8
    p.filterByInertia = True
    p.minInertiaRatio = 0.1
    return cv2.SimpleBlobDetector_create(p)


def _refine_circle_centres(gray: np.ndarray, centres: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Dark-blob centroids weighted by darkness, in a window half the distance to the nearest neighbour.

    The blob detector's centres come from thresholded contours (a few tenths
    of a pixel off); the darkness-weighted centroid of a blurred disc is its
    area centroid to a few hundredths of a pixel.
    """
    img = gray.astype(np.float32)
    pts = centres.astype(np.float64).copy()
    d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    radius = np.maximum(0.5 * d.min(axis=1), 2.0)
    H, W = img.shape
    for _ in range(iterations):
        for i, (u, v) in enumerate(pts):
            r = radius[i]
            x0, x1 = int(np.floor(u - r)), int(np.ceil(u + r)) + 1
            y0, y1 = int(np.floor(v - r)), int(np.ceil(v + r)) + 1
            if x0 < 0 or y0 < 0 or x1 > W or y1 > H:
                continue
            win = img[y0:y1, x0:x1]
            yy, xx = np.mgrid[y0:y1, x0:x1]
            inside = (xx - u) ** 2 + (yy - v) ** 2 <= r * r
            vals = win[inside]
            bg, fg = np.percentile(vals, 90), np.percentile(vals, 2)
            if bg - fg < 10:
                continue
            w = np.clip((bg - vals) / (bg - fg), 0.0, 1.0)
            w[w < 0.1] = 0.0
            s = w.sum()
            if s <= 0:
                continue
            pts[i] = (float((xx[inside] * w).sum() / s), float((yy[inside] * w).sum() / s))
    return pts


def _find_chessboard(gray: np.ndarray, spec: PatternSpec) -> np.ndarray | None:
    """Corners to about a pixel, found on a half-size image when the image is large (4x faster; the full
    image's cornerSubPix restores the precision)."""
    scale = 2 if min(gray.shape) >= 700 else 1
    small = cv2.resize(gray, (gray.shape[1] // scale, gray.shape[0] // scale), interpolation=cv2.INTER_AREA) \
        if scale > 1 else gray
    flags = cv2.CALIB_CB_NORMALIZE_IMAGE
    for extra in (0, cv2.CALIB_CB_EXHAUSTIVE):  # the exhaustive search is much slower: only when needed
        found, corners = cv2.findChessboardCornersSB(small, spec.size, flags=flags | extra)
        if found and corners is not None and len(corners) == spec.count:
            # pixel centres: full = scale * (small + 0.5) - 0.5
            return corners.reshape(-1, 2).astype(np.float64) * scale + 0.5 * (scale - 1)
    return None


def detect_pattern(image: np.ndarray, spec: PatternSpec) -> np.ndarray | None:
    """N x 2 sub-pixel image points in `spec` order, or None if the full grid is not found."""
    gray = to_gray(image)
    if spec.kind == "chessboard":
        pts = _find_chessboard(gray, spec)
        if pts is None or not grid_is_regular(pts, spec):
            return None
        # cornerSubPix on the full image, on a window a quarter of the square size (at most 11 px).
        d = np.linalg.norm(np.diff(pts.reshape(spec.rows, spec.cols, 2), axis=1), axis=2).min()
        win = int(max(2, min(11, 0.25 * d)))
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
        refined = cv2.cornerSubPix(gray, pts.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1), crit)
        return refined.reshape(-1, 2).astype(np.float64)
    flags = cv2.CALIB_CB_SYMMETRIC_GRID if spec.kind == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
    for extra in (0, cv2.CALIB_CB_CLUSTERING):
        found, centres = cv2.findCirclesGrid(gray, spec.size, flags=flags | extra,
                                             blobDetector=_blob_detector(gray.shape))
        if found and centres is not None and len(centres) == spec.count:
            pts = centres.reshape(-1, 2).astype(np.float64)
            if grid_is_regular(pts, spec):
                return _refine_circle_centres(gray, pts)
    return None


def grid_is_regular(points: np.ndarray, spec: PatternSpec, tolerance: float = 0.3) -> bool:
    """False when the detector put some points into the wrong row or column.

    Along a row (and down a column) of a plate seen through a lens the points
    move smoothly: the second difference p[k-1] - 2 p[k] + p[k+1] stays a small
    fraction of the spacing. One point in a wrong place makes it about a full
    spacing (OpenCV's circle-grid ordering does this on some turned grids).
    """
    g = points.reshape(spec.rows, spec.cols, 2)
    step = 2 if spec.kind == "acircles" else 1     # same-column points of an asymmetric grid are two rows apart
    checks = []
    if spec.cols >= 3:
        d1 = np.linalg.norm(np.diff(g, axis=1), axis=2)
        d2 = np.linalg.norm(g[:, :-2] - 2 * g[:, 1:-1] + g[:, 2:], axis=2)
        checks.append(d2 / np.maximum(np.minimum(d1[:, :-1], d1[:, 1:]), 1e-9))
    if spec.rows >= 2 * step + 1:
        a, b, c = g[:-2 * step], g[step:-step], g[2 * step:]
        d1 = np.minimum(np.linalg.norm(b - a, axis=2), np.linalg.norm(c - b, axis=2))
        checks.append(np.linalg.norm(a - 2 * b + c, axis=2) / np.maximum(d1, 1e-9))
    return all(float(np.max(ch)) < tolerance for ch in checks)


def grid_axes(points: np.ndarray, spec: PatternSpec) -> tuple[np.ndarray, np.ndarray]:
    """Mean image direction of the grid's rows (along cols) and columns (along rows), unit vectors."""
    g = points.reshape(spec.rows, spec.cols, 2)
    along_row = (g[:, -1] - g[:, 0]).sum(axis=0)
    along_col = (g[-1, :] - g[0, :]).sum(axis=0)
    return along_row / np.linalg.norm(along_row), along_col / np.linalg.norm(along_col)


def match_order(reference: np.ndarray, other: np.ndarray, spec: PatternSpec) -> tuple[np.ndarray, bool]:
    """`other` reordered (one of the plate's symmetries) so that its grid runs the same way as `reference`'s.

    The two cameras of a stereo rig look the same way (relative roll well below
    45 deg), so the grid's row and column directions agree between the two
    images only in the right order; a 180 deg reversed order has both axes
    pointing the opposite way. Returns the reordered points and whether the
    order was changed.
    """
    ref_row, ref_col = grid_axes(reference, spec)
    best, best_score = 0, -np.inf
    perms = spec.symmetries()
    for k, perm in enumerate(perms):
        row, col = grid_axes(other[perm], spec)
        score = float(row @ ref_row + col @ ref_col)
        if score > best_score:
            best, best_score = k, score
    return other[perms[best]].copy(), best != 0

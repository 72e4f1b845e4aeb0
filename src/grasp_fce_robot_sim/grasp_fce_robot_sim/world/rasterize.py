"""Vectorised ray casting of ellipsoids and capsules into a z-buffer (numpy only).

Why: a 1280 x 960 stereo pair of ~1000 oval berries must render well under a
second in Python. Each primitive's screen bounding box is cut, row by row, to
the span its silhouette can cover (the chord of an ellipsoid's outline, the
stadium of a capsule) and expanded into one flat array of (primitive, pixel)
samples; the exact ray-primitive intersection is solved for all samples at
once (in cache-sized blocks) and the nearest hit per pixel wins
(`np.minimum.at`). Rays are those of a rectified pinhole camera in the LEFT
optical frame with the camera centre at (cx_world, 0, 0): direction
d = ((u - cx)/fx, (v - cy)/fy, 1), so the ray parameter t is the depth Z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_BLOCK = 32768  # samples per block of the per-sample intersection maths (~130 kB per float32 array)

__all__ = ["Hits", "PinholeRays", "box_rows", "capsule_hits", "ellipsoid_hits", "expand_boxes", "expand_rows",
           "resolve_zbuffer"]


@dataclass(frozen=True)
class PinholeRays:
    """The rays of one rectified camera: intrinsics and centre (left optical frame)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    origin_x: float  # camera centre = (origin_x, 0, 0) in the left optical frame

    def project(self, pts: np.ndarray) -> np.ndarray:
        z = pts[:, 2]
        return np.column_stack(
            [self.fx * (pts[:, 0] - self.origin_x) / z + self.cx, self.fy * pts[:, 1] / z + self.cy]
        )

    def directions(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (u - self.cx) / self.fx, (v - self.cy) / self.fy


@dataclass
class Hits:
    """Ray hits: flat pixel index, depth Z, primitive index (within its kind)."""

    pix: np.ndarray
    t: np.ndarray
    prim: np.ndarray


def box_rows(
    u0: np.ndarray, u1: np.ndarray, v0: np.ndarray, v1: np.ndarray, width: int, height: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rows of integer boxes [u0,u1] x [v0,v1] (clipped): (prim, v, u_first, u_last) per row, int32."""
    u0 = np.clip(u0, 0, width - 1).astype(np.int32)
    u1 = np.clip(u1, 0, width - 1).astype(np.int32)
    v0 = np.clip(v0, 0, height - 1).astype(np.int32)
    v1 = np.clip(v1, 0, height - 1).astype(np.int32)
    h = np.maximum(v1 - v0 + 1, 0)
    h[u1 < u0] = 0
    n_rows = int(h.sum())
    row_prim = np.repeat(np.arange(len(h), dtype=np.int32), h)
    row_start = (np.cumsum(h) - h).astype(np.int32)
    row_v = v0[row_prim] + (np.arange(n_rows, dtype=np.int32) - row_start[row_prim])
    return row_prim, row_v, u0[row_prim], u1[row_prim]


def expand_rows(
    row_prim: np.ndarray, row_v: np.ndarray, row_u0: np.ndarray, row_u1: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pixels of row spans [row_u0, row_u1] (empty where u1 < u0): (prim, u, v) flat int32 arrays."""
    row_w = np.maximum(row_u1 - row_u0 + 1, 0).astype(np.int32)
    total = int(row_w.sum())
    if total == 0:
        e = np.zeros(0, dtype=np.int32)
        return e, e, e
    px_row = np.repeat(np.arange(len(row_w), dtype=np.int32), row_w)
    # u = u0 of the row + position within the row, without integer division per sample.
    offset = row_u0.astype(np.int32) - (np.cumsum(row_w) - row_w).astype(np.int32)
    u = offset[px_row] + np.arange(total, dtype=np.int32)
    return row_prim[px_row], u, row_v[px_row]


def expand_boxes(
    u0: np.ndarray, u1: np.ndarray, v0: np.ndarray, v1: np.ndarray, width: int, height: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pixels inside integer boxes [u0,u1] x [v0,v1] (clipped): (prim, u, v) flat int32 arrays."""
    return expand_rows(*box_rows(u0, u1, v0, v1, width, height))


def _boxes_from_spheres(cam: PinholeRays, centres: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, ...]:
    uv = cam.project(centres)
    z = np.maximum(centres[:, 2] - radii, 1e-3)
    hu = cam.fx * radii / z + 1.5
    hv = cam.fy * radii / z + 1.5
    return (np.floor(uv[:, 0] - hu), np.ceil(uv[:, 0] + hu), np.floor(uv[:, 1] - hv), np.ceil(uv[:, 1] + hv))


def _ellipse_spans(cam: PinholeRays, table: np.ndarray, row_prim: np.ndarray, row_v: np.ndarray,
                   row_u0: np.ndarray, row_u1: np.ndarray) -> tuple[np.ndarray, ...]:
    """Narrow each box row to the pixels whose ray can meet the ellipsoid (its silhouette's chord).

    Why: the silhouette fills ~60 % of its box; testing only the chord halves the
    per-sample work. Along a row (fixed yn) the discriminant is a quadratic in xn,
    alpha xn^2 + beta xn + gamma, positive on one interval; it is widened by a
    float32 error tolerance (1e-5 of the terms) and rounded outwards, so every
    sample the per-pixel test would accept is kept (the hits are the same as over the box).
    """
    q = table.astype(np.float64)[row_prim]
    yn = (row_v - cam.cy) / cam.fy
    a1 = q[:, 3] * yn + q[:, 4]
    a0 = q[:, 1] * yn * yn + q[:, 2] + q[:, 5] * yn
    b0 = q[:, 7] * yn + q[:, 8]
    c9 = q[:, 9]
    alpha = q[:, 6] ** 2 - q[:, 0] * c9
    beta = 2.0 * q[:, 6] * b0 - a1 * c9
    gamma = b0 * b0 - a0 * c9
    bounded = alpha < -1e-300
    neg = np.where(bounded, alpha, -1.0)
    xv = -beta / (2.0 * neg)
    max_disc = gamma - beta * beta / (4.0 * neg)
    bv = q[:, 6] * xv + b0
    av = q[:, 0] * xv * xv + a1 * xv + a0
    tol = 1e-5 * (bv * bv + np.abs(av * c9))
    half = np.sqrt(np.maximum(max_disc + tol, 0.0) / -neg)
    lo = np.floor(cam.cx + cam.fx * (xv - half))
    hi = np.ceil(cam.cx + cam.fx * (xv + half))
    empty = bounded & (max_disc + tol <= 0.0)
    u0 = np.where(bounded, np.maximum(row_u0, np.clip(lo, -1, cam.width)), row_u0).astype(np.int32)
    u1 = np.where(bounded, np.minimum(row_u1, np.clip(hi, -1, cam.width)), row_u1).astype(np.int32)
    u1[empty] = u0[empty] - 1
    return row_prim, row_v, u0, u1


def ellipsoid_hits(
    cam: PinholeRays, centres: np.ndarray, inv_shape: np.ndarray, bound_radii: np.ndarray
) -> Hits:
    """First intersections of the camera rays with ellipsoids.

    An ellipsoid is {p : |M (p - c)| <= 1}, M = diag(1/semi) R^T (`inv_shape`,
    P x 3 x 3). Along d (z = 1) from o: |o' + t d'|^2 = 1 with o' = M (o - c),
    d' = M d, i.e. a t^2 + 2 b t + (|o'|^2 - 1) = 0, a = d^T Q d, b = (M^T o') . d.
    """
    P = len(centres)
    if P == 0:
        e = np.zeros(0, dtype=np.int64)
        return Hits(e, np.zeros(0), e)
    visible = centres[:, 2] > bound_radii + 1e-3
    idx_vis = np.nonzero(visible)[0]
    c = centres[idx_vis]
    M = inv_shape[idx_vis]
    o = np.array([cam.origin_x, 0.0, 0.0])
    Q = np.einsum("pki,pkj->pij", M, M)
    oc = np.einsum("pij,pj->pi", M, o[None, :] - c)
    w = np.einsum("pki,pk->pi", M, oc)
    cc = (oc**2).sum(axis=1) - 1.0
    # Tight screen box: the ellipsoid's axis-aligned half extents are the row norms of M^-1.
    half = np.linalg.norm(np.linalg.inv(M), axis=2)
    zc = np.maximum(c[:, 2] - half[:, 2], 1e-3)
    uv = cam.project(c)
    du = cam.fx * (half[:, 0] + np.abs(c[:, 0] - cam.origin_x) * half[:, 2] / zc) / zc + 1.5
    dv = cam.fy * (half[:, 1] + np.abs(c[:, 1]) * half[:, 2] / zc) / zc + 1.5
    rows = box_rows(np.floor(uv[:, 0] - du), np.ceil(uv[:, 0] + du), np.floor(uv[:, 1] - dv),
                    np.ceil(uv[:, 1] + dv), cam.width, cam.height)
    f32 = np.float32
    table = np.column_stack([Q[:, 0, 0], Q[:, 1, 1], Q[:, 2, 2], 2 * Q[:, 0, 1], 2 * Q[:, 0, 2], 2 * Q[:, 1, 2],
                             w, cc]).astype(f32)
    prim, u, v = expand_rows(*_ellipse_spans(cam, table, *rows))
    cols = np.ascontiguousarray(table.T)
    sels, ts = [], []
    for s0 in range(0, len(prim), _BLOCK):  # blocks that stay in the CPU cache
        pb, ub, vb = prim[s0 : s0 + _BLOCK], u[s0 : s0 + _BLOCK], v[s0 : s0 + _BLOCK]
        xn = ((ub.astype(f32) - f32(cam.cx)) * f32(1.0 / cam.fx))
        yn = ((vb.astype(f32) - f32(cam.cy)) * f32(1.0 / cam.fy))
        q = [cols[k].take(pb) for k in range(10)]
        a = q[0] * xn * xn + q[1] * yn * yn + q[2] + q[3] * xn * yn + q[4] * xn + q[5] * yn
        b = q[6] * xn + q[7] * yn + q[8]
        disc = b * b - a * q[9]
        ok = np.nonzero(disc > 0.0)[0]
        t = (-b[ok] - np.sqrt(disc[ok])) / a[ok]
        keep = t > 1e-3
        sels.append(ok[keep] + s0)
        ts.append(t[keep])
    sel = np.concatenate(sels) if sels else np.zeros(0, np.int64)
    t = np.concatenate(ts) if ts else np.zeros(0, f32)
    pix = v[sel] * cam.width + u[sel]
    return Hits(pix, t.astype(np.float64), idx_vis[prim[sel]])


def _stadium_spans(uv0: np.ndarray, uv1: np.ndarray, pr: np.ndarray, row_prim: np.ndarray, row_v: np.ndarray,
                   row_u0: np.ndarray, row_u1: np.ndarray) -> tuple[np.ndarray, ...]:
    """Narrow each box row of a capsule to its projected stadium (segment uv0-uv1 swept by a disc).

    Why: a thin oblique stem fills a few % of its box. The stadium's radius is
    the box margin `pr` (projected radius at the nearest depth + 1.5 px), so
    it holds every pixel the box test could hit; a pixel more each side.
    """
    p0, p1 = uv0[row_prim], uv1[row_prim]
    rad = pr[row_prim]
    dy = p1[:, 1] - p0[:, 1]
    flat = np.abs(dy) < 1e-9
    sdy = np.where(flat, 1.0, dy)
    sa = (row_v - rad - p0[:, 1]) / sdy
    sb = (row_v + rad - p0[:, 1]) / sdy
    s0 = np.where(flat, 0.0, np.clip(np.minimum(sa, sb), 0.0, 1.0))
    s1 = np.where(flat, 1.0, np.clip(np.maximum(sa, sb), 0.0, 1.0))
    xa = p0[:, 0] + s0 * (p1[:, 0] - p0[:, 0])
    xb = p0[:, 0] + s1 * (p1[:, 0] - p0[:, 0])
    lo = np.floor(np.minimum(xa, xb) - rad) - 1.0
    hi = np.ceil(np.maximum(xa, xb) + rad) + 1.0
    u0 = np.maximum(row_u0, np.clip(lo, -1, 1 << 30)).astype(np.int32)
    u1 = np.minimum(row_u1, np.clip(hi, -1, 1 << 30)).astype(np.int32)
    return row_prim, row_v, u0, u1


def capsule_hits(cam: PinholeRays, p0: np.ndarray, p1: np.ndarray, radii: np.ndarray) -> Hits:
    """Intersections with capsules (segment p0-p1 swept by a sphere of `radii`).

    Closest approach of each ray to the segment; a hit where it passes within
    the radius, depth stepped back by sqrt(r^2 - dist^2) along the ray. Exact
    for rays perpendicular to the axis, close enough for thin stems.
    """
    P = len(p0)
    if P == 0:
        e = np.zeros(0, dtype=np.int64)
        return Hits(e, np.zeros(0), e)
    ok_z = (np.minimum(p0[:, 2], p1[:, 2]) > radii + 1e-3)
    idx = np.nonzero(ok_z)[0]
    a0, a1, r = p0[idx], p1[idx], radii[idx]
    uv0, uv1 = cam.project(a0), cam.project(a1)
    zmin = np.minimum(a0[:, 2], a1[:, 2]) - r
    pr = cam.fx * r / zmin + 1.5
    u0 = np.floor(np.minimum(uv0[:, 0], uv1[:, 0]) - pr)
    u1 = np.ceil(np.maximum(uv0[:, 0], uv1[:, 0]) + pr)
    v0 = np.floor(np.minimum(uv0[:, 1], uv1[:, 1]) - pr)
    v1 = np.ceil(np.maximum(uv0[:, 1], uv1[:, 1]) + pr)
    rows = box_rows(u0, u1, v0, v1, cam.width, cam.height)
    prim, u, v = expand_rows(*_stadium_spans(uv0, uv1, pr, *rows))
    f32 = np.float32
    e = (a1 - a0).astype(f32)
    w0 = (np.array([cam.origin_x, 0.0, 0.0])[None, :] - a0).astype(f32)
    pex, pey, pez = (np.ascontiguousarray(e[:, k]) for k in range(3))
    pwx, pwy, pwz = (np.ascontiguousarray(w0[:, k]) for k in range(3))
    # Per-capsule terms (the same float32 operations as per sample, done once per capsule).
    pC = np.maximum(pex * pex + pey * pey + pez * pez, f32(1e-12))
    pE = pex * pwx + pey * pwy + pez * pwz
    prr = r.astype(f32) ** 2
    sels, ts = [], []
    for s0 in range(0, len(prim), _BLOCK):  # blocks that stay in the CPU cache
        pb, ub, vb = prim[s0 : s0 + _BLOCK], u[s0 : s0 + _BLOCK], v[s0 : s0 + _BLOCK]
        xn = ((ub.astype(f32) - f32(cam.cx)) * f32(1.0 / cam.fx))
        yn = ((vb.astype(f32) - f32(cam.cy)) * f32(1.0 / cam.fy))
        ex, ey, ez, wx, wy, wz = (c.take(pb) for c in (pex, pey, pez, pwx, pwy, pwz))
        A = xn * xn + yn * yn + f32(1.0)
        B = xn * ex + yn * ey + ez
        C = pC.take(pb)
        D = xn * wx + yn * wy + wz
        E = pE.take(pb)
        denom = A * C - B * B
        good = denom > f32(1e-12)
        sp = np.where(good, (A * E - B * D) / np.where(good, denom, f32(1.0)), f32(0.0))
        sp = np.clip(sp, f32(0.0), f32(1.0))
        t = (B * sp - D) / A
        cx_ = wx + t * xn - sp * ex
        cy_ = wy + t * yn - sp * ey
        cz_ = wz + t - sp * ez
        dist2 = cx_ * cx_ + cy_ * cy_ + cz_ * cz_
        rr = prr.take(pb)
        hit = np.nonzero(dist2 < rr)[0]
        t_hit = t[hit] - np.sqrt((rr[hit] - dist2[hit]) / A[hit])
        keep = t_hit > 1e-3
        sels.append(hit[keep] + s0)
        ts.append(t_hit[keep])
    sel = np.concatenate(sels) if sels else np.zeros(0, np.int64)
    t_all = np.concatenate(ts) if ts else np.zeros(0, f32)
    pix = v[sel] * cam.width + u[sel]
    return Hits(pix, t_all.astype(np.float64), idx[prim[sel]])


def resolve_zbuffer(n_pixels: int, hits: list[Hits]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hit per pixel over several kinds of primitives.

    Returns, for every pixel, (depth (inf where nothing), kind (index into
    `hits`, -1 none), primitive index within its kind).
    """
    depth = np.full(n_pixels, np.inf)
    for h in hits:
        if len(h.pix):
            np.minimum.at(depth, h.pix, h.t)
    kind = np.full(n_pixels, -1, dtype=np.int32)
    prim = np.full(n_pixels, -1, dtype=np.int64)
    for k, h in enumerate(hits):
        if not len(h.pix):
            continue
        win = h.t <= depth[h.pix]
        kind[h.pix[win]] = k
        prim[h.pix[win]] = h.prim[win]
    return depth, kind, prim

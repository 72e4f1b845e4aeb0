"""Materials, light, belt texture, shadows and the sensor: how the world looks.

Why separate: the rasteriser finds what each pixel sees; this module decides
its colour. One directional lamp (with a gentle fall-off across the field)
gives shading, shadows and the specular highlights the article segments in
the HSV S channel (over-exposed berry tops clip to white, i.e. low S). The
belt's texture is fixed to the belt (world x, y), so both cameras see the
same texture and stereo matching has something to match on the belt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import cv2
import numpy as np

__all__ = [
    "BELT_COLOURS",
    "NOISE_POOL_SLACK",
    "BeltTexture",
    "LightSetup",
    "ShadowMap",
    "draw_noise_offset",
    "linear_to_srgb8",
    "noisy_srgb8",
    "sensor_noise",
    "srgb8_to_linear",
]


def srgb8_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


_SRGB_LUT_SIZE = 8192
_SRGB_LUT = None


def linear_to_srgb8(lin: np.ndarray) -> np.ndarray:
    """Linear radiance (1.0 = white) -> 8-bit sRGB, clipping highlights like a real sensor (LUT)."""
    global _SRGB_LUT
    if _SRGB_LUT is None:
        x = (np.arange(_SRGB_LUT_SIZE + 1) / _SRGB_LUT_SIZE) ** 2  # dense near black
        s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
        _SRGB_LUT = np.clip(s * 255.0 + 0.5, 0, 255).astype(np.uint8)
    x = np.clip(lin, 0.0, 1.0, dtype=np.float32)
    np.sqrt(x, out=x)
    x *= np.float32(_SRGB_LUT_SIZE)
    x += np.float32(0.5)
    return _SRGB_LUT[x.astype(np.uint16)]


@dataclass
class LightSetup:
    """One directional lamp plus ambient light (world frame)."""

    direction: np.ndarray  # unit vector from the scene towards the lamp
    intensity: float = 1.0
    ambient: float = 0.22
    colour: np.ndarray = None  # linear RGB gain of the lamp
    falloff: float = 0.25  # relative darkening at 0.5 m from the lamp's centre on the belt
    centre_xy: tuple[float, float] = (0.05, 0.03)

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=float)
        self.direction = d / np.linalg.norm(d)
        if self.colour is None:
            self.colour = np.array([1.0, 0.98, 0.94])

    @classmethod
    def from_angles(cls, azimuth_deg: float, elevation_deg: float, **kw: float) -> LightSetup:
        az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
        return cls(np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]), **kw)

    def irradiance_scale(self, xy: np.ndarray) -> np.ndarray:
        r2 = ((xy[..., 0] - self.centre_xy[0]) ** 2 + (xy[..., 1] - self.centre_xy[1]) ** 2) / 0.25
        return self.intensity * (1.0 - self.falloff * np.clip(r2, 0.0, 2.0))


class ShadowMap:
    """Orthographic depth map seen from the lamp; casters are spheres (berries, stem samples)."""

    def __init__(self, light_dir: np.ndarray, centres: np.ndarray, radii: np.ndarray, resolution: float = 0.001):
        L = np.asarray(light_dir, dtype=float)
        L = L / np.linalg.norm(L)
        helper = np.array([0.0, 1.0, 0.0]) if abs(L[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        e1 = np.cross(helper, L)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(L, e1)
        self.basis = np.stack([e1, e2, L])
        self.res = float(resolution)
        if len(centres) == 0:
            self.map = np.full((1, 1), -np.inf)
            self.origin = np.zeros(2)
            self._map32 = np.full((1, 1), -3.0e38, np.float32)
            return
        lc = centres @ self.basis.T
        lo = lc[:, :2].min(axis=0) - radii.max() - 0.01
        hi = lc[:, :2].max(axis=0) + radii.max() + 0.01
        self.origin = lo
        shape = np.ceil((hi - lo) / self.res).astype(int) + 1
        self.map = np.full((shape[1], shape[0]), -np.inf)
        cu = (lc[:, 0] - lo[0]) / self.res
        cv = (lc[:, 1] - lo[1]) / self.res
        rp = radii / self.res
        from grasp_fce_robot_sim.world.rasterize import box_rows, expand_rows

        # Each box row cut to the disc's chord (+1 texel): the same texels pass the test below.
        row_prim, row_v, row_u0, row_u1 = box_rows(np.floor(cu - rp), np.ceil(cu + rp), np.floor(cv - rp),
                                                   np.ceil(cv + rp), shape[0], shape[1])
        dv_row = (row_v - cv[row_prim]) * self.res
        chord2 = radii[row_prim] ** 2 - dv_row * dv_row
        half = np.sqrt(np.maximum(chord2, 0.0)) / self.res
        c_row = cu[row_prim]
        u0 = np.maximum(row_u0, np.floor(c_row - half) - 1).astype(np.int32)
        u1 = np.minimum(row_u1, np.ceil(c_row + half) + 1).astype(np.int32)
        u1[chord2 <= 0.0] = -1
        prim, u, v = expand_rows(row_prim, row_v, u0, u1)
        du = (u - cu[prim]) * self.res
        dv = (v - cv[prim]) * self.res
        rho2 = du * du + dv * dv
        inside = rho2 < radii[prim] ** 2
        h = lc[prim[inside], 2] + np.sqrt(radii[prim[inside]] ** 2 - rho2[inside])
        flat = self.map.reshape(-1)
        np.maximum.at(flat, v[inside] * shape[0] + u[inside], h)
        self._map32 = np.maximum(self.map, -3.0e38).astype(np.float32)

    def lit(self, points_world: np.ndarray, bias: float | np.ndarray = 0.004) -> np.ndarray:
        """1 where the lamp sees the point, 0 where a caster is between them (same shape as the points' grid).

        `points_world` is (..., 3); one cv2.transform gives the map coordinates
        (nearest texel) and one cv2.remap reads the map: two passes instead of a
        dozen numpy ones. Outside the map nothing casts: lit.
        """
        p = np.asarray(points_world, dtype=np.float32)
        grid = p.shape[:-1]
        n = int(np.prod(grid))
        cols = grid[-1] if len(grid) == 2 else 1024
        rows = -(-n // cols)
        flat = p.reshape(-1, 3)
        if rows * cols != n:
            flat = np.concatenate([flat, np.zeros((rows * cols - n, 3), np.float32)])
        img = flat.reshape(rows, cols, 3)
        inv = 1.0 / self.res
        m = np.zeros((2, 4))
        m[:, :3] = self.basis[:2] * inv
        m[:, 3] = -self.origin * inv
        uv = cv2.transform(img, m)  # map texel coordinates (2 channels, what remap reads)
        occ = cv2.remap(self._map32, uv, None, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=-3.0e38).reshape(-1)[:n]
        h = cv2.transform(img, np.append(self.basis[2], 0.0)[None, :]).reshape(-1)[:n]  # height towards the lamp
        h += np.asarray(bias, dtype=np.float32).reshape(-1) if np.ndim(bias) else np.float32(bias)
        return np.less_equal(occ, h).view(np.uint8).astype(np.float32).reshape(grid)


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: float) -> np.ndarray:
    """Smooth noise of unit std at a feature size of `cell_px` texels (bicubic-upsampled white noise)."""
    gh = max(2, math.ceil(shape[0] / cell_px) + 2)
    gw = max(2, math.ceil(shape[1] / cell_px) + 2)
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(g, (int(gw * cell_px), int(gh * cell_px)), interpolation=cv2.INTER_CUBIC)
    out = big[: shape[0], : shape[1]]
    return (out - out.mean()) / (out.std() + 1e-6)


# Belt colours of sorting lines (sRGB 0-255 of the clean belt under white light): the default dark
# grey-green PVC, and the green, blue and white food-grade belts lines also run on, so that
# perception can be measured on each (`world.belt_colour` in config/world.yaml).
BELT_COLOURS: dict[str, tuple[float, float, float]] = {
    "grey": (62.0, 72.0, 70.0),
    "green": (48.0, 112.0, 66.0),
    "blue": (40.0, 78.0, 150.0),
    "white": (214.0, 216.0, 210.0),
}


class BeltTexture:
    """Albedo of a dark grey-green PVC belt with a fine embossed texture, wear and stains,
    and brushed-steel side guards beyond the belt edges (world x, y -> linear RGB)."""

    _cache: ClassVar[dict[tuple, BeltTexture]] = {}

    def __init__(self, seed: int = 7, resolution: float = 0.0006, length: float = 1.6, half_width: float = 0.30,
                 view_half_width: float = 0.45, base_srgb: tuple[float, float, float] = (62.0, 72.0, 70.0)):
        self.res = resolution
        self.base_srgb = tuple(float(c) for c in base_srgb)
        self.length = length
        self.half_width = half_width
        self.y0 = -view_half_width
        rng = np.random.default_rng(seed)
        H = int(2 * view_half_width / resolution)
        W = int(length / resolution)
        lum = np.ones((H, W), np.float32)
        lum += 0.07 * _value_noise(rng, (H, W), 0.05 / resolution)
        lum += 0.08 * _value_noise(rng, (H, W), 0.006 / resolution)
        lum += 0.10 * _value_noise(rng, (H, W), 0.0022 / resolution)
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32) * resolution
        period = 0.0042
        emboss = np.sin(2 * np.pi * (xx + yy) / period) * np.sin(2 * np.pi * (xx - yy) / period)
        lum += 0.06 * emboss
        # Wear: faint streaks along the belt's motion.
        streak = _value_noise(rng, (H, 8), 3.0)
        lum += 0.04 * cv2.resize(streak, (W, H), interpolation=cv2.INTER_LINEAR)
        # Stains (juice, dust): a few dozen soft blobs.
        stains = np.zeros((H, W), np.float32)
        for _ in range(int(rng.integers(25, 45))):
            cx, cy = rng.uniform(0, W), rng.uniform(0, H)
            r = rng.uniform(0.004, 0.02) / resolution
            cv2.circle(stains, (int(cx), int(cy)), int(r), float(rng.uniform(-0.25, 0.18)), -1)
        stains = cv2.GaussianBlur(stains, (0, 0), 3.0)
        lum += stains
        base = srgb8_to_linear(np.array(base_srgb))
        albedo = np.clip(lum, 0.3, 1.8)[..., None] * base[None, None, :].astype(np.float32)
        # Side guards: brushed stainless steel outside |y| > half_width, a dark gap at the edge.
        y_world = self.y0 + yy[:, :1]
        steel = srgb8_to_linear(np.array([150.0, 152.0, 155.0])).astype(np.float32)
        brushed = 1.0 + 0.10 * cv2.resize(_value_noise(rng, (H, 40), 1.5), (W, H), interpolation=cv2.INTER_LINEAR)
        guard = np.abs(y_world) > half_width + 0.006
        gap = (np.abs(y_world) > half_width) & ~guard
        albedo = np.where(guard[..., None], steel[None, None, :] * brushed[..., None], albedo)
        albedo = np.where(np.broadcast_to(gap[..., None], albedo.shape), albedo * 0.15, albedo)
        self.albedo = albedo.astype(np.float32)
        self.is_guard = np.broadcast_to(guard, (H, W)).astype(np.float32)
        self._static: dict[tuple, tuple] = {}

    @classmethod
    def cached(cls, seed: int = 7, half_width: float = 0.30,
               base_srgb: tuple[float, float, float] = (62.0, 72.0, 70.0)) -> BeltTexture:
        key = (seed, half_width, tuple(float(c) for c in base_srgb))
        if key not in cls._cache:
            if len(cls._cache) > 4:
                cls._cache.clear()
            cls._cache[key] = cls(seed=seed, half_width=half_width, base_srgb=tuple(base_srgb))
        return cls._cache[key]

    def sample(self, x: np.ndarray, y: np.ndarray, belt_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Albedo (H,W,3) and guard mask at world points (H,W grids); the belt has moved `belt_offset` m downstream.

        The side guards do not move: their rows are sampled once per pixel grid
        and cached, and only the band of rows that shows belt is resampled per
        frame (the texture wraps along x every `length`).
        """
        key = (x.shape, float(x.flat[0]), float(x.flat[-1]), float(y.flat[0]), float(y.flat[-1]))
        static = self._static.get(key)
        if static is None:
            ug = ((x + self.length / 2.0) / self.res).astype(np.float32)
            mv = ((y - self.y0) / self.res).astype(np.float32)
            guard = cv2.remap(self.is_guard, ug, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            steel = cv2.remap(self.albedo, ug, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            steel_px = guard > 0.5
            belt_rows = np.nonzero(~steel_px.all(axis=1))[0]
            r0, r1 = (int(belt_rows[0]), int(belt_rows[-1]) + 1) if len(belt_rows) else (0, 0)
            band_mask = steel_px[r0:r1]
            static = (np.mod(x[r0:r1], self.length).astype(np.float32), np.ascontiguousarray(mv[r0:r1]), guard,
                      steel, r0, r1, band_mask if band_mask.any() else None)
            self._static[key] = static
        xb, mv, guard, steel, r0, r1, band_mask = static
        alb = steel.copy()
        if r1 > r0:
            mu = xb - np.float32(belt_offset % self.length)
            np.add(mu, np.float32(self.length), out=mu, where=mu < 0)  # (x mod length) - offset, mod length
            mu *= np.float32(1.0 / self.res)
            band = cv2.remap(self.albedo, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            if band_mask is not None:
                np.copyto(band, steel[r0:r1], where=band_mask[..., None])
            alb[r0:r1] = band
        return alb, guard


_NOISE_POOL: dict[int, np.ndarray] = {}


def sensor_noise(lin: np.ndarray, rng: np.random.Generator, read_sigma: float = 0.004,
                 full_well_e: float = 9000.0) -> np.ndarray:
    """Shot noise (Poisson, Gaussian-approximated, full well `full_well_e` electrons at 1.0) + read noise.

    The unit normals come from a fixed pool (one image and a bit, drawn once)
    read at a random offset per frame: independent enough frame to frame, and
    ten times cheaper than drawing millions of normals per frame.
    """
    lin = np.maximum(lin, np.float32(0.0), dtype=np.float32)
    n = lin.size
    pool = _NOISE_POOL.get(n)
    if pool is None:
        pool = np.random.default_rng(0x5E5).standard_normal(n + NOISE_POOL_SLACK, dtype=np.float32)
        _NOISE_POOL[n] = pool
    off = draw_noise_offset(rng)
    z = pool[off : off + n].reshape(lin.shape)
    sigma = lin * np.float32(1.0 / full_well_e)  # in place: one temporary instead of four
    sigma += np.float32(read_sigma**2)
    np.sqrt(sigma, out=sigma)
    sigma *= z
    sigma += lin
    return sigma


NOISE_POOL_SLACK = 1_000_003  # the pool holds one image and this many spare normals


def draw_noise_offset(rng: np.random.Generator) -> int:
    """Where a frame reads the fixed pool of normals (`sensor_noise` draws it the same way)."""
    return int(rng.integers(0, NOISE_POOL_SLACK))


def noisy_srgb8(lin: np.ndarray, noise_offset: int | None, read_sigma: float = 0.004,
                full_well_e: float = 9000.0, rows_per_block: int = 24) -> np.ndarray:
    """`linear_to_srgb8(sensor_noise(lin, ...))` bit for bit, in blocks of rows; no noise when `noise_offset` is None.

    Why: the two are a dozen element-wise passes over a 15 MB image; done on
    blocks that stay in the CPU cache they cost about half as much. The pool
    offset is drawn beforehand (`draw_noise_offset`) so that views rendered
    in parallel get the same noise as in sequence.
    """
    lin = np.asarray(lin, dtype=np.float32)
    out = np.empty(lin.shape, np.uint8)
    n = lin.size
    if noise_offset is not None:
        pool = _NOISE_POOL.get(n)
        if pool is None:
            pool = np.random.default_rng(0x5E5).standard_normal(n + NOISE_POOL_SLACK, dtype=np.float32)
            _NOISE_POOL[n] = pool
        z_all = pool[noise_offset : noise_offset + n].reshape(lin.shape)
    linear_to_srgb8(np.zeros(1, np.float32))  # builds the LUT
    gain, floor2 = np.float32(1.0 / full_well_e), np.float32(read_sigma**2)
    rows = lin.shape[0]
    for r0 in range(0, rows, rows_per_block):
        x = lin[r0 : r0 + rows_per_block]
        if noise_offset is not None:
            x = np.maximum(x, np.float32(0.0))
            sigma = x * gain
            sigma += floor2
            np.sqrt(sigma, out=sigma)
            sigma *= z_all[r0 : r0 + rows_per_block]
            sigma += x
            x = sigma
            np.clip(x, 0.0, 1.0, out=x)
        else:
            x = np.clip(x, 0.0, 1.0)
        np.sqrt(x, out=x)
        x *= np.float32(_SRGB_LUT_SIZE)
        x += np.float32(0.5)
        np.take(_SRGB_LUT, x.astype(np.uint16), out=out[r0 : r0 + rows_per_block])
    return out

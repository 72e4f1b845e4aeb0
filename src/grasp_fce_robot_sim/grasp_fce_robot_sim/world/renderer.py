"""Stereo rendering of the simulated world: left/right RGB, label, part and depth images.

Why: perception must be judged on images that behave like a camera's: oval
berries that overlap and hide each other, rachis and pedicels in the gaps,
thin stalks against a textured belt, shadows and highlights from one lamp,
sensor noise. Ground truth images (cluster label per pixel, part per pixel,
depth) come from the same z-buffer, so they match the RGB exactly.

Rendering is in the LEFT rectified optical frame; the right camera is the same
pinhole shifted by the baseline along x (a rectified pair, config/camera.yaml).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np

from grasp_fce_perception.stereo_camera_model import StereoCameraModel
from grasp_fce_robot_sim.world.rasterize import Hits, PinholeRays, capsule_hits, ellipsoid_hits, resolve_zbuffer
from grasp_fce_robot_sim.world.scene_generator import stalk_colour_srgb
from grasp_fce_robot_sim.world.shading import (
    BELT_COLOURS,
    BeltTexture,
    LightSetup,
    ShadowMap,
    draw_noise_offset,
    noisy_srgb8,
    srgb8_to_linear,
)
from grasp_fce_robot_sim.world.world import World

__all__ = ["PART_BELT", "PART_BERRY", "PART_RACHIS", "PART_STALK", "RenderOptions", "StereoFrame", "StereoRenderer"]

PART_BELT = 0
PART_BERRY = 1
PART_RACHIS = 2  # rachis and pedicels
PART_STALK = 3  # peduncle, its node and branches


@dataclass
class RenderOptions:
    """What the renderer simulates; every effect can be switched off for tests."""

    width: int | None = None  # None: the camera model's resolution
    height: int | None = None
    shadows: bool = True
    ambient_occlusion: bool = True
    noise: bool = True
    read_noise: float = 0.004  # linear units (1.0 = white)
    full_well_e: float = 9000.0
    lighting_variation: bool = True  # per-batch lamp direction / intensity / colour jitter
    light_azimuth_deg: float = 200.0
    light_elevation_deg: float = 62.0
    light_intensity: float = 0.95
    ambient: float = 0.24
    exposure: float = 1.0
    blur_sigma: float = 0.55  # optics point spread (px at 1280 x 960), also anti-aliases edges
    vignetting: float = 0.12  # relative darkening in the image corners
    belt_seed: int = 7
    # None: the world's belt colour (scene_generator `belt_colour`, grey by default); a value overrides it
    belt_srgb: tuple[float, float, float] | None = None
    belt_half_width: float = 0.30  # m; steel side guards beyond
    belt_pitch: float = 0.37  # m the belt moves between batches (texture offset)
    berry_shininess: float = 70.0
    berry_specular: float = 1.6
    berry_bloom: float = 0.10  # whitish wax-bloom sheen at grazing angles
    pedicel_radius: float = 0.0008
    rachis_radius: float = 0.0022
    render_right: bool = True
    parallel_views: bool = True  # render the right view in a second thread (same images, ~2 cores)
    raw_images: bool = True  # a camera with distortion (D, R) gets raw, distorted images (areas stay rectified)


@dataclass
class StereoFrame:
    """One rendered stereo frame with its pixel-exact ground truth."""

    left: np.ndarray  # H x W x 3 uint8, rgb8
    right: np.ndarray | None
    label_left: np.ndarray  # H x W uint16 cluster id (0 = belt)
    part_left: np.ndarray  # H x W uint8 PART_*
    depth_left: np.ndarray  # H x W float32, Z in the left optical frame (m)
    label_right: np.ndarray | None = None
    part_right: np.ndarray | None = None
    depth_right: np.ndarray | None = None
    visible_area_px: dict[int, int] = field(default_factory=dict)  # in the rectified left image
    total_area_px: dict[int, int] = field(default_factory=dict)
    camera: StereoCameraModel | None = None


@dataclass
class _Scene:
    """World geometry as flat primitive arrays in the left optical frame."""

    e_centres: np.ndarray
    e_inv: np.ndarray
    e_bound: np.ndarray
    e_cluster: np.ndarray
    e_part: np.ndarray
    e_albedo: np.ndarray
    c_p0: np.ndarray
    c_p1: np.ndarray
    c_r: np.ndarray
    c_cluster: np.ndarray
    c_part: np.ndarray
    c_albedo: np.ndarray
    caster_centres_w: np.ndarray
    caster_radii: np.ndarray

    def __post_init__(self) -> None:
        f32 = np.float32
        self.e_inv32 = np.ascontiguousarray(self.e_inv.reshape(-1, 9), dtype=f32)
        self.e_centres32 = np.ascontiguousarray(self.e_centres, dtype=f32)
        self.e_albedo32 = np.ascontiguousarray(self.e_albedo, dtype=f32)
        self.e_albedo32T = np.ascontiguousarray(self.e_albedo32.T)  # planar (3, P): long inner loops
        self.c_p0_32 = np.ascontiguousarray(self.c_p0, dtype=f32)
        self.c_e32 = np.ascontiguousarray(self.c_p1 - self.c_p0, dtype=f32)
        self.c_albedo32 = np.ascontiguousarray(self.c_albedo, dtype=f32)
        self.c_albedo32T = np.ascontiguousarray(self.c_albedo32.T)


class StereoRenderer:
    """Renders a `World` through a `StereoCameraModel`."""

    def __init__(self, camera: StereoCameraModel, options: RenderOptions | None = None) -> None:
        self.options = options or RenderOptions()
        o = self.options
        if (o.width is None) != (o.height is None):
            raise ValueError("RenderOptions: give both width and height, or neither")
        if o.width is not None and (o.width < 16 or o.height < 16):
            raise ValueError(f"RenderOptions: resolution {o.width}x{o.height} too small (min 16x16)")
        self.camera = camera.scaled(o.width, o.height) if o.width is not None else camera
        self.R_ow = np.ascontiguousarray(self.camera.left_optical_from_world[:3, :3])
        self.t_ow = np.ascontiguousarray(self.camera.left_optical_from_world[:3, 3])
        self._R_wo32 = np.ascontiguousarray(self.R_ow.T, dtype=np.float32)  # optical -> world rotation
        self.belt = BeltTexture.cached(o.belt_seed, o.belt_half_width, o.belt_srgb or BELT_COLOURS["grey"])
        self._rays = {
            "left": PinholeRays(self.camera.width, self.camera.height, self.camera.left.fx, self.camera.left.fy,
                                self.camera.left.cx, self.camera.left.cy, 0.0),
            "right": PinholeRays(self.camera.width, self.camera.height, self.camera.right.fx, self.camera.right.fy,
                                 self.camera.right.cx, self.camera.right.cy, self.camera.baseline),
        }
        H, W = self.camera.height, self.camera.width
        self._vv, self._uu = np.mgrid[0:H, 0:W].astype(np.float64)
        r2 = ((self._uu - W / 2) ** 2 + (self._vv - H / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
        self._vignette3 = np.repeat((o.exposure * (1.0 - o.vignetting * r2))[..., None], 3, axis=2).astype(np.float32)
        self._px_scale = W / 1280.0
        self._belt_cache: dict[str, dict] = {}
        self._lamp_cache: dict[tuple, tuple] = {}
        self._pool: ThreadPoolExecutor | None = None

    # ---- scene assembly ----------------------------------------------------
    def _to_optical(self, p: np.ndarray) -> np.ndarray:
        return p @ self.R_ow.T + self.t_ow

    def _scene(self, world: World) -> _Scene:
        o = self.options
        ec, ei, eb, ecl, ep, ea = [], [], [], [], [], []
        cp0, cp1, cr, ccl, cpart, calb = [], [], [], [], [], []
        casters, caster_r = [], []
        for cid, cl in world.clusters.items():
            n = cl.berry_count
            axes_o = np.einsum("ij,njk->nik", self.R_ow, cl.berry_axes)
            inv = np.transpose(axes_o, (0, 2, 1)) / cl.berry_semi_axes[:, :, None]
            ec.append(self._to_optical(cl.berry_centres))
            ei.append(inv)
            eb.append(cl.berry_radii * 1.02)
            ecl.append(np.full(n, cid))
            ep.append(np.full(n, PART_BERRY))
            ea.append(cl.berry_colours)
            casters.append(cl.berry_centres)
            caster_r.append(cl.contact_radii)
            stalk_lin = srgb8_to_linear(stalk_colour_srgb(cl.freshness))
            rachis_lin = srgb8_to_linear(stalk_colour_srgb(min(1.0, 0.35 + cl.freshness)))
            # Pedicels: rachis -> just inside the berry (the rest is hidden by it).
            to_c = cl.berry_centres - cl.pedicel_roots
            dist = np.maximum(np.linalg.norm(to_c, axis=1, keepdims=True), 1e-6)
            inner = cl.berry_semi_axes.min(axis=1, keepdims=True) * 0.6
            tip = cl.pedicel_roots + to_c * np.clip(1.0 - inner / dist, 0.05, 1.0)
            cp0.append(self._to_optical(cl.pedicel_roots))
            cp1.append(self._to_optical(tip))
            cr.append(np.full(n, o.pedicel_radius))
            ccl.append(np.full(n, cid))
            cpart.append(np.full(n, PART_RACHIS))
            calb.append(np.tile(rachis_lin, (n, 1)))
            for poly in cl.rachis_points:
                k = len(poly) - 1
                cp0.append(self._to_optical(poly[:-1]))
                cp1.append(self._to_optical(poly[1:]))
                cr.append(np.linspace(o.rachis_radius, o.rachis_radius * 0.5, k))
                ccl.append(np.full(k, cid))
                cpart.append(np.full(k, PART_RACHIS))
                calb.append(np.tile(rachis_lin, (k, 1)))
            stalk_polys = [cl.stalk.points, *cl.stalk.branches]
            for j, poly in enumerate(stalk_polys):
                k = len(poly) - 1
                r = cl.stalk.radius * (0.8 if j else 1.0)
                cp0.append(self._to_optical(poly[:-1]))
                cp1.append(self._to_optical(poly[1:]))
                cr.append(np.full(k, r))
                ccl.append(np.full(k, cid))
                cpart.append(np.full(k, PART_STALK))
                # Cut end darker and browner: the free end dries first.
                shade = np.linspace(0.8, 1.0, k)[:, None] if j == 0 else np.ones((k, 1))
                calb.append(stalk_lin[None, :] * shade)
                seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
                for p, q, s in zip(poly[:-1], poly[1:], seg, strict=True):
                    m = max(2, int(s / r) + 1)
                    t = np.linspace(0, 1, m)[:, None]
                    casters.append(p * (1 - t) + q * t)
                    caster_r.append(np.full(m, r))
            if cl.has_node:
                knob = cl.stalk_b
                rk = cl.stalk.radius * 1.7
                ec.append(self._to_optical(knob[None, :]))
                ei.append((np.eye(3) / rk)[None, :, :])
                eb.append(np.array([rk]))
                ecl.append(np.array([cid]))
                ep.append(np.array([PART_STALK]))
                ea.append((stalk_lin * 0.85)[None, :])
        cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)  # noqa: E731
        return _Scene(
            cat(ec, (0, 3)), cat(ei, (0, 3, 3)), cat(eb, (0,)), cat(ecl, (0,)).astype(np.int64),
            cat(ep, (0,)).astype(np.int64), cat(ea, (0, 3)),
            cat(cp0, (0, 3)), cat(cp1, (0, 3)), cat(cr, (0,)), cat(ccl, (0,)).astype(np.int64),
            cat(cpart, (0,)).astype(np.int64), cat(calb, (0, 3)),
            cat(casters, (0, 3)), cat(caster_r, (0,)),
        )

    def _light(self, world: World) -> LightSetup:
        o = self.options
        az, el, inten = o.light_azimuth_deg, o.light_elevation_deg, o.light_intensity
        colour = np.array([1.0, 0.98, 0.94])
        if o.lighting_variation:
            rng = np.random.default_rng([world.seed & 0xFFFFFFFF, world.batch_id & 0xFFFFFFFF, 0x6C69])
            az += rng.uniform(-25, 25)
            el += rng.uniform(-8, 8)
            inten *= rng.uniform(0.85, 1.15)
            colour = colour * (1.0 + rng.normal(0, 0.025, 3))
        return LightSetup.from_angles(az, el, intensity=inten, ambient=o.ambient, colour=colour)

    # ---- rendering ---------------------------------------------------------
    def render(self, world: World, frame_index: int = 0) -> StereoFrame:
        """Render both cameras; `frame_index` only changes the sensor noise."""
        sc = self._scene(world)
        light = self._light(world)
        # the belt in the world's colour (scene_generator `belt_colour`) unless the options fix one
        belt_srgb = self.options.belt_srgb or world.scene_params.get("belt_srgb", BELT_COLOURS["grey"])
        belt_srgb = tuple(float(c) for c in belt_srgb)
        if belt_srgb != self.belt.base_srgb:
            self.belt = BeltTexture.cached(self.options.belt_seed, self.options.belt_half_width, belt_srgb)
        shadow = ShadowMap(light.direction, sc.caster_centres_w, sc.caster_radii) if self.options.shadows else None
        belt_offset = (world.batch_id * self.options.belt_pitch) % self.belt.length
        rng = np.random.default_rng([world.seed & 0xFFFFFFFF, world.batch_id & 0xFFFFFFFF, frame_index, 0x6E6F])
        noise_left = draw_noise_offset(rng) if self.options.noise else None  # left first, as in sequence
        noise_right = draw_noise_offset(rng) if self.options.noise else None
        right_job = None
        if self.options.render_right and self.options.parallel_views:
            # numpy and cv2 release the GIL on whole-image work: the right view runs on the other core.
            if self._pool is None:
                self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="render_right")
            right_job = self._pool.submit(self._render_view, "right", sc, light, shadow, belt_offset, noise_right)
        left = self._render_view("left", sc, light, shadow, belt_offset, noise_left, want_area=True)
        if right_job is not None:
            right = right_job.result()
        elif self.options.render_right:
            right = self._render_view("right", sc, light, shadow, belt_offset, noise_right)
        else:
            right = None
        visible = left["visible"]
        return StereoFrame(
            left=left["rgb"],
            right=None if right is None else right["rgb"],
            label_left=left["label"],
            part_left=left["part"],
            depth_left=left["depth"],
            label_right=None if right is None else right["label"],
            part_right=None if right is None else right["part"],
            depth_right=None if right is None else right["depth"],
            visible_area_px={cid: int(visible[cid]) if cid < len(visible) else 0 for cid in world.clusters},
            total_area_px=left["total"],
            camera=self.camera,
        )

    def _belt_geometry(self, side: str) -> dict:
        """Per-pixel belt-plane geometry of one camera (fixed rig: computed once)."""
        if side in self._belt_cache:
            return self._belt_cache[side]
        cam = self._rays[side]
        H, W = cam.height, cam.width
        xn = ((self._uu - cam.cx) / cam.fx).ravel()
        yn = ((self._vv - cam.cy) / cam.fy).ravel()
        origin = np.array([cam.origin_x, 0.0, 0.0])
        d = np.column_stack([xn, yn, np.ones(H * W)])
        n_belt_o = self.R_ow @ np.array([0.0, 0.0, 1.0])
        plane_d = float(n_belt_o @ self.t_ow)
        t_belt = (plane_d - n_belt_o @ origin) / (d @ n_belt_o)
        p_o = origin[None, :] + d * t_belt[:, None]
        p_w = (p_o - self.t_ow) @ self.R_ow
        V = origin[None, :] - p_o
        V /= np.linalg.norm(V, axis=1, keepdims=True)
        geo = {
            "xn": xn.astype(np.float32), "yn": yn.astype(np.float32), "origin": origin, "t_belt": t_belt,
            "p_w": np.ascontiguousarray(p_w, dtype=np.float32), "V_o": np.ascontiguousarray(V.T, dtype=np.float32),
            "n_o": n_belt_o,
            "x_map": p_w[:, 0].reshape(H, W).astype(np.float32), "y_map": p_w[:, 1].reshape(H, W).astype(np.float32),
        }
        geo["guard"] = self.belt.sample(geo["x_map"], geo["y_map"], 0.0)[1].reshape(-1)
        self._belt_cache[side] = geo
        return geo

    def _render_view(self, side: str, sc: _Scene, light: LightSetup, shadow: ShadowMap | None,
                     belt_offset: float, noise_offset: int | None, want_area: bool = False) -> dict:
        o = self.options
        f32 = np.float32
        cam = self._rays[side]
        H, W = cam.height, cam.width
        npx = H * W
        geo = self._belt_geometry(side)
        eh = ellipsoid_hits(cam, sc.e_centres, sc.e_inv, sc.e_bound)
        ch = capsule_hits(cam, sc.c_p0, sc.c_p1, sc.c_r)
        depth, kind, prim = resolve_zbuffer(npx, [eh, ch])
        io = np.nonzero(kind >= 0)[0]
        k_io = kind[io]
        p_io = prim[io]
        ke = k_io == 0
        kc = ~ke
        label = np.zeros(npx, np.uint16)
        part = np.zeros(npx, np.uint8)
        label[io[ke]] = sc.e_cluster[p_io[ke]]
        label[io[kc]] = sc.c_cluster[p_io[kc]]
        part[io[ke]] = sc.e_part[p_io[ke]]
        part[io[kc]] = sc.c_part[p_io[kc]]
        total: dict[int, int] = {}
        if want_area:
            total = self._total_areas(eh, ch, sc, npx)
        np.copyto(depth, geo["t_belt"], where=kind < 0)
        L = (self.R_ow @ light.direction).astype(f32)
        colour = light.colour.astype(f32)

        # World points of every pixel: belt from the cache, objects from their depth.
        p_w = geo["p_w"].copy()
        origin = geo["origin"].astype(f32)
        z_obj = depth[io].astype(f32)
        dx, dy = geo["xn"][io], geo["yn"][io]
        px_o, py_o, pz_o = origin[0] + dx * z_obj, dy * z_obj, z_obj  # left optical frame
        Rw = self._R_wo32
        t = self.t_ow.astype(f32)
        qx, qy, qz = px_o - t[0], py_o - t[1], pz_o - t[2]
        p_w[io, 0] = Rw[0, 0] * qx + Rw[0, 1] * qy + Rw[0, 2] * qz
        p_w[io, 1] = Rw[1, 0] * qx + Rw[1, 1] * qy + Rw[1, 2] * qz
        p_w[io, 2] = Rw[2, 0] * qx + Rw[2, 1] * qy + Rw[2, 2] * qz

        lit = np.ones(npx, f32)
        if shadow is not None:
            bias = np.full(npx, 0.0015, f32)
            bias[io] = 0.006
            lit = shadow.lit(p_w.reshape(H, W, 3), bias=bias)
            lit = cv2.GaussianBlur(lit, (0, 0), 1.4 * self._px_scale).ravel()
        ao = np.ones(npx, f32)
        if o.ambient_occlusion:
            h = np.ascontiguousarray(p_w[:, 2]).reshape(H, W)
            half = cv2.resize(h, (max(4, W // 2), max(4, H // 2)), interpolation=cv2.INTER_AREA)
            quarter = cv2.resize(half, (max(4, W // 4), max(4, H // 4)), interpolation=cv2.INTER_AREA)
            coarse = cv2.resize(cv2.GaussianBlur(quarter, (0, 0), 4.5 * self._px_scale), (W, H),
                                interpolation=cv2.INTER_LINEAR)
            fine = cv2.resize(cv2.GaussianBlur(half, (0, 0), 2.0 * self._px_scale), (W, H),
                              interpolation=cv2.INTER_LINEAR)
            # occlusion = 0.55 clip(25 (coarse - h)) + 0.45 clip(125 (fine - h)); ao = 1 - 0.6 occlusion (in place)
            for img, gain, weight in ((coarse, 25.0, 0.55), (fine, 125.0, 0.45)):
                img -= h
                img *= f32(gain)
                np.clip(img, 0, 1, out=img)
                img *= f32(weight)
            coarse += fine
            coarse *= f32(0.6)
            ao = np.subtract(f32(1.0), coarse, out=coarse).ravel()
        # Smooth per-pixel lamp terms (fall-off, belt highlights) on a 1/4 grid of the belt, upsampled.
        E, E_direct, E_white = self._lamp_terms(side, light, L)

        # Belt (and side guards): plane normal, texture from the belt's own coordinates.
        # radiance = colour * (albedo * (ambient ao + E n.l lit (0.35 + 0.65 ao)) + E spec lit), in place.
        alb_img, _ = self.belt.sample(geo["x_map"], geo["y_map"], belt_offset)
        base = f32(0.65) * ao
        base += f32(0.35)
        base *= lit
        base *= E_direct
        base += f32(light.ambient) * ao
        # cv2 for the 3-channel products: numpy's broadcast over a trailing axis of 3 is 4x slower.
        gray3 = lambda a: cv2.cvtColor(a.reshape(H, W), cv2.COLOR_GRAY2BGR)  # noqa: E731
        rad = cv2.multiply(alb_img, gray3(base), dst=alb_img)  # in place: fresh 15 MB arrays cost page faults
        cv2.add(rad, gray3(E_white * lit), dst=rad)
        cv2.multiply(rad, (float(colour[0]), float(colour[1]), float(colour[2]), 0.0), dst=rad)
        rad = rad.reshape(-1, 3)

        # Objects: per-pixel normals and materials (float32, component-wise), drawn over the belt.
        n_io = len(io)
        nx = np.zeros(n_io, f32)
        ny = np.zeros(n_io, f32)
        nz = np.ones(n_io, f32)
        alb_obj = np.zeros((3, n_io), f32)  # planar: numpy is slow on a trailing axis of 3
        spec_k = np.full(n_io, 0.12, f32)
        shin = np.full(n_io, 25.0, f32)
        wrap = np.full(n_io, 0.1, f32)
        rim_k = np.zeros(n_io, f32)
        if ke.any():
            pe = p_io[ke]
            M = sc.e_inv32[pe]  # (n, 9)
            ox = px_o[ke] - sc.e_centres32[pe, 0]
            oy = py_o[ke] - sc.e_centres32[pe, 1]
            oz = pz_o[ke] - sc.e_centres32[pe, 2]
            l0 = M[:, 0] * ox + M[:, 1] * oy + M[:, 2] * oz
            l1 = M[:, 3] * ox + M[:, 4] * oy + M[:, 5] * oz
            l2 = M[:, 6] * ox + M[:, 7] * oy + M[:, 8] * oz
            gx = M[:, 0] * l0 + M[:, 3] * l1 + M[:, 6] * l2
            gy = M[:, 1] * l0 + M[:, 4] * l1 + M[:, 7] * l2
            gz = M[:, 2] * l0 + M[:, 5] * l1 + M[:, 8] * l2
            inv = f32(1.0) / np.sqrt(gx * gx + gy * gy + gz * gz)
            nx[ke], ny[ke], nz[ke] = gx * inv, gy * inv, gz * inv
            berry = sc.e_part[pe] == PART_BERRY
            tip = f32(1.0) - f32(0.25) * np.clip(l0 - f32(0.6), 0, 1)  # darker blossom end
            # Mottled skin: a smooth per-berry pattern in the berry's own coordinates (moves with it).
            ph = (pe % 97).astype(f32) * f32(0.61)
            mottle = np.sin(f32(5.0) * l0 + ph) * np.sin(f32(4.0) * l1 + f32(1.7) * ph) * np.cos(f32(4.5) * l2 + ph)
            tip *= f32(1.0) + np.where(berry, f32(0.07), f32(0.0)) * mottle
            alb_obj[:, np.nonzero(ke)[0]] = sc.e_albedo32T[:, pe] * tip[None, :]
            spec_k[ke] = np.where(berry, o.berry_specular, 0.15)
            shin[ke] = np.where(berry, o.berry_shininess, 20.0)
            wrap[ke] = np.where(berry, 0.35, 0.1)
            rim_k[ke] = np.where(berry, 0.12, 0.0)
        if kc.any():
            pc = p_io[kc]
            a0 = sc.c_p0_32[pc]
            e = sc.c_e32[pc]
            wx, wy, wz = px_o[kc] - a0[:, 0], py_o[kc] - a0[:, 1], pz_o[kc] - a0[:, 2]
            ee = np.maximum(e[:, 0] ** 2 + e[:, 1] ** 2 + e[:, 2] ** 2, f32(1e-12))
            s = np.clip((wx * e[:, 0] + wy * e[:, 1] + wz * e[:, 2]) / ee, 0, 1)
            gx, gy, gz = wx - s * e[:, 0], wy - s * e[:, 1], wz - s * e[:, 2]
            nn = np.sqrt(gx * gx + gy * gy + gz * gz)
            ok = nn > f32(1e-7)
            inv = f32(1.0) / np.where(ok, nn, f32(1.0))
            nx[kc] = np.where(ok, gx * inv, 0.0)
            ny[kc] = np.where(ok, gy * inv, 0.0)
            nz[kc] = np.where(ok, gz * inv, -1.0)
            alb_obj[:, np.nonzero(kc)[0]] = sc.c_albedo32T[:, pc]
        vx, vy, vz = origin[0] - px_o, -py_o, -pz_o
        inv = f32(1.0) / np.sqrt(vx * vx + vy * vy + vz * vz)
        vx, vy, vz = vx * inv, vy * inv, vz * inv
        ndl = nx * L[0] + ny * L[1] + nz * L[2]
        diffuse = np.maximum((ndl + wrap) / (f32(1.0) + wrap), f32(0.0))
        front = ndl > 0
        lit_o = lit[io] * front
        hx, hy, hz = vx + L[0], vy + L[1], vz + L[2]
        ndh = np.clip((nx * hx + ny * hy + nz * hz) / np.sqrt(hx * hx + hy * hy + hz * hz), f32(1e-6), f32(1.0))
        spec = spec_k * np.exp(shin * np.log(ndh)) * front
        ndv = np.minimum(np.abs(nx * vx + ny * vy + nz * vz), f32(1.0))
        rim = rim_k * (f32(1.0) - ndv) ** 2
        # Wax bloom: a faint whitish sheen at grazing view angles on the berries.
        bloom = f32(o.berry_bloom) * (rim_k > 0) * (f32(1.0) - ndv) ** 3
        ao_o, E_o = ao[io], E[io]
        shade = f32(light.ambient) * ao_o + E_o * diffuse * lit_o * (f32(0.35) + f32(0.65) * ao_o) + rim * ao_o
        white = E_o * spec * lit_o + bloom * ao_o * (f32(light.ambient) + E_o * f32(max(0.0, 0.5)))
        obj = np.empty((n_io, 3), f32)
        for c in range(3):  # albedo x shade x lamp colour + white x lamp colour
            np.multiply(alb_obj[c], shade * colour[c], out=obj[:, c])
            obj[:, c] += white * colour[c]
        rad[io] = obj
        img = rad.reshape(H, W, 3)
        label_rect = label.reshape(H, W)
        part_img = part.reshape(H, W)
        depth_img = depth.reshape(H, W).astype(f32)
        maps = self._raw_maps(side)
        if maps is not None:
            # A distorted camera: resample the rectified render at each raw pixel's rectified position.
            mx, my = maps
            img = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            label_img = cv2.remap(label_rect, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            part_img = cv2.remap(part_img, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            depth_img = cv2.remap(depth_img, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        else:
            label_img = label_rect
        img = cv2.multiply(img, self._vignette3, dst=img)
        if o.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), o.blur_sigma * max(self._px_scale, 0.5))
        return {
            "rgb": noisy_srgb8(img, noise_offset, o.read_noise, o.full_well_e),
            "label": label_img,
            "label_rect": label_rect,
            "visible": np.bincount(label[io], minlength=1),  # pixels per cluster id (object pixels only)
            "part": part_img,
            "depth": depth_img,
            "total": total,
        }

    def _raw_maps(self, side: str) -> tuple[np.ndarray, np.ndarray] | None:
        """Rectified coordinates of every raw pixel (None for an undistorted camera or raw_images off)."""
        cam = self.camera.left if side == "left" else self.camera.right
        if not (self.options.raw_images and cam.is_distorted):
            return None
        key = "raw_" + side
        if key not in self._belt_cache:
            H, W = cam.height, cam.width
            grid = np.column_stack([self._uu.ravel(), self._vv.ravel()])
            rect = cam.rectify_pixels(grid).astype(np.float32)
            self._belt_cache[key] = {"maps": (rect[:, 0].reshape(H, W), rect[:, 1].reshape(H, W))}
        return self._belt_cache[key]["maps"]

    def _lamp_terms(self, side: str, light: LightSetup, L: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-pixel lamp terms of the belt plane, cached per lamp: fall-off E, direct irradiance
        E max(n.l, 0) and the highlight E (0.06 (n.h)^8 + 0.5 guard (n.h)^38) (0 when the lamp is below the belt).

        E and the lobes are smooth: computed on a 1/4 grid and upsampled.
        """
        key = (side, tuple(np.round(light.direction, 9)), light.intensity, light.falloff, light.centre_xy)
        hit = self._lamp_cache.get(key)
        if hit is not None:
            return hit
        f32 = np.float32
        geo = self._belt_geometry(side)
        H, W = self.camera.height, self.camera.width
        h4, w4 = max(4, H // 4), max(4, W // 4)
        small = lambda a: cv2.resize(a.reshape(H, W), (w4, h4), interpolation=cv2.INTER_AREA)  # noqa: E731
        big = lambda a: cv2.resize(a, (W, H), interpolation=cv2.INTER_LINEAR).ravel()  # noqa: E731
        x, y = small(geo["x_map"]), small(geo["y_map"])
        r2 = ((x - light.centre_xy[0]) ** 2 + (y - light.centre_xy[1]) ** 2) * 4.0
        E = big((light.intensity * (1.0 - light.falloff * np.minimum(r2, 2.0))).astype(f32))
        n_o = geo["n_o"].astype(f32)
        Vx, Vy, Vz = (small(c) for c in geo["V_o"])
        hx, hy, hz = Vx + L[0], Vy + L[1], Vz + L[2]
        ndh = np.clip((hx * n_o[0] + hy * n_o[1] + hz * n_o[2]) / np.sqrt(hx * hx + hy * hy + hz * hz), 0.0, 1.0)
        spec8, spec38 = big((ndh**8).astype(f32)), big((ndh**38).astype(f32))
        ndl_b = float(n_o @ L)
        if ndl_b > 0:
            g = geo["guard"]
            spec_b = f32(0.06) * spec8
            gi = np.nonzero(g > 0.01)[0]
            spec_b[gi] += f32(0.5) * g[gi] * spec38[gi]
            out = (E, E * f32(ndl_b), E * spec_b)
        else:
            out = (E, np.zeros_like(E), np.zeros_like(E))
        if len(self._lamp_cache) > 8:
            self._lamp_cache.clear()
        self._lamp_cache[key] = out
        return out

    @staticmethod
    def _total_areas(eh: Hits, ch: Hits, sc: _Scene, npx: int) -> dict[int, int]:
        """Pixels each cluster would cover with nothing in front of it (distinct hit pixels per cluster)."""
        cl = np.concatenate([sc.e_cluster[eh.prim], sc.c_cluster[ch.prim]]).astype(np.int64)
        pix = np.concatenate([eh.pix, ch.pix])
        if len(pix) == 0:
            return {}
        ids = np.unique(np.concatenate([sc.e_cluster, sc.c_cluster]))
        lookup = np.zeros(int(ids.max()) + 1, np.int64)
        lookup[ids] = np.arange(len(ids))
        covered = np.zeros(len(ids) * npx, bool)
        covered[lookup[cl] * npx + pix] = True
        counts = np.count_nonzero(covered.reshape(len(ids), npx), axis=1)
        return {int(i): int(c) for i, c in zip(ids, counts, strict=True) if c > 0}


def berry_light_direction(options: RenderOptions) -> np.ndarray:
    """The nominal lamp direction (world), for tools that need it without a world."""
    az, el = math.radians(options.light_azimuth_deg), math.radians(options.light_elevation_deg)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])

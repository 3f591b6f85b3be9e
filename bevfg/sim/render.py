"""Ray-cast rendering: one Open3D ray per pixel, procedural shading in vectorised numpy.

Per frame: build the rays of the camera pose (``K^-1 [u, v, 1]`` rotated into the
world, so the hit distance ``t`` is the depth along the camera z axis), cast them once
against the static mesh (Open3D ``RaycastingScene``), intersect the moving cars
analytically (oriented boxes, only over their image bounding boxes), then shade every
hit from its material: albedo from procedural textures evaluated at the hit point with
footprint-based anti-aliasing, Lambert sun + ambient light, haze, sky, tone curve,
vignetting and sensor noise. There are no cast shadows (one ray per pixel).

Speed: the shading runs in one thread per core over interleaved pixel sets and every
pixel's colour is a function of its own hit only, so the bytes do not depend on the
thread count; textures are evaluated only on the pixels that show them; glibc is asked to
keep freed heap memory (the many short-lived arrays otherwise cost page faults).
"""

from __future__ import annotations

import ctypes
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial

import numpy as np
import open3d as o3d
import open3d.core as o3c

from bevfg.sim.config import RenderConfig
from bevfg.sim.noise import NoiseBank, hash_unit, smoothstep, soft_band
from bevfg.sim.world import PARK_W, Mat, World
from bevfg.types import Camera

_INVALID = np.uint32(0xFFFFFFFF)
_LUT_SCALE = 1024.0  # tone-curve table entries per unit of linear radiance
_LUT_MAX = 8.0  # linear radiance saturates here
# Moving-car parts as (half length factor, half width factor, z0, z1, material).
_DYN_PARTS = ((0.92, 0.95, 0.12, 0.32, Mat.TYRE), (1.0, 1.0, 0.32, 1.0, Mat.CAR), (0.55, 0.9, 1.0, 1.48, Mat.GLASS))


def _outer(g: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """``g[:, None] * rgb`` for g (M,) and a colour rgb (3,) -> (M, 3), computed channel by channel.

    Same values as the broadcast, which numpy runs as M loops of length 3 (~6x slower).
    """
    rgb = np.asarray(rgb)
    out = np.empty((len(g), 3), dtype=np.result_type(g, rgb))
    for c in range(3):
        np.multiply(g, rgb[c], out=out[:, c])
    return out


def _scale_rows(a: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``a * g[:, None]`` for a (M, 3) and g (M,) -> (M, 3), channel by channel (same values, faster)."""
    out = np.empty(a.shape, dtype=np.result_type(a, g))
    for c in range(3):
        np.multiply(a[:, c], g, out=out[:, c])
    return out


_M_TOP_PAD = -2  # glibc mallopt parameter
_malloc_tuned = False


def _tune_malloc() -> None:
    """Let glibc keep 64 MiB of freed heap for reuse instead of handing it back to the OS.

    Shading allocates many short-lived arrays of 0.1-1.5 MB per frame. With glibc's defaults
    each of them comes from fresh pages (the heap is trimmed after the frees, or the block is
    mmapped), and the page faults cost more than the arithmetic: value noise on 128k points
    took ~3x longer than with the padding. Process-wide and harmless elsewhere (the process
    keeps up to 64 MiB more per malloc arena); a no-op where glibc's ``mallopt`` is missing.
    """
    global _malloc_tuned
    if _malloc_tuned:
        return
    _malloc_tuned = True
    if not sys.platform.startswith("linux"):
        return
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt(_M_TOP_PAD, 64 << 20)


def _cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class Look:
    """The lighting and camera response of one sequence (drawn per seed)."""

    sun_dir: np.ndarray  # (3,) unit vector towards the sun, world frame
    sun_rgb: np.ndarray  # (3,) sun irradiance
    ambient_rgb: np.ndarray  # (3,) ambient (sky) irradiance
    zenith_rgb: np.ndarray  # (3,) sky colour overhead
    horizon_rgb: np.ndarray  # (3,) sky colour at the horizon
    haze_m: float  # haze distance, metres
    exposure: float
    contrast: float
    clouds: float  # cloud cover 0..1

    def to_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else float(v)) for k, v in self.__dict__.items()}


def make_look(cfg: RenderConfig, rng: np.random.Generator) -> Look:
    """Draw time of day, weather-like contrast and exposure."""
    u = rng.random()
    az = rng.uniform(0, 2 * np.pi)
    if u < cfg.dusk_prob:
        el = np.radians(rng.uniform(4.0, 12.0))
        sun = np.array([1.0, 0.62, 0.35]) * rng.uniform(1.4, 2.0)
        amb = np.array([0.35, 0.33, 0.42]) * rng.uniform(0.6, 0.9)
        zen, hor = np.array([0.25, 0.35, 0.6]), np.array([0.95, 0.65, 0.45])
        clouds = rng.uniform(0.0, 0.5)
    elif u < cfg.dusk_prob + cfg.overcast_prob:
        el = np.radians(rng.uniform(*cfg.sun_elevation_deg))
        sun = np.array([1.0, 1.0, 1.0]) * rng.uniform(0.25, 0.6)
        amb = np.array([0.8, 0.82, 0.86]) * rng.uniform(0.8, 1.1)
        zen, hor = np.array([0.62, 0.64, 0.68]), np.array([0.82, 0.83, 0.85])
        clouds = rng.uniform(0.7, 1.0)
    else:
        el = np.radians(rng.uniform(*cfg.sun_elevation_deg))
        sun = np.array([1.0, 0.96, 0.88]) * rng.uniform(1.6, 2.4)
        amb = np.array([0.42, 0.48, 0.6]) * rng.uniform(0.7, 1.0)
        zen, hor = np.array([0.22, 0.42, 0.8]), np.array([0.7, 0.8, 0.92])
        clouds = rng.uniform(0.0, 0.6)
    sun_dir = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return Look(
        sun_dir,
        sun,
        amb,
        zen,
        hor,
        float(rng.uniform(*cfg.haze_m)),
        float(rng.uniform(*cfg.exposure)),
        float(rng.uniform(*cfg.contrast)),
        float(clouds),
    )


class Renderer:
    """Renders RGB and depth images of a :class:`World` through a pinhole camera.

    Args:
        world: the scene.
        camera: intrinsics and size (``T_body_cam`` is not used: poses given to
            :meth:`render` are camera poses in the world).
        cfg: render settings.
        look: lighting of this sequence.
        nthreads: ray-casting and shading threads (0 = one per core; results do not depend on it).
    """

    def __init__(self, world: World, camera: Camera, cfg: RenderConfig, look: Look, nthreads: int = 0):
        _tune_malloc()
        self.world, self.camera, self.cfg, self.look = world, camera, cfg, look
        self.nthreads = nthreads
        self._pool: ThreadPoolExecutor | None = None
        self._pool_size = 0
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3c.Tensor(world.vertices), o3c.Tensor(world.triangles))
        self.noise = NoiseBank(world.seed)
        W, H = camera.width, camera.height
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        self.uv = np.stack([u.ravel(), v.ravel()], -1)  # (H*W, 2) pixel centres at integers
        self.dirs_cam = self.pixel_rays(self.uv).astype(np.float32)  # (H*W, 3), z = 1
        self.dir_norm = np.linalg.norm(self.dirs_cam, axis=1)  # (H*W,) ray length per unit depth
        L = look
        self._ambient = L.ambient_rgb.astype(np.float32)[None]
        self._sun = L.sun_rgb.astype(np.float32)[None]
        self._haze = (L.horizon_rgb * 0.9).astype(np.float32)[None]
        # tone curve 1 - exp(-k x), gamma 1/2.2, contrast about mid grey, in 0..255
        x = np.arange(int(_LUT_MAX * _LUT_SCALE) + 1, dtype=np.float64) / _LUT_SCALE
        c = np.power(1.0 - np.exp(-x * 1.35 * L.exposure), 1 / 2.2)
        self._lut = (np.clip(0.5 + (c - 0.5) * L.contrast, 0, 1) * 255).astype(np.float32)
        self.fx = float(camera.K[0, 0])
        r = np.hypot((u - (W - 1) / 2) / (W / 2), (v - (H - 1) / 2) / (H / 2)).ravel() / np.sqrt(2)
        self.vignette = (1.0 - cfg.vignetting * r**2).astype(np.float32)[:, None]  # (H*W, 1)
        self._vignette3 = np.repeat(self.vignette, 3, axis=1)  # (H*W, 3), for unbroadcast products

    # ------------------------------------------------------------------ geometry

    def pixel_rays(self, uv: np.ndarray) -> np.ndarray:
        """Camera-frame ray directions (N, 3) with z = 1 through pixel coordinates uv (N, 2)."""
        K = self.camera.K
        x = (uv[:, 0] - K[0, 2] - K[0, 1] * (uv[:, 1] - K[1, 2]) / K[1, 1]) / K[0, 0]
        y = (uv[:, 1] - K[1, 2]) / K[1, 1]
        return np.stack([x, y, np.ones_like(x)], -1)

    def cast(self, T_Wc: np.ndarray, dirs_cam: np.ndarray, t: float = 0.0) -> dict[str, np.ndarray]:
        """Cast rays (N, 3) of camera pose T_Wc (4, 4) at time t (s) against the static scene and the cars.

        Returns arrays of shape (N,) / (N, 3): ``t`` (float32 depth along camera z for rays
        with z = 1, inf for the sky), ``mat`` (uint8 material code), ``obj`` (object index),
        ``normal`` (float32 world unit normals), ``origin`` (3,) and ``dirs`` (float32 world
        ray directions).
        """
        R, o = T_Wc[:3, :3], T_Wc[:3, 3]
        rays = np.empty((len(dirs_cam), 6), dtype=np.float32)
        rays[:, :3] = o
        dc = np.asarray(dirs_cam, dtype=np.float32)
        R32 = R.astype(np.float32)
        for a in range(3):  # d = R @ d_cam per ray, written column by column (a strided matmul is slow)
            rays[:, 3 + a] = dc[:, 0] * R32[a, 0] + dc[:, 1] * R32[a, 1] + dc[:, 2] * R32[a, 2]
        ans = self.scene.cast_rays(o3c.Tensor.from_numpy(rays), nthreads=self.nthreads)
        th = ans["t_hit"].numpy()
        prim = ans["primitive_ids"].numpy()
        normal = ans["primitive_normals"].numpy()
        hit = prim != _INVALID
        prim_hit = prim[hit]
        mat = np.full(len(rays), Mat.SKY, dtype=np.uint8)
        obj = np.zeros(len(rays), dtype=np.int32)
        mat[hit] = self.world.tri_mat[prim_hit]
        obj[hit] = self.world.tri_obj[prim_hit]
        d = rays[:, 3:]
        self._cast_cars(T_Wc, d, t, th, mat, obj, normal)
        return {"t": th, "mat": mat, "obj": obj, "normal": normal, "origin": o, "dirs": d}

    def _cast_cars(self, T_Wc, d, t, th, mat, obj, normal) -> None:
        """Intersect the moving cars' boxes, updating the hit arrays in place."""
        cars = self.world.moving
        if len(cars) == 0:
            return
        o = T_Wc[:3, 3]
        cx, cy, yaw = cars.pose(t)
        near = np.hypot(cx - o[0], cy - o[1]) < 90.0
        full = len(d) == len(self.dirs_cam)
        W, H = self.camera.width, self.camera.height
        T_cW = np.linalg.inv(T_Wc)
        for k in np.nonzero(near)[0]:
            z0 = float(self.world.terrain.height(cx[k], cy[k]))
            c, s = np.cos(yaw[k]), np.sin(yaw[k])
            hl, hw = cars.half_len[k], cars.half_wid[k]
            idx = None
            if full:  # only the rays inside the car's image bounding box
                corners = np.array(
                    [
                        [cx[k] + c * a - s * b, cy[k] + s * a + c * b, z0 + zz]
                        for a in (-hl, hl)
                        for b in (-hw, hw)
                        for zz in (0.0, 1.5)
                    ]
                )
                pc = corners @ T_cW[:3, :3].T + T_cW[:3, 3]
                if (pc[:, 2] <= 0.05).all():
                    continue
                if (pc[:, 2] > 0.05).all():
                    px = pc[:, :2] / pc[:, 2:] * [self.camera.K[0, 0], self.camera.K[1, 1]] + self.camera.K[:2, 2]
                    u0, v0 = np.floor(px.min(0)).astype(int) - 1
                    u1, v1 = np.ceil(px.max(0)).astype(int) + 1
                    u0, u1 = max(u0, 0), min(u1, W - 1)
                    v0, v1 = max(v0, 0), min(v1, H - 1)
                    if u0 > u1 or v0 > v1:
                        continue
                    uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
                    idx = (vv * W + uu).ravel()
            if idx is None:
                idx = np.arange(len(d))
            dl = d[idx]
            # ray in the car frame (x along the car, z up)
            ol = np.array(
                [c * (o[0] - cx[k]) + s * (o[1] - cy[k]), -s * (o[0] - cx[k]) + c * (o[1] - cy[k]), o[2] - z0]
            )
            dlx = c * dl[:, 0] + s * dl[:, 1]
            dly = -s * dl[:, 0] + c * dl[:, 1]
            dlz = dl[:, 2]
            D = np.stack([dlx, dly, dlz], -1)
            D = np.where(np.abs(D) < 1e-12, 1e-12, D)
            for fa, fb, za, zb, m in _DYN_PARTS:
                lo = np.array([-hl * fa, -hw * fb, za])
                hi = np.array([hl * fa, hw * fb, zb])
                t1 = (lo - ol) / D
                t2 = (hi - ol) / D
                tmin_ax = np.minimum(t1, t2)
                tmin = tmin_ax.max(1)
                tmax = np.maximum(t1, t2).min(1)
                ok = (tmax >= tmin) & (tmin > 0.05) & (tmin < th[idx])
                if not ok.any():
                    continue
                sel = idx[ok]
                ax = tmin_ax[ok].argmax(1)
                sign = -np.sign(D[ok, ax])
                nl = np.zeros((len(sel), 3))
                nl[np.arange(len(sel)), ax] = sign
                th[sel] = tmin[ok]
                mat[sel] = m
                obj[sel] = cars.obj[k]
                normal[sel] = np.stack([c * nl[:, 0] - s * nl[:, 1], s * nl[:, 0] + c * nl[:, 1], nl[:, 2]], -1)

    # ------------------------------------------------------------------ shading

    def render(self, T_Wc: np.ndarray, t: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Render one frame.

        The shading runs in ``nthreads`` threads (0 = one per core) over interleaved pixel sets
        (numpy releases the GIL inside its loops); every pixel's colour depends only on its own
        hit, so the output does not depend on the thread count.

        Args:
            T_Wc: (4, 4) camera pose in the world.
            t: time, seconds (moving cars).
            rng: generator of this frame's sensor noise.
        Returns:
            rgb (H, W, 3) uint8 and depth (H, W) float32 metres along the camera z axis (0 = sky).
        """
        H, W = self.camera.height, self.camera.width
        hit = self.cast(T_Wc, self.dirs_cam, t)
        th, d = hit["t"], hit["dirs"]
        valid = np.isfinite(th)
        vi = np.nonzero(valid)[0]
        si = np.nonzero(~valid)[0]
        # Camera-facing normals and the sun and glow terms for all pixels at once: the (N, 3) @ (3,)
        # products go through BLAS, whose rounding can depend on the batch, so they are not split.
        # (channel by channel, the same values as the (M, 3) expressions, without slow broadcasts)
        n = hit["normal"][vi]
        dn = self.dir_norm[vi]
        cosv = n[:, 0] * (d[vi, 0] / dn) + n[:, 1] * (d[vi, 1] / dn) + n[:, 2] * (d[vi, 2] / dn)
        flip = np.nonzero(cosv > 0)[0]
        n[flip] = -n[flip]  # face the camera
        lam = np.clip(n @ self.look.sun_dir.astype(np.float32), 0.0, None)
        sky_dir = np.empty((len(si), 3), dtype=np.float32)  # unit view directions of the sky pixels
        dn = self.dir_norm[si]
        for c in range(3):
            np.divide(d[si, c], dn, out=sky_dir[:, c])
        glow = sky_dir @ self.look.sun_dir
        col = np.empty((len(th), 3), dtype=np.float32)
        k = max(1, min(int(self.nthreads) or _cores(), len(vi) // 2048 + 1))

        def shade(j: int) -> None:
            sl = slice(j, None, k)
            self._shade_hits(hit, vi[sl], n[sl], cosv[sl], lam[sl], col)
            if len(si):
                col[si[sl]] = self._sky(sky_dir[sl], glow[sl])

        # this frame's sensor noise is drawn in one call (the same draws for any thread count); with
        # several threads a worker draws it (numpy's generator releases the GIL) beside the shading
        draw = partial(rng.standard_normal, (len(th), 3), dtype=np.float32)
        noise_fut = self._executor(k).submit(draw) if k > 1 else None
        futures = [self._executor(k).submit(shade, j) for j in range(1, k)]
        shade(0)
        for fut in futures:
            fut.result()
        noise = draw() if noise_fut is None else noise_fut.result()
        # tone curve and contrast through a lookup table, then vignetting and noise, over row bands
        rgb = np.empty((H * W, 3), dtype=np.uint8)
        rows = np.linspace(0, H, k + 1).round().astype(int) * W

        def tone(j: int) -> None:
            sl = slice(rows[j], rows[j + 1])
            q = np.minimum(col[sl] * np.float32(_LUT_SCALE), np.float32(len(self._lut) - 1)).astype(np.int32)
            out = self._lut[q] * self._vignette3[sl]
            out += noise[sl] * np.float32(self.cfg.sensor_noise * 255)
            rgb[sl] = np.clip(out + 0.5, 0, 255).astype(np.uint8)
            depth[sl] = np.where(valid[sl], th[sl], 0.0)

        depth = np.empty(H * W, dtype=np.float32)
        futures = [self._executor(k).submit(tone, j) for j in range(1, k)]
        tone(0)
        for fut in futures:
            fut.result()
        return rgb.reshape(H, W, 3), depth.reshape(H, W)

    def _executor(self, k: int) -> ThreadPoolExecutor:
        """k worker threads (k - 1 shading shares beside the calling thread's, and the noise draw)."""
        if self._pool is None or self._pool_size < k:
            if self._pool is not None:
                self._pool.shutdown()
            self._pool = ThreadPoolExecutor(max_workers=k, thread_name_prefix="bevfg-shade")
            self._pool_size = k
        return self._pool

    def _shade_hits(self, hit, vi, n, cosv, lam, col) -> None:
        """Colour (before tone mapping) of the hit pixels vi (M,) into col (H*W, 3), in place.

        n: (M, 3) camera-facing unit normals; cosv: (M,) cosine between the hit normal and the
        ray; lam: (M,) Lambert factor of the sun.
        """
        th, d = hit["t"], hit["dirs"]
        dist = th[vi] * self.dir_norm[vi]  # metres along the ray
        o = hit["origin"].astype(np.float32)
        t_v = th[vi]
        x, y, z = (o[a] + d[vi, a] * t_v for a in range(3))  # hit points, world frame
        # pixel footprint on the surface, metres (geometric mean of the two axes)
        fp = dist / self.fx / np.sqrt(np.maximum(np.abs(cosv), 0.05))
        albedo = self._albedo(x, y, z, n, fp, hit["mat"][vi], hit["obj"][vi])
        sky_up = np.float32(0.6) + np.float32(0.4) * n[:, 2]
        fog = np.exp(-dist / np.float32(self.look.haze_m))
        out = np.empty_like(albedo)
        for c in range(3):  # channel by channel: long contiguous loops instead of (M, 3) broadcasts
            amb, sun, haze = self._ambient[0, c], self._sun[0, c], self._haze[0, c]
            light = amb * sky_up + sun * lam
            out[:, c] = (albedo[:, c] * light - haze) * fog + haze
        col[vi] = out

    def _sky(self, d: np.ndarray, sun_cos: np.ndarray) -> np.ndarray:
        """Sky colour (M, 3) of unit world directions d (M, 3); sun_cos (M,) = d . sun direction."""
        L = self.look
        up = np.clip(d[:, 2], 0.0, 1.0)[:, None]
        c = L.horizon_rgb + (L.zenith_rgb - L.horizon_rgb) * np.sqrt(up)
        glow = np.clip(sun_cos, 0, 1)[:, None] ** 64
        c = c + glow * 0.6 * L.sun_rgb / max(L.sun_rgb.max(), 1e-3)
        if L.clouds > 0:
            z = np.maximum(d[:, 2], 0.03)
            cx, cy = (d[:, 0] / z * 300).astype(np.float32), (d[:, 1] / z * 300).astype(np.float32)
            cl = self.noise.fbm(cx, cy, 400.0, 4, channel=60) * 0.5 + 0.5
            cover = smoothstep(1.0 - L.clouds, 1.0 - L.clouds + 0.35, cl)[:, None]
            c = c * (1 - cover) + cover * np.array([0.92, 0.92, 0.94])
        return (c * 1.25).astype(np.float32)

    def _albedo(self, x, y, z, n, fp, mat, obj) -> np.ndarray:
        """Albedo (M, 3) float32 of hit points x, y, z (M,) metres with normals n (M, 3), footprints fp (M,),
        materials mat (M,) and objects obj (M,), each material's texture evaluated on its own points."""
        out = np.empty((len(x), 3), dtype=np.float32)
        for m, fn in (
            (Mat.TERRAIN, self._terrain),
            (Mat.SLAB, self._slab),
            (Mat.KERB, self._kerb),
            (Mat.WALL, self._wall),
            (Mat.ROOF, self._roof),
            (Mat.TRUNK, self._trunk),
            (Mat.FOLIAGE, self._foliage),
            (Mat.POLE, self._plain),
            (Mat.SIGN, self._sign),
            (Mat.CAR, self._car),
            (Mat.GLASS, self._glass),
            (Mat.TYRE, self._tyre),
        ):
            i = np.nonzero(mat == m)[0]
            if len(i):
                out[i] = fn(x[i], y[i], z[i], n[i], fp[i], obj[i])
        return out

    # ---- ground

    def _asphalt(self, x, y, fp, base):
        """Asphalt: coarse tone, aggregate at 1 m .. 4 cm, repair patches, cracks, stains."""
        N = self.noise
        coarse = N.value(x, y, 11.0, channel=1)  # 0..1, also drives patch tone and wear
        g = base * (0.8 + 0.4 * coarse)
        g = g * (1.0 + 0.45 * N.fbm(x, y, 1.6, 3, fp, channel=2))
        g = g * (1.0 + 0.5 * N.fbm(x, y, 0.12, 2, fp, channel=3))
        # repair patches: blotches of a different tone with sharp-ish edges
        patch = smoothstep(0.7, 0.72, N.value(x, y, 6.0, channel=40))
        g = g * (1.0 + patch * np.where(coarse > 0.5, np.float32(-0.25), np.float32(0.3)))
        # cracks: thin lines where a noise field crosses mid level, only in worn areas
        cn = N.value(x, y, 3.5, channel=42) - np.float32(0.5)
        crack = soft_band(cn, 0.012, fp * 0.3) * smoothstep(0.6, 0.75, coarse)
        g = g * (1.0 - 0.5 * crack)
        # oil stains
        stain = smoothstep(0.8, 0.86, N.value(x, y, 2.5, channel=44))
        return g * (1.0 - 0.3 * stain)

    def _terrain(self, x, y, z, n, fp, obj):
        W = self.world
        R = W.roads
        i, du = R.xr.nearest(x.astype(np.float64))
        j, dv = R.yr.nearest(y.astype(np.float64))
        hx, hy = R.xr.half_width[i], R.yr.half_width[j]
        inx, iny = np.abs(du) <= hx, np.abs(dv) <= hy
        on_road = inx | iny
        out = np.empty((len(x), 3), dtype=np.float32)
        # fields outside the city / between kerbs and slabs: grass and dirt
        f = np.nonzero(~on_road)[0]
        if len(f):
            out[f] = self._grass(x[f], y[f], fp[f])
        r = np.nonzero(on_road)[0]
        if not len(r):
            return out
        x, y, fp = x[r], y[r], fp[r]
        i, j, du, dv, hx, hy, inx, iny = i[r], j[r], du[r], dv[r], hx[r], hy[r], inx[r], iny[r]
        along_x = inx & ~iny  # on an x-road (runs along y), outside crossings
        u = np.where(along_x, du, dv).astype(np.float32)  # lateral offset from the centre line
        a = np.where(along_x, y, x).astype(np.float32)  # along-road coordinate
        lanes = np.where(along_x, R.xr.lanes[i], R.yr.lanes[j])
        lw = np.where(along_x, R.xr.lane_w[i], R.yr.lane_w[j]).astype(np.float32)
        road_id = np.where(along_x, i, 1000 + j)
        base = (0.2 + 0.12 * hash_unit(road_id, W.seed)).astype(np.float32)
        g = self._asphalt(x, y, fp, base)
        crossing = inx & iny
        lane_road = ~crossing
        au = np.abs(u)
        # tyre tracks: darker bands either side of each lane centre
        lc = (np.floor(au / lw) + 0.5) * lw
        track = np.exp(-(((np.abs(au - lc) - 0.8) / 0.35) ** 2)) * (au < lanes * lw)
        g = g * (1.0 - 0.13 * track * lane_road)
        # markings
        wear = 0.65 + 0.35 * self.noise.value(x, y, 1.7, channel=45)  # worn paint
        dash9 = (np.mod(a, 9.0) < 3.0).astype(np.float32)
        dash12 = (np.mod(a, 12.0) < 4.0).astype(np.float32)
        two = lanes > 1
        centre = np.where(two, soft_band(au - 0.14, 0.06, fp), soft_band(au, 0.06, fp) * dash9)
        divider = soft_band(au - lw, 0.06, fp) * dash12 * two
        edge = soft_band(au - lanes * lw, 0.07, fp)
        park = (au > lanes * lw) & (au < lanes * lw + PARK_W)
        slots = soft_band(np.mod(a + 3.0, 6.0) - 3.0, 0.06, fp) * park
        mark = np.maximum.reduce([centre, divider, edge, slots]) * lane_road
        # zebra crossings and stop lines beside crossings
        e = np.where(along_x, np.abs(dv) - hy, np.abs(du) - hx).astype(np.float32)
        in_lanes = au < lanes * lw
        zebra = ((e > 1.0) & (e < 4.0) & in_lanes) * soft_band(np.mod(u, 1.2) - 0.6, 0.3, fp)
        approach = np.where(along_x, u * np.sign(-dv) > 0, u * np.sign(-du) < 0)
        stop = soft_band(e - 4.9, 0.2, fp) * in_lanes * approach
        mark = np.maximum.reduce([mark, zebra * lane_road, stop * lane_road]) * wear
        yellow = hash_unit(W.seed, 77) < 0.3
        centre_col = np.array([0.85, 0.68, 0.15] if yellow else [0.85, 0.85, 0.82], dtype=np.float32)
        # manholes on a 14 m lattice (35 % of the cells), shaded only within ~0.5 m of their centres
        ci, cj = np.floor(x / 14.0), np.floor(y / 14.0)
        h = np.nonzero(hash_unit(ci, cj, 7) < 0.35)[0]
        ci, cj = ci[h], cj[h]
        mx = (ci + 0.2 + 0.6 * hash_unit(ci, cj, 5)) * 14.0
        my = (cj + 0.2 + 0.6 * hash_unit(ci, cj, 6)) * 14.0
        rr = np.hypot(x[h] - mx, y[h] - my)
        near = np.nonzero(rr < 0.5 + fp[h])[0]  # hole and ring are exactly 0 beyond 0.44 m + fp / 2
        h, mx, my, rr = h[near], mx[near], my[near], rr[near]
        hx_, hy_, hfp = x[h], y[h], fp[h]
        hole = soft_band(rr, 0.4, hfp)
        ring = soft_band(rr - 0.4, 0.04, hfp)
        grid = 0.5 + 0.5 * np.sign(np.sin((hx_ - mx) * 25.0) * np.sin((hy_ - my) * 25.0))
        gh = g[h] * (1 - hole) + hole * (0.16 + 0.08 * grid * smoothstep(0.08, 0.03, hfp))
        g[h] = gh * (1 - 0.5 * ring)
        rgb = _outer(g, np.array([1.0, 1.0, 1.02], dtype=np.float32))
        k = np.nonzero(mark > 0)[0]  # paint, blended in only where there is some
        mcol = np.where((centre[k] > 0.5)[:, None] & lane_road[k, None], centre_col, np.float32(0.85))
        mk = mark[k, None]
        rgb[k] = rgb[k] * (1 - mk) + mk * mcol
        out[r] = rgb
        return out

    def _grass(self, x, y, fp):
        """Grass with clumps at several scales and patches of bare dirt."""
        N = self.noise
        g = 1.0 + 0.35 * N.fbm(x, y, 5.0, 2, fp, channel=10) + 0.35 * N.fbm(x, y, 0.35, 3, fp, channel=11)
        col = _outer(g, np.array([0.16, 0.3, 0.09], np.float32))
        dirt = smoothstep(0.62, 0.75, N.value(x, y, 7.0, channel=13))
        dcol = _outer(1.0 + 0.3 * N.fbm(x, y, 0.4, 2, fp, channel=14), np.array([0.36, 0.29, 0.2], np.float32))
        return _scale_rows(col, 1 - dirt) + _scale_rows(dcol, dirt)

    def _slab(self, x, y, z, n, fp, obj):
        R = self.world.roads
        N = self.noise
        xd, yd = x.astype(np.float64), y.astype(np.float64)
        i = np.clip(np.searchsorted(R.xr.pos, xd) - 1, 0, len(R.xr.pos) - 2)
        j = np.clip(np.searchsorted(R.yr.pos, yd) - 1, 0, len(R.yr.pos) - 2)
        x0 = R.xr.pos[i] + R.xr.half_width[i]
        x1 = R.xr.pos[i + 1] - R.xr.half_width[i + 1]
        y0 = R.yr.pos[j] + R.yr.half_width[j]
        y1 = R.yr.pos[j + 1] - R.yr.half_width[j + 1]
        de = np.minimum.reduce([xd - x0, x1 - xd, yd - y0, y1 - yd]).astype(np.float32)
        out = np.empty((len(x), 3), dtype=np.float32)
        # each texture is evaluated only on its own pixels (all of them are per-point functions)
        kerb = de < 0.25
        inner = de >= R.pavement_w
        pv = np.nonzero(~(kerb | inner))[0]
        if len(pv):
            out[pv] = self._pavement(x[pv], y[pv], fp[pv])
        kb = np.nonzero(kerb)[0]
        if len(kb):
            kerbstone = 0.62 * (1.0 + 0.1 * N.fbm(x[kb], y[kb], 0.3, 2, fp[kb], channel=22))
            out[kb] = _outer(kerbstone, np.ones(3, np.float32))
        ii = np.nonzero(inner)[0]
        if len(ii):
            kind = self.world.block_kind[i[ii], j[ii]]
            gi = ii[kind == 0]  # lawn
            if len(gi):
                out[gi] = self._grass(x[gi], y[gi], fp[gi])
            gv = ii[kind == 1]  # gravel
            if len(gv):
                gr = 0.45 * (1.0 + 0.5 * N.fbm(x[gv], y[gv], 0.06, 3, fp[gv], channel=23))
                out[gv] = _outer(gr, np.array([1.0, 0.92, 0.8], np.float32))
            pz = ii[(kind != 0) & (kind != 1)]  # plaza slabs with joints every 2 m
            if len(pz):
                xp, yp, fpp = x[pz], y[pz], fp[pz]
                big = 2.0
                joint = np.maximum(
                    soft_band(np.mod(xp + 1.0, big) - 1.0, 0.02, fpp), soft_band(np.mod(yp + 1.0, big) - 1.0, 0.02, fpp)
                )
                pl = 0.58 * (1.0 + 0.2 * N.fbm(xp, yp, 1.5, 4, fpp, channel=24)) * (1 - 0.5 * joint)
                out[pz] = _outer(pl, np.ones(3, np.float32))
        return out

    def _pavement(self, x, y, fp):
        """Pavement tiles (size and tint per world) in running bond with grout, (M, 3)."""
        N = self.noise
        seed = self.world.seed
        ts = np.float32(0.3 + 0.35 * hash_unit(seed, 3))
        row = np.floor(y / ts)
        xs = x / ts + 0.5 * np.mod(row, 2)
        col_i = np.floor(xs)
        fxs, fys = xs - col_i - 0.5, y / ts - row - 0.5
        grout = np.maximum(soft_band(np.abs(fxs) - 0.5, 0.04, fp / ts), soft_band(np.abs(fys) - 0.5, 0.04, fp / ts))
        tile = 0.5 + 0.12 * (hash_unit(col_i, row, seed) - 0.5) * 2
        tile = (
            tile * (1.0 + 0.15 * N.fbm(x, y, 0.25, 3, fp, channel=20)) * (1.0 + 0.2 * N.fbm(x, y, 6.0, 2, channel=21))
        )
        tint = np.array([1.0, 0.97, 0.92], dtype=np.float32) * (0.85 + 0.3 * hash_unit(seed, 4))
        return _outer(tile * (1 - 0.45 * grout), tint)

    def _kerb(self, x, y, z, n, fp, obj):
        g = 0.55 * (1.0 + 0.15 * self.noise.fbm(x + y, z * 3.0, 0.3, 3, fp, channel=25))
        return _outer(g, np.ones(3, np.float32)).astype(np.float32)

    # ---- objects

    def _params(self, obj):
        return self.world.params[obj]

    def _wall(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        N = self.noise
        tx, ty = -n[:, 1].astype(np.float32), n[:, 0].astype(np.float32)
        u = x * tx + y * ty
        zr = z - self.world.terrain.height(x, y).astype(np.float32) - self.world.roads.kerb_h
        floor_h, win, ww, wh, style = P[:, 3], P[:, 4], P[:, 5], P[:, 6], P[:, 7]
        base = _scale_rows(
            P[:, :3], 1.0 + 0.12 * N.fbm(u, z, 2.0, 2, fp, channel=30) + 0.1 * N.fbm(u, z, 0.3, 2, fp, channel=31)
        )
        # bricks for style 2 (mortar lines fade out once a brick course is under ~3 pixels)
        b = np.nonzero(style == 2)[0]
        if len(b):
            zb, fpb = z[b], fp[b]
            brick_row = np.floor(zb / 0.075)
            bu = u[b] / 0.24 + 0.5 * np.mod(brick_row, 2)
            mortar = np.maximum(
                soft_band(np.mod(zb, 0.075) - 0.0375, 0.006, fpb * 0.5), soft_band(bu - np.round(bu), 0.02, fpb / 0.24)
            )
            mortar = np.clip(1.2 - 0.6 * (fpb / 0.02), 0, 1) * (1 - mortar)
            base[b] = base[b] * (1 - 0.25 * mortar[:, None])
        fl = np.floor(zr / floor_h)
        fu = u / win - np.floor(u / win) - 0.5
        fz = zr / floor_h - fl
        is_win = soft_band(fu, ww / 2, fp / win) * soft_band(fz - 0.55, wh / 2, fp / floor_h) * (fl >= 1)
        shop = (fl == 0) * soft_band(fz - 0.45, 0.3, fp / floor_h) * soft_band(fu, 0.42, fp / win) * (style != 1)
        glass_amt = np.maximum(is_win, shop)
        frame = soft_band(fu, ww / 2 + 0.08, fp / win) * soft_band(fz - 0.55, wh / 2 + 0.06, fp / floor_h) * (fl >= 1)
        c = _scale_rows(base, 1 - 0.3 * (frame - is_win).clip(0, 1))
        # window and shop glass, blended in only where there is some
        g = np.nonzero(glass_amt > 0)[0]
        refl = 0.08 + 0.25 * hash_unit(np.floor(u[g] / win[g]), fl[g], obj[g])
        glass = refl[:, None] * np.array([0.85, 0.95, 1.1], np.float32)
        ga = glass_amt[g, None]
        c[g] = c[g] * (1 - ga) + ga * glass
        return c.astype(np.float32, copy=False)

    def _roof(self, x, y, z, n, fp, obj):
        g = 0.35 * (1.0 + 0.2 * self.noise.fbm(x, y, 1.0, 3, fp, channel=32))
        return _outer(g, np.array([1.0, 0.98, 0.95], np.float32)).astype(np.float32)

    def _trunk(self, x, y, z, n, fp, obj):
        g = 1.0 + 0.3 * self.noise.fbm(x * 3 + y * 3, z, 0.3, 3, fp, channel=33)
        return _outer(g, np.array([0.3, 0.22, 0.15], np.float32)).astype(np.float32)

    def _foliage(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        N = self.noise
        a = x + 0.5 * z
        b = y - 0.6 * z
        leaf = 1.0 + 0.5 * N.fbm(a, b, 0.5, 3, fp, channel=34)
        return _scale_rows(P[:, :3], leaf).clip(0, 1).astype(np.float32)

    def _plain(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        return _scale_rows(P[:, :3], 1.0 + 0.1 * self.noise.fbm(x + y, z, 0.5, 2, fp, channel=36)).astype(np.float32)

    def _sign(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        tx, ty = -n[:, 1].astype(np.float32), n[:, 0].astype(np.float32)
        u = x * tx + y * ty
        band = soft_band(np.mod(z * 4.0 + u * 2.0, 1.0) - 0.5, 0.2, fp * 4) * (P[:, 3] == 1)
        return (P[:, :3] * (1 - band[:, None]) + band[:, None] * 0.9).astype(np.float32)

    def _car(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        g = 1.0 + 0.06 * self.noise.fbm(x + y, z, 0.5, 2, fp, channel=37)
        top = np.clip(n[:, 2], 0, 1).astype(np.float32)
        return _scale_rows(P[:, :3], g * (1 + 0.2 * top)).clip(0, 1).astype(np.float32)

    def _glass(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        top = (n[:, 2] > 0.5)[:, None]
        g = 0.07 + 0.1 * self.noise.value(x + y, z, 1.0, channel=38)
        glass = g[:, None] * np.array([0.9, 0.95, 1.05], np.float32)
        return np.where(top, P[:, :3], glass).astype(np.float32)

    def _tyre(self, x, y, z, n, fp, obj):
        return np.full((len(x), 3), 0.05, dtype=np.float32)

"""Ray-cast rendering: one Open3D ray per pixel, procedural shading in vectorised numpy.

Per frame: build the rays of the camera pose (``K^-1 [u, v, 1]`` rotated into the
world, so the hit distance ``t`` is the depth along the camera z axis), cast them once
against the static mesh (Open3D ``RaycastingScene``), intersect the moving cars
analytically (oriented boxes, only over their image bounding boxes), then shade every
hit from its material: albedo from procedural textures evaluated at the hit point with
footprint-based anti-aliasing, Lambert sun (times its visibility: a shadow ray towards the sun
per lit hit, against the mesh and the cars, when ``render.shadows``) + ambient light, haze, sky;
then the camera (:mod:`bevfg.sim.effects`): motion blur over the shutter time, white balance,
exposure, tone curve and gamma, vignetting, grey or colour, sensor noise, JPEG compression.

The textures live in :mod:`bevfg.sim.materials`. Speed: the cast runs in one thread per
core; the hit pixels are grouped by material, and their albedo is shared between the calling
thread and helper processes (:mod:`bevfg.sim.workers`; shading threads lose more to the GIL
than they gain); every pixel's colour is a function of its own hit only, so the bytes do not
depend on the number of cores; glibc is asked to keep freed heap memory (the many
short-lived arrays otherwise cost page faults).
"""

from __future__ import annotations

import warnings
from concurrent.futures import ThreadPoolExecutor
from functools import partial

import numpy as np

from bevfg.sim import workers as _workers
from bevfg.sim.config import RenderConfig
from bevfg.sim.effects import GREY_WEIGHTS, Effects, blur_flow, jpeg_roundtrip, motion_blur
from bevfg.sim.look import Look
from bevfg.sim.materials import Materials
from bevfg.sim.mesh import Mat
from bevfg.sim.noise import smoothstep
from bevfg.sim.o3d import o3c, o3d
from bevfg.sim.rows import put_rows, tune_malloc
from bevfg.sim.shadows import sunlit
from bevfg.sim.traffic import cast_cars
from bevfg.sim.workers import AlbedoWorkers
from bevfg.sim.world import World
from bevfg.types import Camera

_LUT_SCALE = 1024.0  # tone-curve table entries per unit of linear radiance
_LUT_MAX = 8.0  # linear radiance saturates here


class Renderer:
    """Renders RGB and depth images of a :class:`World` through a pinhole camera.

    Args:
        world: the scene.
        camera: intrinsics and size (``T_body_cam`` is not used: poses given to
            :meth:`render` are camera poses in the world).
        cfg: render settings.
        look: lighting of this sequence.
        nthreads: cores to use (0 = all): ray-casting threads, and the calling thread plus
            ``nthreads - 1`` helper processes for the albedo (see :meth:`render`). The output
            does not depend on it.
        helpers: helper processes started earlier by :func:`bevfg.sim.workers.start_helpers` (they get this
            world); None: started at the first frame that needs them.
        effects: camera effects of this sequence; None: none (``cfg.vignetting``, ``cfg.sensor_noise``).
        grey: render one grey channel (luminance) instead of RGB.
    """

    def __init__(
        self,
        world: World,
        camera: Camera,
        cfg: RenderConfig,
        look: Look,
        nthreads: int = 0,
        helpers: AlbedoWorkers | None = None,
        effects: Effects | None = None,
        grey: bool = False,
    ):
        tune_malloc()
        self.world, self.camera, self.cfg, self.look = world, camera, cfg, look
        if effects is None:
            effects = Effects(1.0, 1.0, (1.0, 1.0, 1.0), cfg.vignetting, cfg.sensor_noise, 0.0, 0.0, 0)
        self.effects, self.grey = effects, bool(grey)
        E = effects
        gain = np.array(E.wb_gain, dtype=np.float32)
        # linear colour -> tone-table index: white balance (and the grey weights) times the table scale
        self._wb = None if (gain == 1).all() else (gain * np.float32(_LUT_SCALE)).astype(np.float32)
        self._grey_w = (GREY_WEIGHTS * gain * np.float32(_LUT_SCALE)).astype(np.float32)
        self.nthreads = nthreads
        self._pool: ThreadPoolExecutor | None = None
        self._workers: AlbedoWorkers | None = None
        self._workers_failed = False
        self._closed_workers_cpu_s = 0.0  # CPU seconds of helper processes already stopped
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3c.Tensor(world.vertices), o3c.Tensor(world.triangles))
        self.materials = Materials(world)
        W, H = camera.width, camera.height
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        self.uv = np.stack([u.ravel(), v.ravel()], -1)  # (H*W, 2) pixel centres at integers
        self.dirs_cam = self.pixel_rays(self.uv).astype(np.float32)  # (H*W, 3), z = 1
        self._dirs_cam_cols = np.ascontiguousarray(self.dirs_cam.T)  # (3, H*W)
        # per triangle, plus a last entry for rays that hit none
        self._tri_mat = np.append(world.tri_mat, Mat.SKY).astype(np.uint8)
        self._tri_obj = np.append(world.tri_obj, 0).astype(np.int32)
        self.dir_norm = np.linalg.norm(self.dirs_cam, axis=1)  # (H*W,) ray length per unit depth
        L = look
        self._ambient = L.ambient_rgb.astype(np.float32)[None]
        self._sun = L.sun_rgb.astype(np.float32)[None]
        self._haze = (L.horizon_rgb * 0.9).astype(np.float32)[None]
        # tone curve 1 - exp(-k x), gamma 1/2.2, contrast about mid grey, in 0..255
        x = np.arange(int(_LUT_MAX * _LUT_SCALE) + 1, dtype=np.float64) / _LUT_SCALE
        c = np.power(1.0 - np.exp(-x * 1.35 * L.exposure * E.exposure), 1 / 2.2 * E.gamma)
        self._lut = (np.clip(0.5 + (c - 0.5) * L.contrast, 0, 1) * 255).astype(np.float32)
        self.fx = float(camera.K[0, 0])
        r = np.hypot((u - (W - 1) / 2) / (W / 2), (v - (H - 1) / 2) / (H / 2)).ravel() / np.sqrt(2)
        self.vignette = (1.0 - E.vignetting * r**2).astype(np.float32)[:, None]  # (H*W, 1)
        self._vignette3 = np.repeat(self.vignette, 3, axis=1)  # (H*W, 3), for unbroadcast products
        if helpers is not None:
            if helpers.capacity == len(self.dirs_cam):
                helpers.set_world(world)
                self._workers = helpers
            else:
                helpers.close()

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
        if dirs_cam is self.dirs_cam:
            dc = self._dirs_cam_cols
        else:
            dc = np.asarray(dirs_cam, dtype=np.float32).T
        R32 = R.astype(np.float32)
        rays = np.empty((len(dirs_cam), 6), dtype=np.float32)
        d = np.empty((len(dirs_cam), 3), dtype=np.float32)
        for a in range(3):  # d = R @ d_cam per ray, column by column (a strided matmul is slow)
            d[:, a] = rays[:, 3 + a] = dc[0] * R32[a, 0] + dc[1] * R32[a, 1] + dc[2] * R32[a, 2]
            rays[:, a] = o[a]
        ans = self.scene.cast_rays(o3c.Tensor.from_numpy(rays), nthreads=self.nthreads)
        th = ans["t_hit"].numpy()
        normal = ans["primitive_normals"].numpy()
        # material and object per ray: a miss (primitive id INVALID_ID = 0xFFFFFFFF, -1 as int32) takes the
        # tables' last entry
        prim = ans["primitive_ids"].numpy().view(np.int32)
        mat = self._tri_mat.take(prim)
        obj = self._tri_obj.take(prim)
        full = len(d) == len(self.dirs_cam)  # every pixel: only each car's image box needs testing
        cast_cars(self.world.moving, self.world.terrain, self.camera, T_Wc, d, t, (th, mat, obj, normal), full)
        return {"t": th, "mat": mat, "obj": obj, "normal": normal, "origin": o, "dirs": d, "time": t}

    # ------------------------------------------------------------------ shading

    def render(
        self, T_Wc: np.ndarray, t: float, rng: np.random.Generator, T_Wc_open: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Render one frame.

        With ``nthreads`` cores (0 = all): the ray cast runs in that many threads; the albedo,
        most of the shading, is shared between this thread and ``nthreads - 1`` helper processes
        (:mod:`bevfg.sim.workers`; threads would spend more time handing each other the GIL than
        they gain); a worker thread draws the sensor noise meanwhile and tones half of the image.
        Every pixel's colour depends only on its own hit, so the output does not depend on
        ``nthreads``.

        Args:
            T_Wc: (4, 4) camera pose in the world.
            t: time, seconds (moving cars).
            rng: generator of this frame's sensor noise.
            T_Wc_open: (4, 4) camera pose when the shutter opened (motion blur along the image motion
                from it to T_Wc, where the effects have a shutter time); None: no blur.
        Returns:
            image (H, W, 3) uint8 RGB, or (H, W) uint8 grey, and depth (H, W) float32 metres along
            the camera z axis (0 = sky).
        """
        H, W = self.camera.height, self.camera.width
        hit = self.cast(T_Wc, self.dirs_cam, t)
        th = hit["t"]
        # this frame's sensor noise, drawn in one call (the same draws for any thread count); with
        # several cores a worker thread draws it (numpy's generator releases the GIL) beside the shading
        bands = 2 if self._ncores() > 1 else 1
        draw = partial(rng.standard_normal, (len(th), 1 if self.grey else 3), dtype=np.float32)
        noise_fut = self._executor().submit(draw) if bands > 1 else None
        valid = np.isfinite(th)
        col = self._shade(hit, valid)
        if self.effects.shutter_s > 0 and T_Wc_open is not None:
            T_open_cur = np.linalg.solve(T_Wc_open, T_Wc)  # current camera in the opening's camera frame
            flow = blur_flow(th, self.dirs_cam, self.camera.K, T_open_cur, self.effects.blur_max_px)
            col = motion_blur(col.reshape(H, W, 3), flow).reshape(H * W, 3)
        noise = draw() if noise_fut is None else noise_fut.result()
        img, depth = self._tone(col, noise, th, valid, bands)
        img = img.reshape((H, W) if self.grey else (H, W, 3))
        if self.effects.jpeg_quality:
            img = jpeg_roundtrip(img, self.effects.jpeg_quality)
        return img, depth.reshape(H, W)

    def _shade(self, hit: dict[str, np.ndarray], valid: np.ndarray) -> np.ndarray:
        """Linear colour (H*W, 3) float32, before tone mapping, of every pixel: its hit, or the sky
        where ``valid`` (H*W,) is False."""
        d = hit["dirs"]
        vi = np.nonzero(valid)[0]
        si = np.nonzero(~valid)[0]
        # Camera-facing normals and the sun and glow terms for all pixels at once: the (N, 3) @ (3,)
        # products go through BLAS, whose rounding can depend on the batch, so they are not split.
        # (channel by channel, the same values as the (M, 3) expressions, without slow broadcasts)
        n = hit["normal"].take(vi, axis=0)
        dv = d.take(vi, axis=0)
        dn = self.dir_norm[vi]
        cosv = n[:, 0] * (dv[:, 0] / dn) + n[:, 1] * (dv[:, 1] / dn) + n[:, 2] * (dv[:, 2] / dn)
        flip = np.nonzero(cosv > 0)[0]
        put_rows(n, flip, -n.take(flip, axis=0))  # face the camera
        lam = np.clip(n @ self.look.sun_dir.astype(np.float32), 0.0, None)
        col = np.empty((len(valid), 3), dtype=np.float32)
        # hit pixels grouped by material (a stable sort keeps the pixel order within a material), so
        # each texture reads contiguous slices
        mat_v = hit["mat"][vi]
        order = np.argsort(mat_v, kind="stable")
        n, dv, cosv, lam = n.take(order, axis=0), dv.take(order, axis=0), cosv[order], lam[order]
        self._shade_hits(hit, vi[order], dv, mat_v[order], n, cosv, lam, col)
        if len(si):
            sky_dir = np.empty((len(si), 3), dtype=np.float32)  # unit view directions of the sky pixels
            dn = self.dir_norm[si]
            for c in range(3):
                np.divide(d[si, c], dn, out=sky_dir[:, c])
            put_rows(col, si, self._sky(sky_dir, sky_dir @ self.look.sun_dir))
        return col

    def _tone(
        self, col: np.ndarray, noise: np.ndarray, th: np.ndarray, valid: np.ndarray, bands: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """image (H*W, 3) uint8, or (H*W,) grey, and depth (H*W,) float32 (0 = sky) of a frame's linear
        colour col (H*W, 3), sensor noise (H*W, 3) or (H*W, 1) and hit depths th (H*W,), over ``bands``
        row bands (the first here, the others in the worker thread)."""
        H, W = self.camera.height, self.camera.width
        # white balance, tone curve and contrast through a lookup table, then vignetting and noise, over
        # row bands (a few long numpy calls each: two threads do not get in each other's way here)
        rgb = np.empty((H * W,) if self.grey else (H * W, 3), dtype=np.uint8)
        depth = np.empty(H * W, dtype=np.float32)
        rows = np.linspace(0, H, bands + 1).round().astype(int) * W
        top = np.float32(len(self._lut) - 1)
        sigma = np.float32(self.effects.noise * 255)

        def tone(j: int) -> None:
            sl = slice(rows[j], rows[j + 1])
            c = col[sl]
            if self.grey:
                w = self._grey_w
                q = np.minimum(c[:, 0] * w[0] + c[:, 1] * w[1] + c[:, 2] * w[2], top).astype(np.int32)
                out = self._lut[q] * self.vignette[sl, 0]
                out += noise[sl, 0] * sigma
            else:
                q = np.minimum(c * (np.float32(_LUT_SCALE) if self._wb is None else self._wb), top).astype(np.int32)
                out = self._lut[q] * self._vignette3[sl]
                out += noise[sl] * sigma
            rgb[sl] = np.clip(out + 0.5, 0, 255).astype(np.uint8)
            depth[sl] = np.where(valid[sl], th[sl], 0.0)

        futures = [self._executor().submit(tone, j) for j in range(1, bands)]
        tone(0)
        for fut in futures:
            fut.result()
        return rgb, depth

    def _ncores(self) -> int:
        """Cores this renderer may use: nthreads, 0 meaning all."""
        return int(self.nthreads) or _workers.cores()

    def _executor(self) -> ThreadPoolExecutor:
        """The worker thread (noise draw, tone curve of half of the image)."""
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bevfg-render")
        return self._pool

    def _shade_hits(self, hit, vi, d, mat, n, cosv, lam, col) -> None:
        """Colour (before tone mapping) of the hit pixels vi (M,) into col (H*W, 3), in place.

        d: (M, 3) their world ray directions; mat: (M,) their materials, in ascending order;
        n: (M, 3) camera-facing unit normals; cosv: (M,) cosine between the hit normal and the
        ray; lam: (M,) Lambert factor of the sun.
        """
        t_v = hit["t"][vi]
        dist = t_v * self.dir_norm[vi]  # metres along the ray
        o = hit["origin"].astype(np.float32)
        x, y, z = (o[a] + d[:, a] * t_v for a in range(3))  # hit points, world frame
        # pixel footprint on the surface, metres (geometric mean of the two axes)
        fp = dist / self.fx / np.sqrt(np.maximum(np.abs(cosv), 0.05))
        if self.cfg.shadows:
            lam = sunlit(self.scene, self.world, self.look.sun_dir, lam, x, y, z, n, dist, hit, self.nthreads)
        albedo = self._albedo(x, y, z, n, fp, mat, hit["obj"][vi])
        sky_up = np.float32(0.6) + np.float32(0.4) * n[:, 2]
        fog = np.exp(-dist / np.float32(self.look.haze_m))
        out = np.empty_like(albedo)
        for c in range(3):  # channel by channel: long contiguous loops instead of (M, 3) broadcasts
            amb, sun, haze = self._ambient[0, c], self._sun[0, c], self._haze[0, c]
            light = amb * sky_up + sun * lam
            out[:, c] = (albedo[:, c] * light - haze) * fog + haze
        put_rows(col, vi, out)

    def _albedo(self, x, y, z, n, fp, mat, obj) -> np.ndarray:
        """Materials.albedo of the frame's hit points, with helper processes where there are cores for them."""
        workers = self._albedo_workers(len(x))
        if workers is not None:
            m = len(x)
            for name, a in dict(x=x, y=y, z=z, n=n, fp=fp, mat=mat, obj=obj).items():
                workers.inputs[name][:m] = a
            try:
                return workers.albedo(self.materials, m)
            except (RuntimeError, OSError) as e:  # a helper died, hung or failed: shade here from now on
                self._no_workers(e)
        return self.materials.albedo(x, y, z, n, fp, mat, obj)

    def _albedo_workers(self, m: int) -> AlbedoWorkers | None:
        """The helper processes for a frame of m hit points, started on first use; None to shade here."""
        helpers = self._ncores() - 1
        if helpers < 1 or m < _workers._MIN_SHARED_HITS or self._workers_failed:
            return None
        if self._workers is not None and self._workers.helpers != helpers:
            self._stop_workers()
        if self._workers is None:
            try:
                self._workers = AlbedoWorkers(self.world, helpers, len(self.dirs_cam))
            except (OSError, AssertionError) as e:  # e.g. in a daemonic process, which may not have children
                self._no_workers(e)
        return self._workers

    def _no_workers(self, why: Exception) -> None:
        """Give up on helper processes for this renderer: shade in the calling thread (same output)."""
        warnings.warn(
            f"bevfg.sim: albedo helper processes unavailable ({why}); shading in one thread. (A script that "
            "renders must guard its top level with `if __name__ == '__main__':`, as helpers are spawned.)",
            stacklevel=4,
        )
        self._workers_failed = True
        self._stop_workers()

    def _stop_workers(self) -> None:
        if self._workers is not None:
            self._closed_workers_cpu_s += self._workers.cpu_s
            self._workers.close()
            self._workers = None

    @property
    def helper_cpu_s(self) -> float:
        """CPU seconds used so far by the albedo helper processes (not in this process's CPU time)."""
        return self._closed_workers_cpu_s + (0.0 if self._workers is None else self._workers.cpu_s)

    def close(self) -> None:
        """Stop the helper processes and the worker thread (a later render starts them again)."""
        self._stop_workers()
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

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
            cl = self.materials.noise.fbm(cx, cy, 400.0, 4, channel=60) * 0.5 + 0.5
            cover = smoothstep(1.0 - L.clouds, 1.0 - L.clouds + 0.35, cl)[:, None]
            c = c * (1 - cover) + cover * np.array([0.92, 0.92, 0.94])
        return (c * 1.25).astype(np.float32)

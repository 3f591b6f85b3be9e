"""Procedural materials: the albedo of ray hits, one texture per material code.

Every texture is a pure function of its own points (world position, camera-facing normal,
pixel footprint, object), vectorised over them, so it gives the same values on any subset or
split of a frame's hits: the renderer groups the hits by material and may shade the groups in
several processes. Textures are evaluated only on the pixels that show them; noise octaves
finer than ~2 pixel footprints fade out (see :mod:`bevfg.sim.noise`).
"""

from __future__ import annotations

import numpy as np

from bevfg.sim.mesh import Mat
from bevfg.sim.noise import NoiseBank, hash_unit, mod, smoothstep, soft_band
from bevfg.sim.roads import PARK_W
from bevfg.sim.rows import blend_rows, outer, put_rows, scale_rows
from bevfg.sim.world import World


def _road_markings(u, a, lanes, lw, e, approach, lane_road, fp) -> tuple[np.ndarray, np.ndarray]:
    """(paint coverage, centre-line coverage) (M,) of road points.

    u, a: (M,) lateral offset from the centre line and along-road coordinate, metres; lanes, lw:
    (M,) lanes per direction and lane width of the road; e: (M,) distance past the crossing road's
    kerb; approach: (M,) whether the lane leads into that crossing; lane_road: (M,) outside the
    crossings; fp: (M,) pixel footprints. Centre line (double on two-lane roads), lane dividers,
    edge lines, parking slots, zebra crossings and stop lines.
    """
    au = np.abs(u)
    dash9 = (mod(a, 9.0) < 3.0).astype(np.float32)
    dash12 = (mod(a, 12.0) < 4.0).astype(np.float32)
    two = lanes > 1
    centre = np.where(two, soft_band(au - 0.14, 0.06, fp), soft_band(au, 0.06, fp) * dash9)
    divider = soft_band(au - lw, 0.06, fp) * dash12 * two
    edge = soft_band(au - lanes * lw, 0.07, fp)
    park = (au > lanes * lw) & (au < lanes * lw + PARK_W)
    slots = soft_band(mod(a + 3.0, 6.0) - 3.0, 0.06, fp) * park
    mark = np.maximum(np.maximum(np.maximum(centre, divider), edge), slots) * lane_road
    # zebra crossings and stop lines beside crossings
    in_lanes = au < lanes * lw
    zebra = ((e > 1.0) & (e < 4.0) & in_lanes) * soft_band(mod(u, 1.2) - 0.6, 0.3, fp)
    stop = soft_band(e - 4.9, 0.2, fp) * in_lanes * approach
    mark = np.maximum(np.maximum(mark, zebra * lane_road), stop * lane_road)
    return mark, centre


def _manholes(g: np.ndarray, x: np.ndarray, y: np.ndarray, fp: np.ndarray) -> None:
    """Darken the road grey g (M,) in place with manholes on a 14 m lattice (35 % of the cells),
    shaded only within ~0.5 m of their centres."""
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


class Materials:
    """Albedo of hit points from the material code of the surface they lie on.

    Args:
        world: the scene (roads, terrain, object parameters and seed; not its mesh).
    """

    def __init__(self, world: World):
        self.world = world
        self.noise = NoiseBank(world.seed)
        self._textures = {  # material code -> texture
            Mat.TERRAIN: self._terrain,
            Mat.SLAB: self._slab,
            Mat.KERB: self._kerb,
            Mat.WALL: self._wall,
            Mat.ROOF: self._roof,
            Mat.TRUNK: self._trunk,
            Mat.FOLIAGE: self._foliage,
            Mat.POLE: self._plain,
            Mat.SIGN: self._sign,
            Mat.CAR: self._car,
            Mat.GLASS: self._glass,
            Mat.TYRE: self._tyre,
        }

    def albedo(self, x, y, z, n, fp, mat, obj, out: np.ndarray | None = None) -> np.ndarray:
        """Albedo (M, 3) float32 of hit points x, y, z (M,) metres with camera-facing unit normals n (M, 3),
        pixel footprints fp (M,) metres, materials mat (M,) in ascending order and objects obj (M,); each
        material's texture is evaluated on its own (contiguous) points. Written into ``out`` if given."""
        if len(mat) > 1 and (mat[1:] < mat[:-1]).any():
            raise ValueError("Materials.albedo: points must come grouped by material, codes ascending")
        if out is None:
            out = np.empty((len(x), 3), dtype=np.float32)
        ends = np.cumsum(np.bincount(mat, minlength=max(self._textures) + 1))  # material m: [ends[m-1], ends[m])
        for m, fn in self._textures.items():
            a, b = (ends[m - 1] if m else 0), ends[m]
            if b > a:
                out[a:b] = fn(x[a:b], y[a:b], z[a:b], n[a:b], fp[a:b], obj[a:b])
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
        # cracks: thin lines where a noise field crosses mid level, only in worn areas (elsewhere the
        # factor is exactly 1, so only the worn points are evaluated)
        worn = smoothstep(0.6, 0.75, coarse)
        c = np.nonzero(worn > 0)[0]
        cn = N.value(x[c], y[c], 3.5, channel=42) - np.float32(0.5)
        crack = soft_band(cn, 0.012, fp[c] * 0.3) * worn[c]
        g[c] = g[c] * (1.0 - 0.5 * crack)
        # oil stains
        stain = smoothstep(0.8, 0.86, N.value(x, y, 2.5, channel=44))
        return g * (1.0 - 0.3 * stain)

    def _terrain(self, x, y, z, n, fp, obj):
        """Roads between the kerbs (asphalt, tyre tracks, paint, manholes), grass and dirt elsewhere."""
        R = self.world.roads
        i, du = R.xr.nearest(x.astype(np.float64))
        j, dv = R.yr.nearest(y.astype(np.float64))
        hx, hy = R.xr.half_width[i], R.yr.half_width[j]
        inx, iny = np.abs(du) <= hx, np.abs(dv) <= hy
        on_road = inx | iny
        out = np.empty((len(x), 3), dtype=np.float32)
        # fields outside the city / between kerbs and slabs: grass and dirt
        f = np.nonzero(~on_road)[0]
        if len(f):
            put_rows(out, f, self._grass(x[f], y[f], fp[f]))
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
        base = (0.2 + 0.12 * hash_unit(road_id, self.world.seed)).astype(np.float32)
        g = self._asphalt(x, y, fp, base)
        lane_road = ~(inx & iny)  # outside crossings
        au = np.abs(u)
        # tyre tracks: darker bands either side of each lane centre
        lc = (np.floor(au / lw) + 0.5) * lw
        track = np.exp(-(((np.abs(au - lc) - 0.8) / 0.35) ** 2)) * (au < lanes * lw)
        g = g * (1.0 - 0.13 * track * lane_road)
        # distance past the crossing road's kerb, and whether the lane leads into the crossing
        e = np.where(along_x, np.abs(dv) - hy, np.abs(du) - hx).astype(np.float32)
        approach = np.where(along_x, u * np.sign(-dv) > 0, u * np.sign(-du) < 0)
        mark, centre = _road_markings(u, a, lanes, lw, e, approach, lane_road, fp)
        _manholes(g, x, y, fp)
        rgb = outer(g, np.array([1.0, 1.0, 1.02], dtype=np.float32))
        self._paint(rgb, x, y, mark, (centre > 0.5) & lane_road)
        put_rows(out, r, rgb)
        return out

    def _paint(self, rgb, x, y, mark, centre_line):
        """Blend worn road paint of coverage mark (M,) into rgb (M, 3) in place, only where there is some;
        white, or the world's centre-line colour where ``centre_line`` (M,)."""
        yellow = hash_unit(self.world.seed, 77) < 0.3
        centre_col = np.array([0.85, 0.68, 0.15] if yellow else [0.85, 0.85, 0.82], dtype=np.float32)
        k = np.nonzero(mark > 0)[0]
        wear = 0.65 + 0.35 * self.noise.value(x[k], y[k], 1.7, channel=45)  # worn paint, >= 0.65
        mcol = np.where(centre_line[k, None], centre_col, np.float32(0.85))
        put_rows(rgb, k, blend_rows(rgb.take(k, axis=0), mark[k] * wear, mcol))

    def _grass(self, x, y, fp):
        """Grass with clumps at several scales and patches of bare dirt."""
        N = self.noise
        g = 1.0 + 0.35 * N.fbm(x, y, 5.0, 2, fp, channel=10) + 0.35 * N.fbm(x, y, 0.35, 3, fp, channel=11)
        col = outer(g, np.array([0.16, 0.3, 0.09], np.float32))
        dirt = smoothstep(0.62, 0.75, N.value(x, y, 7.0, channel=13))
        out = scale_rows(col, 1 - dirt)
        d = np.nonzero(dirt > 0)[0]  # the dirt colour adds exactly 0 elsewhere
        dcol = outer(1.0 + 0.3 * N.fbm(x[d], y[d], 0.4, 2, fp[d], channel=14), np.array([0.36, 0.29, 0.2], np.float32))
        put_rows(out, d, out.take(d, axis=0) + scale_rows(dcol, dirt[d]))
        return out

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
            put_rows(out, pv, self._pavement(x[pv], y[pv], fp[pv]))
        kb = np.nonzero(kerb)[0]
        if len(kb):
            kerbstone = 0.62 * (1.0 + 0.1 * N.fbm(x[kb], y[kb], 0.3, 2, fp[kb], channel=22))
            put_rows(out, kb, outer(kerbstone, np.ones(3, np.float32)))
        ii = np.nonzero(inner)[0]
        if len(ii):
            kind = self.world.block_kind[i[ii], j[ii]]
            gi = ii[kind == 0]  # lawn
            if len(gi):
                put_rows(out, gi, self._grass(x[gi], y[gi], fp[gi]))
            gv = ii[kind == 1]  # gravel
            if len(gv):
                gr = 0.45 * (1.0 + 0.5 * N.fbm(x[gv], y[gv], 0.06, 3, fp[gv], channel=23))
                put_rows(out, gv, outer(gr, np.array([1.0, 0.92, 0.8], np.float32)))
            pz = ii[(kind != 0) & (kind != 1)]  # plaza slabs with joints every 2 m
            if len(pz):
                xp, yp, fpp = x[pz], y[pz], fp[pz]
                big = 2.0
                joint = np.maximum(
                    soft_band(mod(xp + 1.0, big) - 1.0, 0.02, fpp), soft_band(mod(yp + 1.0, big) - 1.0, 0.02, fpp)
                )
                pl = 0.58 * (1.0 + 0.2 * N.fbm(xp, yp, 1.5, 4, fpp, channel=24)) * (1 - 0.5 * joint)
                put_rows(out, pz, outer(pl, np.ones(3, np.float32)))
        return out

    def _pavement(self, x, y, fp):
        """Pavement tiles (size and tint per world) in running bond with grout, (M, 3)."""
        N = self.noise
        seed = self.world.seed
        ts = np.float32(0.3 + 0.35 * hash_unit(seed, 3))
        row = np.floor(y / ts)
        xs = x / ts + 0.5 * mod(row, 2)
        col_i = np.floor(xs)
        fxs, fys = xs - col_i - 0.5, y / ts - row - 0.5
        grout = np.maximum(soft_band(np.abs(fxs) - 0.5, 0.04, fp / ts), soft_band(np.abs(fys) - 0.5, 0.04, fp / ts))
        tile = 0.5 + 0.12 * (hash_unit(col_i, row, seed) - 0.5) * 2
        tile = (
            tile * (1.0 + 0.15 * N.fbm(x, y, 0.25, 3, fp, channel=20)) * (1.0 + 0.2 * N.fbm(x, y, 6.0, 2, channel=21))
        )
        tint = np.array([1.0, 0.97, 0.92], dtype=np.float32) * (0.85 + 0.3 * hash_unit(seed, 4))
        return outer(tile * (1 - 0.45 * grout), tint)

    def _kerb(self, x, y, z, n, fp, obj):
        g = 0.55 * (1.0 + 0.15 * self.noise.fbm(x + y, z * 3.0, 0.3, 3, fp, channel=25))
        return outer(g, np.ones(3, np.float32)).astype(np.float32)

    # ---- objects

    def _params(self, obj):
        return self.world.params.take(obj, axis=0)

    def _wall(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        N = self.noise
        tx, ty = -n[:, 1].astype(np.float32), n[:, 0].astype(np.float32)
        u = x * tx + y * ty
        zr = z - self.world.terrain.height(x, y).astype(np.float32) - self.world.roads.kerb_h
        floor_h, win, ww, wh, style = P[:, 3], P[:, 4], P[:, 5], P[:, 6], P[:, 7]
        base = scale_rows(
            P[:, :3], 1.0 + 0.12 * N.fbm(u, z, 2.0, 2, fp, channel=30) + 0.1 * N.fbm(u, z, 0.3, 2, fp, channel=31)
        )
        # bricks for style 2 (mortar lines fade out once a brick course is under ~3 pixels)
        b = np.nonzero(style == 2)[0]
        if len(b):
            zb, fpb = z[b], fp[b]
            brick_row = np.floor(zb / 0.075)
            bu = u[b] / 0.24 + 0.5 * mod(brick_row, 2)
            mortar = np.maximum(
                soft_band(mod(zb, 0.075) - 0.0375, 0.006, fpb * 0.5), soft_band(bu - np.round(bu), 0.02, fpb / 0.24)
            )
            mortar = np.clip(1.2 - 0.6 * (fpb / 0.02), 0, 1) * (1 - mortar)
            put_rows(base, b, scale_rows(base.take(b, axis=0), 1 - 0.25 * mortar))
        fl = np.floor(zr / floor_h)
        fu = u / win - np.floor(u / win) - 0.5
        fz = zr / floor_h - fl
        is_win = soft_band(fu, ww / 2, fp / win) * soft_band(fz - 0.55, wh / 2, fp / floor_h) * (fl >= 1)
        shop = (fl == 0) * soft_band(fz - 0.45, 0.3, fp / floor_h) * soft_band(fu, 0.42, fp / win) * (style != 1)
        glass_amt = np.maximum(is_win, shop)
        frame = soft_band(fu, ww / 2 + 0.08, fp / win) * soft_band(fz - 0.55, wh / 2 + 0.06, fp / floor_h) * (fl >= 1)
        c = scale_rows(base, 1 - 0.3 * (frame - is_win).clip(0, 1))
        # window and shop glass, blended in only where there is some
        g = np.nonzero(glass_amt > 0)[0]
        refl = 0.08 + 0.25 * hash_unit(np.floor(u[g] / win[g]), fl[g], obj[g])
        glass = outer(refl, np.array([0.85, 0.95, 1.1], np.float32))
        put_rows(c, g, blend_rows(c.take(g, axis=0), glass_amt[g], glass))
        return c.astype(np.float32, copy=False)

    def _roof(self, x, y, z, n, fp, obj):
        g = 0.35 * (1.0 + 0.2 * self.noise.fbm(x, y, 1.0, 3, fp, channel=32))
        return outer(g, np.array([1.0, 0.98, 0.95], np.float32)).astype(np.float32)

    def _trunk(self, x, y, z, n, fp, obj):
        g = 1.0 + 0.3 * self.noise.fbm(x * 3 + y * 3, z, 0.3, 3, fp, channel=33)
        return outer(g, np.array([0.3, 0.22, 0.15], np.float32)).astype(np.float32)

    def _foliage(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        N = self.noise
        a = x + 0.5 * z
        b = y - 0.6 * z
        leaf = 1.0 + 0.5 * N.fbm(a, b, 0.5, 3, fp, channel=34)
        return scale_rows(P[:, :3], leaf).clip(0, 1).astype(np.float32)

    def _plain(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        return scale_rows(P[:, :3], 1.0 + 0.1 * self.noise.fbm(x + y, z, 0.5, 2, fp, channel=36)).astype(np.float32)

    def _sign(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        tx, ty = -n[:, 1].astype(np.float32), n[:, 0].astype(np.float32)
        u = x * tx + y * ty
        band = soft_band(mod(z * 4.0 + u * 2.0, 1.0) - 0.5, 0.2, fp * 4) * (P[:, 3] == 1)
        return blend_rows(P[:, :3], band, np.float32(0.9)).astype(np.float32)

    def _car(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        g = 1.0 + 0.06 * self.noise.fbm(x + y, z, 0.5, 2, fp, channel=37)
        top = np.clip(n[:, 2], 0, 1).astype(np.float32)
        return scale_rows(P[:, :3], g * (1 + 0.2 * top)).clip(0, 1).astype(np.float32)

    def _glass(self, x, y, z, n, fp, obj):
        P = self._params(obj)
        top = (n[:, 2] > 0.5)[:, None]
        g = 0.07 + 0.1 * self.noise.value(x + y, z, 1.0, channel=38)
        glass = g[:, None] * np.array([0.9, 0.95, 1.05], np.float32)
        return np.where(top, P[:, :3], glass).astype(np.float32)

    def _tyre(self, x, y, z, n, fp, obj):
        return np.full((len(x), 3), 0.05, dtype=np.float32)

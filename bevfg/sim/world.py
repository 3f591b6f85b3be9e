"""The procedural city: road grid, terrain, blocks, buildings, trees, poles, signs, cars.

World frame: x east, y north, z up, metres. The road network is a jittered Manhattan
grid: *x-roads* run along y at fixed x, *y-roads* run along x at fixed y. Each road has
1 or 2 lanes per direction (right-hand traffic), optional parking strips on both sides
and a kerb to the raised pavement of the blocks between roads.

Static geometry goes into one triangle mesh with a material code and an object index
per triangle (looked up from Open3D's ``primitive_ids``); object parameters (colours,
facade layouts) live in ``World.params``. Moving cars are oriented boxes intersected
analytically per frame (:mod:`bevfg.sim.render`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.config import WorldConfig

PARK_W = 2.2  # width of a parking strip, metres


class Mat:
    """Material codes of triangles (uint8)."""

    TERRAIN = 0  # roads and the fields around the city (texture chosen by position)
    SLAB = 1  # top of a block: pavement, grass, gravel, plaza
    KERB = 2  # vertical kerb faces
    WALL = 3
    ROOF = 4
    TRUNK = 5
    FOLIAGE = 6
    POLE = 7
    SIGN = 8
    CAR = 9
    GLASS = 10
    TYRE = 11
    SKY = 255


@dataclass(frozen=True)
class Roads:
    """Parallel roads of one direction. Arrays of shape (n,)."""

    pos: np.ndarray  # centre-line coordinate (x of an x-road, y of a y-road), metres
    lanes: np.ndarray  # lanes per direction
    lane_w: np.ndarray  # lane width, metres
    parking: np.ndarray  # parking strip on both sides (bool)

    @property
    def half_width(self) -> np.ndarray:
        """Kerb-to-centre distance, metres."""
        return self.lanes * self.lane_w + self.parking * PARK_W

    def nearest(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Index of the nearest road to coordinates ``c`` (N,) and the signed offset c - pos."""
        i = np.clip(np.searchsorted(self.pos, c), 1, len(self.pos) - 1)
        left = np.abs(c - self.pos[i - 1]) < np.abs(c - self.pos[i])
        i = np.where(left, i - 1, i)
        return i, c - self.pos[i]


@dataclass(frozen=True)
class RoadNetwork:
    """x-roads (constant x), y-roads (constant y) and the shared street furniture sizes."""

    xr: Roads
    yr: Roads
    pavement_w: float  # pavement width, metres
    kerb_h: float  # kerb height, metres

    def node(self, i: int, j: int) -> np.ndarray:
        """World (x, y) of the crossing of x-road i and y-road j."""
        return np.array([self.xr.pos[i], self.yr.pos[j]])

    def block_rect(self, i: int, j: int) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of the raised block between x-roads i, i+1 and y-roads j, j+1."""
        hx, hy = self.xr.half_width, self.yr.half_width
        return (
            float(self.xr.pos[i] + hx[i]),
            float(self.xr.pos[i + 1] - hx[i + 1]),
            float(self.yr.pos[j] + hy[j]),
            float(self.yr.pos[j + 1] - hy[j + 1]),
        )


def _make_roads(n_min_extent: float, cfg: WorldConfig, rng: np.random.Generator) -> Roads:
    pos = [-n_min_extent / 2]
    while pos[-1] < n_min_extent / 2:
        pos.append(pos[-1] + rng.uniform(*cfg.block_m))
    pos = np.array(pos)
    pos -= pos[len(pos) // 2]  # a road through the origin (the start)
    n = len(pos)
    lanes = np.where(rng.random(n) < cfg.two_lane_prob, 2, 1)
    lane_w = rng.uniform(*cfg.lane_width_m, n)
    parking = rng.random(n) < cfg.parking_prob
    return Roads(pos, lanes.astype(np.int64), lane_w, parking)


def make_roads(cfg: WorldConfig, rng: np.random.Generator) -> RoadNetwork:
    """Draw a jittered road grid covering ``cfg.extent_m`` square, centred on the origin."""
    xr = _make_roads(cfg.extent_m, cfg, rng)
    yr = _make_roads(cfg.extent_m, cfg, rng)
    return RoadNetwork(xr, yr, float(rng.uniform(*cfg.pavement_m)), float(rng.uniform(*cfg.kerb_m)))


@dataclass(frozen=True)
class Terrain:
    """Rolling ground height ``h(x, y) = A (sin(k x + a) + sin(k y + b))`` (0 when flat).

    The amplitude is chosen so the steepest grade is ``slope``.
    """

    amplitude: float = 0.0  # metres
    k: float = 0.0  # rad/m
    phase: tuple[float, float] = (0.0, 0.0)

    @staticmethod
    def make(cfg: WorldConfig, rng: np.random.Generator) -> Terrain:
        phase = (float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(0, 2 * np.pi)))
        if cfg.slope <= 0:
            return Terrain(0.0, 0.0, phase)
        k = 2 * np.pi / cfg.slope_wavelength_m
        return Terrain(cfg.slope / (k * np.sqrt(2.0)), k, phase)

    @property
    def flat(self) -> bool:
        return self.amplitude == 0.0

    def height(self, x, y) -> np.ndarray:
        """Ground height (metres) at world (x, y); broadcasts."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        if self.flat:
            return np.zeros(np.broadcast(x, y).shape)
        return self.amplitude * (np.sin(self.k * x + self.phase[0]) + np.sin(self.k * y + self.phase[1]))

    def gradient(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(dh/dx, dh/dy) at world (x, y)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        if self.flat:
            z = np.zeros(np.broadcast(x, y).shape)
            return z, z
        a, k = self.amplitude, self.k
        return a * k * np.cos(k * x + self.phase[0]), a * k * np.cos(k * y + self.phase[1])


class MeshBuilder:
    """Accumulates triangles with a material code and an object index each."""

    def __init__(self):
        self._v: list[np.ndarray] = []
        self._f: list[np.ndarray] = []
        self._m: list[np.ndarray] = []
        self._o: list[np.ndarray] = []
        self._nv = 0

    def add(self, V: np.ndarray, F: np.ndarray, mat: int | np.ndarray, obj: int) -> None:
        """Add vertices V (n, 3) and triangles F (m, 3) indexing V."""
        self._v.append(np.asarray(V, dtype=np.float64))
        self._f.append(np.asarray(F, dtype=np.int64) + self._nv)
        self._m.append(np.broadcast_to(np.asarray(mat, dtype=np.uint8), (len(F),)))
        self._o.append(np.full(len(F), obj, dtype=np.int32))
        self._nv += len(V)

    def box(self, cx, cy, yaw, hx, hy, z0, z1, mat, obj, top_mat=None) -> None:
        """Oriented box (no bottom face): centre (cx, cy), half sizes (hx, hy), heights z0..z1."""
        c, s = np.cos(yaw), np.sin(yaw)
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        xy = local @ np.array([[c, s], [-s, c]]) + [cx, cy]
        V = np.concatenate([np.c_[xy, np.full(4, z0)], np.c_[xy, np.full(4, z1)]])
        F = [[4, 5, 6], [4, 6, 7]]
        for k in range(4):
            k1 = (k + 1) % 4
            F += [[k, k1, 4 + k1], [k, 4 + k1, 4 + k]]
        mats = np.array([mat if top_mat is None else top_mat] * 2 + [mat] * 8)
        self.add(V, np.array(F), mats, obj)

    def cylinder(self, cx, cy, r, z0, z1, mat, obj, n=8) -> None:
        """Vertical cylinder with a top cap."""
        a = np.arange(n) * (2 * np.pi / n)
        ring = np.c_[cx + r * np.cos(a), cy + r * np.sin(a)]
        V = np.concatenate([np.c_[ring, np.full(n, z0)], np.c_[ring, np.full(n, z1)], [[cx, cy, z1]]])
        F = []
        for k in range(n):
            k1 = (k + 1) % n
            F += [[k, k1, n + k1], [k, n + k1, n + k], [n + k, n + k1, 2 * n]]
        self.add(V, np.array(F), mat, obj)

    def blob(self, cx, cy, cz, rx, ry, rz, mat, obj, rng: np.random.Generator, nlat=5, nlon=9) -> None:
        """A lumpy ellipsoid (tree crown)."""
        lat = np.linspace(0, np.pi, nlat + 1)
        lon = np.arange(nlon) * (2 * np.pi / nlon)
        LA, LO = np.meshgrid(lat, lon, indexing="ij")
        jit = 1.0 + rng.uniform(-0.18, 0.18, LA.shape)
        jit[0, :] = jit[0, 0]
        jit[-1, :] = jit[-1, 0]
        V = np.stack(
            [
                cx + rx * jit * np.sin(LA) * np.cos(LO),
                cy + ry * jit * np.sin(LA) * np.sin(LO),
                cz + rz * jit * np.cos(LA),
            ],
            -1,
        ).reshape(-1, 3)
        F = []
        for i in range(nlat):
            for j in range(nlon):
                j1 = (j + 1) % nlon
                a, b, c, d = i * nlon + j, i * nlon + j1, (i + 1) * nlon + j1, (i + 1) * nlon + j
                F += [[a, d, c], [a, c, b]]
        self.add(V, np.array(F), mat, obj)

    def heightfield(self, x: np.ndarray, y: np.ndarray, Z: np.ndarray, mat, obj) -> None:
        """Grid surface over x (nx,) by y (ny,) with heights Z (ny, nx)."""
        X, Y = np.meshgrid(x, y)
        V = np.stack([X, Y, Z], -1).reshape(-1, 3)
        nx = len(x)
        j, i = np.meshgrid(np.arange(len(y) - 1), np.arange(nx - 1), indexing="ij")
        v00 = (j * nx + i).ravel()
        v10, v01, v11 = v00 + 1, v00 + nx, v00 + nx + 1
        F = np.concatenate([np.stack([v00, v10, v11], -1), np.stack([v00, v11, v01], -1)])
        self.add(V, F, mat, obj)

    def wall_strip(self, p: np.ndarray, q: np.ndarray, zb: np.ndarray, zt: np.ndarray, mat, obj) -> None:
        """Vertical strip along points p..q (2,), bottom heights zb (n+1,), top zt (n+1,)."""
        n = len(zb) - 1
        t = np.linspace(0, 1, n + 1)[:, None]
        xy = p + t * (q - p)
        V = np.concatenate([np.c_[xy, zb], np.c_[xy, zt]])
        F = []
        for k in range(n):
            F += [[k, k + 1, n + 1 + k + 1], [k, n + 1 + k + 1, n + 1 + k]]
        self.add(V, np.array(F), mat, obj)

    def build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(vertices (n, 3) float32, triangles (m, 3) uint32, materials (m,) uint8, objects (m,) int32)."""
        return (
            np.concatenate(self._v).astype(np.float32),
            np.concatenate(self._f).astype(np.uint32),
            np.concatenate(self._m),
            np.concatenate(self._o),
        )


@dataclass(frozen=True)
class MovingCars:
    """Cars driving straight along roads at constant speed. Arrays of shape (n,)."""

    axis: np.ndarray  # 0: along y on an x-road, 1: along x on a y-road
    offset: np.ndarray  # fixed cross coordinate (x for axis 0, y for axis 1), metres
    s0: np.ndarray  # along-road coordinate at t = 0, metres
    speed: np.ndarray  # signed speed along the road axis, m/s
    half_len: np.ndarray
    half_wid: np.ndarray
    obj: np.ndarray  # object index into World.params (colour)
    span: float  # the along-road coordinate wraps in [-span/2, span/2)

    def __len__(self) -> int:
        return len(self.axis)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centres x (n,), y (n,) and yaw (n,) at time t (seconds)."""
        s = (self.s0 + self.speed * t + self.span / 2) % self.span - self.span / 2
        x = np.where(self.axis == 0, self.offset, s)
        y = np.where(self.axis == 0, s, self.offset)
        yaw = np.where(self.axis == 0, np.pi / 2, 0.0) + np.where(self.speed < 0, np.pi, 0.0)
        return x, y, yaw


# Columns of World.params: r, g, b (albedo 0..1) and material-specific values.
P_R, P_G, P_B, P_A, P_B2, P_C, P_D, P_E = range(8)


@dataclass
class World:
    """Everything the renderer needs about one seed's world."""

    roads: RoadNetwork
    terrain: Terrain
    vertices: np.ndarray  # (n, 3) float32
    triangles: np.ndarray  # (m, 3) uint32
    tri_mat: np.ndarray  # (m,) uint8 material code
    tri_obj: np.ndarray  # (m,) int32 object index
    params: np.ndarray  # (n_obj, 8) float32 object parameters
    block_kind: np.ndarray  # (nx-1, ny-1) int: 0 grass, 1 gravel, 2 plaza
    moving: MovingCars
    seed: int


_CAR_COLOURS = np.array(
    [
        [0.85, 0.85, 0.85],
        [0.08, 0.08, 0.09],
        [0.55, 0.56, 0.58],
        [0.55, 0.06, 0.05],
        [0.08, 0.15, 0.45],
        [0.75, 0.72, 0.62],
        [0.12, 0.3, 0.15],
        [0.9, 0.75, 0.1],
        [0.35, 0.2, 0.1],
    ]
)


def _near(points: np.ndarray, xy: np.ndarray, radius: float) -> bool:
    """Whether any of ``points`` (n, 2) lies within ``radius`` of xy (2,) (box test)."""
    d = np.abs(points - xy).max(axis=1)
    return bool((d < radius).any())


def build_world(
    cfg: WorldConfig,
    roads: RoadNetwork,
    terrain: Terrain,
    path_xy: np.ndarray,
    rng: np.random.Generator,
    seed: int,
    keep_radius: float = 170.0,
) -> World:
    """Populate the blocks near ``path_xy`` (n, 2) (the driven route) with geometry.

    Objects farther than ``keep_radius`` metres from every route point are not built:
    they are never visible through the haze and would only slow the ray caster down.
    """
    mb = MeshBuilder()
    params: list[list[float]] = [[0.0] * 8]  # object 0: no parameters

    def new_obj(row: list[float]) -> int:
        params.append([float(v) for v in row] + [0.0] * (8 - len(row)))
        return len(params) - 1

    lo = path_xy.min(axis=0) - keep_radius
    hi = path_xy.max(axis=0) + keep_radius
    sparse = path_xy[:: max(1, len(path_xy) // 400)]

    # 1. terrain: one big quad when flat, else a height field every 4 m
    if terrain.flat:
        gx = np.array([lo[0] - 400, hi[0] + 400])
        gy = np.array([lo[1] - 400, hi[1] + 400])
    else:
        gx = np.arange(lo[0] - 60, hi[0] + 64, 4.0)
        gy = np.arange(lo[1] - 60, hi[1] + 64, 4.0)
    GX, GY = np.meshgrid(gx, gy)
    mb.heightfield(gx, gy, terrain.height(GX, GY), Mat.TERRAIN, 0)

    xr, yr = roads.xr, roads.yr
    kh = roads.kerb_h
    nbx, nby = len(xr.pos) - 1, len(yr.pos) - 1
    block_kind = rng.integers(0, 3, (nbx, nby))
    step = 1e9 if terrain.flat else 4.0
    h = terrain.height

    for i in range(nbx):
        for j in range(nby):
            x0, x1, y0, y1 = roads.block_rect(i, j)
            cxy = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
            if not _near(sparse, cxy, keep_radius + max(x1 - x0, y1 - y0) / 2):
                continue
            # 2. the raised block: top surface and kerb walls
            bx = np.linspace(x0, x1, max(2, int(np.ceil((x1 - x0) / step)) + 1))
            by = np.linspace(y0, y1, max(2, int(np.ceil((y1 - y0) / step)) + 1))
            BX, BY = np.meshgrid(bx, by)
            mb.heightfield(bx, by, h(BX, BY) + kh, Mat.SLAB, 0)
            corners = [np.array(c) for c in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
            for k in range(4):
                p, q = corners[k], corners[(k + 1) % 4]
                n = max(1, int(np.ceil(np.linalg.norm(q - p) / step)))
                t = np.linspace(0, 1, n + 1)[:, None]
                pts = p + t * (q - p)
                zg = h(pts[:, 0], pts[:, 1])
                mb.wall_strip(p, q, zg - 0.5, zg + kh, Mat.KERB, 0)
            _populate_block(mb, new_obj, rng, terrain, roads, (x0, x1, y0, y1))

    # 3. parked cars on the parking strips
    for axis, rd, other in ((0, xr, yr), (1, yr, xr)):
        for r in range(len(rd.pos)):
            if not rd.parking[r]:
                continue
            u = rd.lanes[r] * rd.lane_w[r] + PARK_W / 2
            for c in range(len(other.pos) - 1):
                a = other.pos[c] + other.half_width[c] + 4.0
                b = other.pos[c + 1] - other.half_width[c + 1] - 4.0
                s = a + rng.uniform(0, 3)
                while s < b - 5:
                    length = rng.uniform(3.9, 4.9)
                    for side in (-1, 1):
                        if rng.random() < cfg.parked_car_prob:
                            cx, cy = (rd.pos[r] + side * u, s + length / 2)
                            if axis == 1:
                                cx, cy = cy, cx
                            if _near(sparse, np.array([cx, cy]), keep_radius):
                                yaw = (np.pi / 2 if axis == 0 else 0.0) + (np.pi if rng.random() < 0.5 else 0.0)
                                _car(mb, new_obj, rng, cx, cy, yaw, length / 2, h(cx, cy))
                    s += length + rng.uniform(0.8, 3.0)

    # 4. moving cars
    moving = _moving_cars(cfg, roads, rng, new_obj)
    V, F, M, O = mb.build()
    return World(roads, terrain, V, F, M, O, np.array(params, dtype=np.float32), block_kind, moving, seed)


def _car(mb, new_obj, rng, cx, cy, yaw, hl, z) -> None:
    """A parked car: body, cabin and four tyres."""
    hw = rng.uniform(0.85, 0.95)
    obj = new_obj([*_CAR_COLOURS[rng.integers(len(_CAR_COLOURS))], rng.uniform(0.4, 0.9)])
    c, s = np.cos(yaw), np.sin(yaw)
    mb.box(cx, cy, yaw, hl, hw, z + 0.3, z + 1.0, Mat.CAR, obj)
    off = rng.uniform(-0.35, 0.1) * hl
    mb.box(
        cx + c * off,
        cy + s * off,
        yaw,
        hl * 0.55,
        hw * 0.9,
        z + 1.0,
        z + rng.uniform(1.4, 1.6),
        Mat.GLASS,
        obj,
        Mat.CAR,
    )
    for fx in (-0.68, 0.68):
        for fy in (-1, 1):
            lx, ly = fx * hl, fy * (hw - 0.12)
            mb.box(cx + c * lx - s * ly, cy + s * lx + c * ly, yaw, 0.33, 0.13, z, z + 0.62, Mat.TYRE, obj)


def _populate_block(mb, new_obj, rng, terrain: Terrain, roads: RoadNetwork, rect) -> None:
    """Buildings, trees, lamps and signs along the four edges of a block."""
    x0, x1, y0, y1 = rect
    pw, kh = roads.pavement_w, roads.kerb_h
    h = terrain.height
    inner = min(x1 - x0, y1 - y0) / 2 - pw - 1.0
    # edges as (start corner, unit direction, inward normal, length)
    edges = [
        (np.array([x0, y0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]), x1 - x0),
        (np.array([x1, y0]), np.array([0.0, 1.0]), np.array([-1.0, 0.0]), y1 - y0),
        (np.array([x1, y1]), np.array([-1.0, 0.0]), np.array([0.0, -1.0]), x1 - x0),
        (np.array([x0, y1]), np.array([0.0, -1.0]), np.array([1.0, 0.0]), y1 - y0),
    ]
    for p0, d, nin, length in edges:
        yaw = float(np.arctan2(d[1], d[0]))
        # buildings
        s = pw + 0.5
        while inner > 4.0 and s < length - pw - 4.0:
            front = min(rng.uniform(8.0, 30.0), length - pw - 0.5 - s)
            if front < 4.0:
                break
            if rng.random() < 0.8:
                depth = min(rng.uniform(8.0, 22.0), inner)
                setback = rng.uniform(0.0, 2.5)
                c = p0 + d * (s + front / 2) + nin * (pw + setback + depth / 2)
                zc = h(c[0], c[1]) + kh
                height = rng.uniform(5.0, 35.0) if rng.random() < 0.7 else rng.uniform(3.5, 9.0)
                colour = _facade_colour(rng)
                floor = rng.uniform(2.9, 3.8)
                win = rng.uniform(1.6, 4.0)
                obj = new_obj(
                    [*colour, floor, win, rng.uniform(0.3, 0.75), rng.uniform(0.25, 0.6), float(rng.integers(0, 3))]
                )
                mb.box(c[0], c[1], yaw, front / 2, depth / 2, zc - 2.0, zc + height, Mat.WALL, obj, Mat.ROOF)
            s += front + (rng.uniform(0.5, 8.0) if rng.random() < 0.4 else 0.0)
        # trees
        s = rng.uniform(5.0, 15.0)
        while s < length - 5.0:
            c = p0 + d * s + nin * min(1.0, pw * 0.4)
            z = h(c[0], c[1]) + kh
            trunk_h = rng.uniform(1.8, 3.5)
            obj = new_obj([*(np.array([0.16, 0.3, 0.1]) * rng.uniform(0.6, 1.5, 3)).clip(0, 1), rng.uniform(0.5, 1.0)])
            mb.cylinder(c[0], c[1], rng.uniform(0.12, 0.25), z - 0.2, z + trunk_h + 0.5, Mat.TRUNK, obj, n=6)
            r = rng.uniform(1.5, 3.2)
            mb.blob(c[0], c[1], z + trunk_h + r * 0.8, r, r, r * rng.uniform(0.8, 1.4), Mat.FOLIAGE, obj, rng)
            s += rng.uniform(7.0, 25.0)
        # street lamps and signs
        s = rng.uniform(3.0, 20.0)
        while s < length - 3.0:
            c = p0 + d * s + nin * 0.45
            z = h(c[0], c[1]) + kh
            obj = new_obj([0.45, 0.46, 0.47])
            mb.cylinder(c[0], c[1], 0.08, z, z + rng.uniform(5.5, 8.0), Mat.POLE, obj, n=6)
            s += rng.uniform(20.0, 45.0)
        for s in (pw + 1.0, length - pw - 1.0):
            if rng.random() < 0.5:
                c = p0 + d * s + nin * 0.5
                z = h(c[0], c[1]) + kh
                pole = new_obj([0.5, 0.5, 0.52])
                top = z + rng.uniform(2.2, 3.0)
                mb.cylinder(c[0], c[1], 0.05, z, top, Mat.POLE, pole, n=6)
                sign = new_obj([*_sign_colour(rng), float(rng.integers(0, 3))])
                mb.box(c[0] - nin[0] * 0.0, c[1], yaw, 0.35, 0.03, top - 0.3, top + 0.4, Mat.SIGN, sign)


def _facade_colour(rng) -> np.ndarray:
    base = np.array(
        [
            [0.75, 0.7, 0.62],
            [0.6, 0.35, 0.25],
            [0.8, 0.8, 0.78],
            [0.5, 0.52, 0.55],
            [0.85, 0.75, 0.55],
            [0.4, 0.3, 0.25],
        ]
    )[rng.integers(6)]
    return (base * rng.uniform(0.75, 1.15, 3)).clip(0, 1)


def _sign_colour(rng) -> np.ndarray:
    return np.array([[0.8, 0.1, 0.1], [0.1, 0.25, 0.7], [0.9, 0.9, 0.9], [0.95, 0.8, 0.1], [0.1, 0.5, 0.2]])[
        rng.integers(5)
    ]


def _moving_cars(cfg: WorldConfig, roads: RoadNetwork, rng, new_obj) -> MovingCars:
    """Cars on random lanes of random roads (the caller drops those that hit the ego car)."""
    n = cfg.moving_cars
    axis = rng.integers(0, 2, n)
    offset, s0, speed, obj = (np.zeros(n) for _ in range(4))
    span = min(roads.xr.pos[-1] - roads.xr.pos[0], roads.yr.pos[-1] - roads.yr.pos[0])
    for k in range(n):
        rd = roads.xr if axis[k] == 0 else roads.yr
        r = rng.integers(len(rd.pos))
        lane = rng.integers(rd.lanes[r])
        direction = 1 if rng.random() < 0.5 else -1
        # right-hand traffic: moving +along the axis, the lane lies on the right
        u = (lane + 0.5) * rd.lane_w[r]
        right = (1 if axis[k] == 0 else -1) * direction
        offset[k] = rd.pos[r] + right * u
        s0[k] = rng.uniform(-span / 2, span / 2)
        speed[k] = direction * rng.uniform(4.0, 13.0)
        obj[k] = new_obj([*_CAR_COLOURS[rng.integers(len(_CAR_COLOURS))], rng.uniform(0.4, 0.9)])
    return MovingCars(
        axis, offset, s0, speed, rng.uniform(1.95, 2.45, n), rng.uniform(0.85, 0.95, n), obj.astype(np.int64), span
    )

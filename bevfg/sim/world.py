"""The procedural city of one seed: terrain, raised blocks, their props, parked and moving cars.

World frame: x east, y north, z up, metres. The road grid is drawn by
:func:`bevfg.sim.roads.make_roads`, the ground by :class:`bevfg.sim.terrain.Terrain`;
:func:`build_world` turns them into geometry along the driven route.

Static geometry goes into one triangle mesh with a material code and an object index
per triangle (looked up from Open3D's ``primitive_ids``); object parameters (colours,
facade layouts) live in ``World.params``. Moving cars are oriented boxes intersected
analytically per frame (:mod:`bevfg.sim.traffic`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.config import WorldConfig
from bevfg.sim.mesh import Mat, MeshBuilder, ObjectTable
from bevfg.sim.props import Props
from bevfg.sim.roads import PARK_W, RoadNetwork, Roads
from bevfg.sim.terrain import Terrain
from bevfg.sim.traffic import MovingCars, place_moving_cars


@dataclass
class World:
    """Everything the renderer needs about one seed's world."""

    roads: RoadNetwork
    terrain: Terrain
    vertices: np.ndarray  # (n, 3) float32
    triangles: np.ndarray  # (m, 3) uint32
    tri_mat: np.ndarray  # (m,) uint8 material code (Mat)
    tri_obj: np.ndarray  # (m,) int32 object index
    params: np.ndarray  # (n_obj, 8) float32 object parameters: r, g, b albedo, then per material
    block_kind: np.ndarray  # (nx-1, ny-1) int: 0 grass, 1 gravel, 2 plaza
    moving: MovingCars
    seed: int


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
    objects = ObjectTable()
    sparse = path_xy[:: max(1, len(path_xy) // 400)]
    # 1. terrain
    _ground(mb, terrain, path_xy.min(axis=0) - keep_radius, path_xy.max(axis=0) + keep_radius)
    # 2. the raised blocks near the route, with their buildings, trees, lamps and signs
    nbx, nby = len(roads.xr.pos) - 1, len(roads.yr.pos) - 1
    block_kind = rng.integers(0, 3, (nbx, nby))
    props = Props(mb, objects, rng, terrain, roads)
    for i in range(nbx):
        for j in range(nby):
            rect = roads.block_rect(i, j)
            x0, x1, y0, y1 = rect
            cxy = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
            if not _near(sparse, cxy, keep_radius + max(x1 - x0, y1 - y0) / 2):
                continue
            _raised_block(mb, terrain, roads.kerb_h, rect)
            props.block(rect)
    # 3. parked cars on the parking strips
    _parked_cars(props, cfg.parked_car_prob, roads, lambda xy: _near(sparse, xy, keep_radius))
    # 4. moving cars
    moving = place_moving_cars(cfg, roads, rng, objects)
    V, F, M, O = mb.build()
    return World(roads, terrain, V, F, M, O, objects.array(), block_kind, moving, seed)


def _ground(mb: MeshBuilder, terrain: Terrain, lo: np.ndarray, hi: np.ndarray) -> None:
    """The ground under the box lo..hi (2,) (widened): one big quad when flat, else a height field every 4 m."""
    if terrain.flat:
        gx = np.array([lo[0] - 400, hi[0] + 400])
        gy = np.array([lo[1] - 400, hi[1] + 400])
    else:
        gx = np.arange(lo[0] - 60, hi[0] + 64, 4.0)
        gy = np.arange(lo[1] - 60, hi[1] + 64, 4.0)
    GX, GY = np.meshgrid(gx, gy)
    mb.heightfield(gx, gy, terrain.height(GX, GY), Mat.TERRAIN, 0)


def _raised_block(mb: MeshBuilder, terrain: Terrain, kh: float, rect: tuple[float, float, float, float]) -> None:
    """The block (x0, x1, y0, y1) raised by the kerb height kh: top surface and kerb walls, following the terrain."""
    x0, x1, y0, y1 = rect
    h = terrain.height
    step = 1e9 if terrain.flat else 4.0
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


def _parked_cars(props: Props, prob: float, roads: RoadNetwork, keep) -> None:
    """Parked cars on every parking strip, block by block, 4 m clear of the crossing roads."""
    for axis, rd, other in ((0, roads.xr, roads.yr), (1, roads.yr, roads.xr)):
        for r in np.nonzero(rd.parking)[0]:
            for c in range(len(other.pos) - 1):
                a = other.pos[c] + other.half_width[c] + 4.0
                b = other.pos[c + 1] - other.half_width[c + 1] - 4.0
                _park_between(props, prob, axis, rd, int(r), a, b, keep)


def _park_between(props: Props, prob: float, axis: int, rd: Roads, r: int, a: float, b: float, keep) -> None:
    """Parked cars on both parking strips of road r of ``rd`` (x-roads for axis 0) between
    along-road coordinates a and b, each slot taken with probability ``prob``; ``keep(xy)``
    says whether a car at xy (2,) is near enough to the route to build."""
    rng = props.rng
    u = rd.lanes[r] * rd.lane_w[r] + PARK_W / 2
    s = a + rng.uniform(0, 3)
    while s < b - 5:
        length = rng.uniform(3.9, 4.9)
        for side in (-1, 1):
            if rng.random() < prob:
                cx, cy = (rd.pos[r] + side * u, s + length / 2)
                if axis == 1:
                    cx, cy = cy, cx
                if keep(np.array([cx, cy])):
                    yaw = (np.pi / 2 if axis == 0 else 0.0) + (np.pi if rng.random() < 0.5 else 0.0)
                    props.parked_car(cx, cy, yaw, length / 2)
        s += length + rng.uniform(0.8, 3.0)

"""Moving traffic: cars driving straight along the lanes at constant speed.

They are not part of the static mesh: :func:`cast_cars` intersects their boxes
analytically per frame (body, cabin and a tyre slab), only over the rays of each car's
image bounding box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.config import WorldConfig
from bevfg.sim.mesh import Mat, ObjectTable
from bevfg.sim.props import car_paint
from bevfg.sim.roads import RoadNetwork
from bevfg.sim.terrain import Terrain
from bevfg.types import Camera

# Moving-car parts as (half length factor, half width factor, z0, z1, material).
_DYN_PARTS = ((0.92, 0.95, 0.12, 0.32, Mat.TYRE), (1.0, 1.0, 0.32, 1.0, Mat.CAR), (0.55, 0.9, 1.0, 1.48, Mat.GLASS))
_NEAR_M = 90.0  # cars farther than this from the camera are not intersected, metres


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


def place_moving_cars(
    cfg: WorldConfig, roads: RoadNetwork, rng: np.random.Generator, objects: ObjectTable
) -> MovingCars:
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
        obj[k] = objects.new(car_paint(rng))
    return MovingCars(
        axis, offset, s0, speed, rng.uniform(1.95, 2.45, n), rng.uniform(0.85, 0.95, n), obj.astype(np.int64), span
    )


@dataclass(frozen=True)
class _CarFrame:
    """One car at one instant: centre (cx, cy) on the ground at height z0, heading (cos, sin)
    = (c, s), half length hl and half width hw (metres). Its frame: x forward, z up from z0."""

    cx: float
    cy: float
    z0: float
    c: float
    s: float
    hl: float
    hw: float

    def corners(self) -> np.ndarray:
        """World corners (8, 3) of the box around the car (1.5 m high)."""
        cx, cy, c, s = self.cx, self.cy, self.c, self.s
        return np.array(
            [
                [cx + c * a - s * b, cy + s * a + c * b, self.z0 + zz]
                for a in (-self.hl, self.hl)
                for b in (-self.hw, self.hw)
                for zz in (0.0, 1.5)
            ]
        )

    def point_to_car(self, p: np.ndarray) -> np.ndarray:
        """World point p (3,) in the car frame."""
        c, s = self.c, self.s
        dx, dy = p[0] - self.cx, p[1] - self.cy
        return np.array([c * dx + s * dy, -s * dx + c * dy, p[2] - self.z0])

    def dirs_to_car(self, d: np.ndarray) -> np.ndarray:
        """World directions d (M, 3) in the car frame, components of magnitude below 1e-12 set to 1e-12."""
        c, s = self.c, self.s
        D = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], -1)
        return np.where(np.abs(D) < 1e-12, 1e-12, D)

    def dirs_to_world(self, n: np.ndarray) -> np.ndarray:
        """Car-frame directions n (M, 3) in the world."""
        c, s = self.c, self.s
        return np.stack([c * n[:, 0] - s * n[:, 1], s * n[:, 0] + c * n[:, 1], n[:, 2]], -1)


def _box_pixels(camera: Camera, T_cW: np.ndarray, corners_W: np.ndarray) -> np.ndarray | None:
    """Pixel indices (row-major) of the image bounding box of corners_W (8, 3), widened by a pixel;
    all pixels when the box is partly behind the camera; None when it is out of view."""
    W, H, K = camera.width, camera.height, camera.K
    pc = corners_W @ T_cW[:3, :3].T + T_cW[:3, 3]
    if (pc[:, 2] <= 0.05).all():
        return None
    if not (pc[:, 2] > 0.05).all():
        return np.arange(W * H)
    px = pc[:, :2] / pc[:, 2:] * [K[0, 0], K[1, 1]] + K[:2, 2]
    u0, v0 = np.floor(px.min(0)).astype(int) - 1
    u1, v1 = np.ceil(px.max(0)).astype(int) + 1
    u0, u1 = max(u0, 0), min(u1, W - 1)
    v0, v1 = max(v0, 0), min(v1, H - 1)
    if u0 > u1 or v0 > v1:
        return None
    uu, vv = np.meshgrid(np.arange(u0, u1 + 1), np.arange(v0, v1 + 1))
    return (vv * W + uu).ravel()


def _hit_car(car: _CarFrame, car_obj: int, o: np.ndarray, d: np.ndarray, idx: np.ndarray, th, mat, obj, normal) -> None:
    """Slab test of rays idx (M,) from o (3,) along d (N, 3) against the parts of one car; closer
    hits than th overwrite th, mat, obj and normal (N,) / (N, 3) in place."""
    ol = car.point_to_car(o)
    D = car.dirs_to_car(d[idx])
    hl, hw = car.hl, car.hw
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
        obj[sel] = car_obj
        normal[sel] = car.dirs_to_world(nl)


def cast_cars(
    cars: MovingCars, terrain: Terrain, camera: Camera, T_Wc: np.ndarray, d: np.ndarray, t: float, hit, full: bool
) -> None:
    """Intersect the cars at time t (s) with rays d (N, 3) (world) from camera pose T_Wc (4, 4).

    ``hit`` = (t, mat, obj, normal) arrays (N,) / (N, 3) of the static scene's hits, updated in
    place where a car is closer. ``full``: d holds every pixel of ``camera`` in row-major order,
    so only the rays inside each car's image bounding box need testing.
    """
    if len(cars) == 0:
        return
    o = T_Wc[:3, 3]
    cx, cy, yaw = cars.pose(t)
    near = np.hypot(cx - o[0], cy - o[1]) < _NEAR_M
    T_cW = np.linalg.inv(T_Wc)
    for k in np.nonzero(near)[0]:
        z0 = float(terrain.height(cx[k], cy[k]))
        car = _CarFrame(cx[k], cy[k], z0, np.cos(yaw[k]), np.sin(yaw[k]), cars.half_len[k], cars.half_wid[k])
        idx = _box_pixels(camera, T_cW, car.corners()) if full else np.arange(len(d))
        if idx is not None:
            _hit_car(car, cars.obj[k], o, d, idx, *hit)


def shadow_cars(
    cars: MovingCars, terrain: Terrain, t: float, origin: np.ndarray, p: np.ndarray, sun: np.ndarray, blocked
) -> None:
    """Mark the points whose ray towards the sun passes through a car at time t (s).

    origin: (3,) camera position (only cars within ``_NEAR_M`` of it cast shadows); p: (M, 3) float
    shadow-ray origins, world; sun: (3,) unit direction towards the sun; blocked: (M,) bool, set True
    in place where a car part is in the way.
    """
    if len(cars) == 0 or len(p) == 0:
        return
    cx, cy, yaw = cars.pose(t)
    reach = 1.5 * float(np.hypot(sun[0], sun[1])) / max(float(sun[2]), 0.05)  # a 1.5 m high shadow's length
    near = np.nonzero(np.hypot(cx - origin[0], cy - origin[1]) < _NEAR_M)[0]
    for k in near:
        r = float(np.hypot(cars.half_len[k], cars.half_wid[k])) + reach + 0.1
        sel = np.nonzero((np.abs(p[:, 0] - cx[k]) < r) & (np.abs(p[:, 1] - cy[k]) < r))[0]
        if not len(sel):
            continue
        z0 = float(terrain.height(cx[k], cy[k]))
        car = _CarFrame(cx[k], cy[k], z0, np.cos(yaw[k]), np.sin(yaw[k]), cars.half_len[k], cars.half_wid[k])
        q = p[sel].astype(np.float64)
        dx, dy = q[:, 0] - car.cx, q[:, 1] - car.cy
        ol = np.stack([car.c * dx + car.s * dy, -car.s * dx + car.c * dy, q[:, 2] - car.z0], -1)
        D = car.dirs_to_car(np.asarray(sun, dtype=np.float64)[None])[0]
        hit = np.zeros(len(sel), dtype=bool)
        for fa, fb, za, zb, _ in _DYN_PARTS:
            lo = np.array([-car.hl * fa, -car.hw * fb, za])
            hi = np.array([car.hl * fa, car.hw * fb, zb])
            t1, t2 = (lo - ol) / D, (hi - ol) / D
            tmin = np.minimum(t1, t2).max(1)
            tmax = np.maximum(t1, t2).min(1)
            hit |= tmax >= np.maximum(tmin, 0.0)
        blocked[sel[hit]] = True

"""The scene of one sequence: roads, terrain, the driven route, the body poses and the world mesh.

Pure numpy and light to import (no Open3D, no OpenCV), so that an albedo helper process can
build it (:meth:`bevfg.sim.workers.AlbedoWorkers.request_scene`) while the renderer's process
imports Open3D: the same code and seed streams give the same bytes wherever it runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.config import SimConfig
from bevfg.sim.roads import make_roads
from bevfg.sim.route import plan_route
from bevfg.sim.terrain import Terrain
from bevfg.sim.traffic import MovingCars
from bevfg.sim.vehicle import BodyState, Motion, body_poses, drive
from bevfg.sim.world import World, build_world


def rng(seed: int, stream: int, *more: int) -> np.random.Generator:
    """The generator of random stream ``(seed, stream, *more)``."""
    return np.random.default_rng([seed, stream, *more])


@dataclass(frozen=True)
class Scene:
    """What :func:`build_scene` makes: motion and body poses at the sensor rate (M samples), the world."""

    motion: Motion
    body: BodyState
    world: World
    frame_idx: np.ndarray  # (frames,) index into the log of each camera frame


def build_scene(cfg: SimConfig, seed: int) -> Scene:
    """Roads, terrain, route, drive and world of ``cfg`` and ``seed`` (random streams 1-5)."""
    ratio = round(cfg.sensors.rate_hz / cfg.camera_rate_hz)
    n_log = (cfg.frames - 1) * ratio + 1
    duration = (n_log - 1) / cfg.sensors.rate_hz
    roads = make_roads(cfg.world, rng(seed, 1))
    terrain = Terrain.make(cfg.world, rng(seed, 1, 1))
    route = plan_route(roads, cfg.vehicle, rng(seed, 2), duration * cfg.vehicle.max_mps + 200.0)
    motion = drive(route, cfg.vehicle, rng(seed, 3), n_log, cfg.sensors.rate_hz)
    body = body_poses(motion, terrain, cfg.vehicle, rng(seed, 4))
    world = build_world(cfg.world, roads, terrain, np.c_[motion.x, motion.y], rng(seed, 5), seed)
    frame_idx = np.arange(cfg.frames) * ratio
    world.moving = drop_colliding(world.moving, motion, frame_idx, 1.0 / cfg.camera_rate_hz)
    return Scene(motion, body, world, frame_idx)


def drop_colliding(cars: MovingCars, motion: Motion, frame_idx: np.ndarray, dt_frame: float) -> MovingCars:
    """Remove moving cars that would overlap the ego car at any camera frame."""
    if len(cars) == 0:
        return cars
    keep = np.ones(len(cars), dtype=bool)
    for f, k in enumerate(frame_idx):
        cx, cy, _ = cars.pose(f * dt_frame)
        dx, dy = cx - motion.x[k], cy - motion.y[k]
        c, s = np.cos(motion.yaw[k]), np.sin(motion.yaw[k])
        lon, lat = c * dx + s * dy, -s * dx + c * dy
        keep &= ~((np.abs(lon - 1.3) < cars.half_len + 3.2) & (np.abs(lat) < cars.half_wid + 1.6))
    sel = np.nonzero(keep)[0]
    return MovingCars(
        cars.axis[sel],
        cars.offset[sel],
        cars.s0[sel],
        cars.speed[sel],
        cars.half_len[sel],
        cars.half_wid[sel],
        cars.obj[sel],
        cars.span,
    )

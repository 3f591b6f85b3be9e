"""Vehicle motion: a kinematic bicycle model driving a route, and the body poses it gives.

1. :func:`bevfg.sim.route.plan_route` lays the route (lane centre line, speed limits, stops).
2. :func:`drive` integrates a rear-axle kinematic bicycle model (``x' = v cos psi``,
   ``y' = v sin psi``, ``psi' = v tan(delta) / L``) following the route with pure
   pursuit steering (first-order steering lag) and a jerk-limited speed controller,
   at ``substeps`` times the log rate.
3. :func:`body_poses` adds terrain pitch/roll and optional vibration (pitch, roll and
   height jitter, plus pitch from braking and acceleration) to give SE(3) body poses.

The body origin is the rear-axle centre on the ground; there is no side slip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.config import VehicleConfig
from bevfg.sim.route import STEP_M, Route
from bevfg.sim.terrain import Terrain


@dataclass(frozen=True)
class Motion:
    """Planar ground-truth motion sampled at the log rate.

    Attributes:
        t: (N,) seconds from 0.
        x, y, yaw: (N,) world pose of the body origin (metres, radians, unwrapped yaw).
        v: (N,) forward speed, m/s.
        omega: (N,) yaw rate dpsi/dt, rad/s.
        accel: (N,) longitudinal acceleration, m/s^2.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    accel: np.ndarray


class _Stops:
    """The stop points still ahead of the vehicle and the time waited at the current one."""

    def __init__(self, route: Route):
        self.ahead = list(zip(route.stops.tolist(), route.stop_s.tolist(), strict=True))
        self.dwell = 0.0  # seconds

    def limit(self, v_t: float, s_cur: float, v: float, dt: float, decel: float) -> float:
        """Speed target v_t capped by the braking envelope (``0.6 decel``) of the next stop, 0 while
        waiting there; counts the wait at arc length s_cur and speed v over a step dt."""
        if not self.ahead:
            return v_t
        s_stop, t_stop = self.ahead[0]
        gap = s_stop - s_cur
        v_t = min(v_t, np.sqrt(2 * 0.6 * decel * max(gap, 0.0)))
        if gap < 1.0 and v < 0.25:
            v_t = 0.0
            self.dwell += dt
            if self.dwell >= t_stop:
                self.ahead.pop(0)
                self.dwell = 0.0
        elif gap < -3.0:  # passed without stopping (started beyond it)
            self.ahead.pop(0)
        return v_t


def _closest(xy: np.ndarray, idx: int, x: float, y: float) -> int:
    """Index of the route point (of xy (N, 2)) closest to (x, y), searched forward from idx."""
    w = slice(idx, min(idx + 80, len(xy)))
    dd = np.sum((xy[w] - (x, y)) ** 2, axis=1)
    return idx + int(np.argmin(dd))


def _pure_pursuit(xy: np.ndarray, idx: int, x: float, y: float, yaw: float, v: float, L: float) -> float:
    """Steering angle (rad, within +-0.6) towards the route point a speed-dependent look-ahead
    past idx, for a rear axle at (x, y) heading yaw at speed v with wheelbase L."""
    Ld = float(np.clip(2.5 + 0.55 * v, 4.0, 14.0))
    j = min(idx + int(Ld / STEP_M), len(xy) - 1)
    dx, dy = xy[j, 0] - x, xy[j, 1] - y
    alpha = np.arctan2(dy, dx) - yaw
    alpha = (alpha + np.pi) % (2 * np.pi) - np.pi
    return float(np.clip(np.arctan2(2 * L * np.sin(alpha), Ld), -0.6, 0.6))


def drive(
    route: Route, cfg: VehicleConfig, rng: np.random.Generator, n: int, rate_hz: float, substeps: int = 4
) -> Motion:
    """Drive ``route`` with the bicycle model for ``n`` samples at ``rate_hz``."""
    dt = 1.0 / (rate_hz * substeps)
    xy, s_path, vmax = route.xy, route.s, route.v_max
    stops = _Stops(route)
    d0 = xy[1] - xy[0]
    x, y, yaw = float(xy[0, 0]), float(xy[0, 1]), float(np.arctan2(d0[1], d0[0]))
    v = float(min(rng.uniform(*cfg.start_mps), vmax[0]))
    acc, delta, idx = 0.0, 0.0, 0
    L = cfg.wheelbase_m
    out = np.zeros((n, 7))
    jerk = 3.0  # m/s^3
    for k in range(n * substeps):
        idx = _closest(xy, idx, x, y)
        if idx >= len(xy) - 2:
            raise RuntimeError("the route is too short for the requested number of frames")
        # speed target: profile, braking envelope of the next stop, dwell
        v_t = float(vmax[min(idx + int(2.0 / STEP_M), len(vmax) - 1)])
        v_t = stops.limit(min(v_t, float(vmax[idx]) + 1.0), s_path[idx], v, dt, cfg.decel_mps2)
        a_cmd = float(np.clip(1.2 * (v_t - v), -cfg.decel_mps2, cfg.accel_mps2))
        acc += float(np.clip(a_cmd - acc, -jerk * dt, jerk * dt))
        if v <= 0.0 and acc < 0:
            acc = 0.0
        delta += (_pure_pursuit(xy, idx, x, y, yaw, v, L) - delta) * min(1.0, dt / 0.12)
        if k % substeps == 0:
            out[k // substeps] = (k * dt, x, y, yaw, v, v * np.tan(delta) / L, acc)
        # integrate (midpoint rule for the heading)
        v_new = max(0.0, v + acc * dt)
        v_mid = 0.5 * (v + v_new)
        om = v_mid * np.tan(delta) / L
        yaw_mid = yaw + 0.5 * om * dt
        x += v_mid * np.cos(yaw_mid) * dt
        y += v_mid * np.sin(yaw_mid) * dt
        yaw += om * dt
        v = v_new
    t = np.arange(n) / rate_hz
    return Motion(t, out[:, 1], out[:, 2], out[:, 3], out[:, 4], out[:, 5], out[:, 6])


def _band_noise(rng: np.random.Generator, t: np.ndarray, std: float, hz: float, m: int = 7) -> np.ndarray:
    """Smooth zero-mean noise with std ``std`` and content around ``hz`` (sum of sinusoids)."""
    f = hz * rng.uniform(0.3, 2.0, m)
    ph = rng.uniform(0, 2 * np.pi, m)
    a = rng.uniform(0.5, 1.0, m)
    sig = (a[:, None] * np.sin(2 * np.pi * f[:, None] * t + ph[:, None])).sum(0)
    return sig * (std / np.sqrt(0.5 * np.sum(a**2)))


@dataclass(frozen=True)
class BodyState:
    """Full SE(3) body state at the log rate: poses (N, 4, 4) and Euler angles (N,) each."""

    T_Wb: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    gyro_z: np.ndarray  # true body-frame z angular rate, rad/s


def body_poses(motion: Motion, terrain: Terrain, cfg: VehicleConfig, rng: np.random.Generator) -> BodyState:
    """Body poses ``T_Wb = [Rz(yaw) Ry(pitch) Rx(roll), (x, y, h(x, y) + dz)]``.

    Pitch and roll come from the terrain grade under the vehicle plus, when
    ``cfg.jitter``, vibration (growing with speed) and pitch from acceleration.
    """
    t, x, y, yaw = motion.t, motion.x, motion.y, motion.yaw
    gx, gy = terrain.gradient(x, y)
    c, s = np.cos(yaw), np.sin(yaw)
    pitch = -np.arctan(gx * c + gy * s)
    roll = np.arctan(-gx * s + gy * c)
    z = terrain.height(x, y)
    if cfg.jitter:
        speed_gain = 0.3 + np.clip(motion.v / 10.0, 0.0, 1.2)
        pitch = pitch + speed_gain * _band_noise(rng, t, np.radians(cfg.pitch_jitter_deg), cfg.jitter_hz)
        pitch = pitch - np.radians(0.35) * motion.accel  # nose dives when braking
        roll = roll + speed_gain * _band_noise(rng, t, np.radians(cfg.roll_jitter_deg), cfg.jitter_hz)
        z = z + speed_gain * _band_noise(rng, t, cfg.z_jitter_m, 2.0 * cfg.jitter_hz)
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    R = np.zeros((len(t), 3, 3))
    # R = Rz(yaw) @ Ry(pitch) @ Rx(roll)
    R[:, 0, 0] = c * cp
    R[:, 0, 1] = c * sp * sr - s * cr
    R[:, 0, 2] = c * sp * cr + s * sr
    R[:, 1, 0] = s * cp
    R[:, 1, 1] = s * sp * sr + c * cr
    R[:, 1, 2] = s * sp * cr - c * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3] = R
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = x, y, z
    # body rate about z for ZYX Euler angles: r = psi' cos(theta) cos(phi) - theta' sin(phi)
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    dpitch = np.gradient(pitch, dt) if len(t) > 1 else np.zeros_like(t)
    gyro_z = motion.omega * cp * cr - dpitch * sr
    return BodyState(T, roll, pitch, gyro_z)

"""Vehicle motion: a route through the road grid and a kinematic bicycle model driving it.

1. :func:`plan_route` walks the grid (straight on or turning at each crossing, lane
   changes on two-lane roads) and samples the lane centre line densely, with a
   speed limit per point (cruise speed of the block, slow zones, the curvature limit
   ``sqrt(a_lat / kappa)``) and optional stop points before crossings.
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
from bevfg.sim.world import RoadNetwork, Terrain

_DIRS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])  # E, N, W, S
_DS = 0.25  # route sampling step, metres


@dataclass(frozen=True)
class Route:
    """A densely sampled lane centre line to follow.

    Attributes:
        xy: (N, 2) world points, metres, ``_DS`` apart along the path.
        s: (N,) arc length, metres.
        v_max: (N,) speed limit at each point, m/s (already acceleration-limited).
        stops: (M,) arc lengths of stop points, metres, increasing.
        stop_s: (M,) dwell time at each stop, seconds.
    """

    xy: np.ndarray
    s: np.ndarray
    v_max: np.ndarray
    stops: np.ndarray
    stop_s: np.ndarray


def _right(d: np.ndarray) -> np.ndarray:
    return np.array([d[1], -d[0]])


def _road_of(roads: RoadNetwork, node: tuple[int, int], h: int):
    """(lanes, lane width, half width of the crossing road) for travel in direction h from node."""
    i, j = node
    if h % 2 == 0:  # E/W: along y-road j, crossing x-roads
        return int(roads.yr.lanes[j]), float(roads.yr.lane_w[j]), float(roads.xr.half_width[i])
    return int(roads.xr.lanes[i]), float(roads.xr.lane_w[i]), float(roads.yr.half_width[j])


def _step(node, h):
    return (node[0] + int(_DIRS[h][0]), node[1] + int(_DIRS[h][1]))


def plan_route(roads: RoadNetwork, cfg: VehicleConfig, rng: np.random.Generator, length_m: float) -> Route:
    """Random drive through the grid of at least ``length_m`` metres, starting mid-block near the origin."""
    nx, ny = len(roads.xr.pos), len(roads.yr.pos)
    ci, cj = nx // 2, ny // 2

    def inside(n):
        return 1 <= n[0] < nx - 1 and 1 <= n[1] < ny - 1

    h = int(rng.integers(4))
    node = (ci, cj)
    lanes, lw, _ = _road_of(roads, node, h)
    lane = int(rng.integers(lanes))
    pts: list[np.ndarray] = []
    vlim: list[np.ndarray] = []
    stops: list[float] = []
    stop_s: list[float] = []
    total = 0.0

    def emit(p: np.ndarray, v: np.ndarray):
        nonlocal total
        if pts:
            prev = pts[-1][-1]
            if np.linalg.norm(p[0] - prev) < 1e-6:
                p, v = p[1:], v[1:]
        if len(p):
            start = pts[-1][-1] if pts else p[0]
            seg = np.concatenate([[start], p])
            total += float(np.linalg.norm(np.diff(seg, axis=0), axis=1).sum())
            pts.append(p)
            vlim.append(v)

    def cruise() -> float:
        u = rng.random()
        if u < cfg.fast_prob:
            return float(rng.uniform(max(cfg.cruise_mps[1], 10.0), cfg.max_mps))
        if u < cfg.fast_prob + cfg.slow_prob:
            return float(rng.uniform(2.5, 4.5))
        return float(rng.uniform(*cfg.cruise_mps))

    first = True  # the start is a point part way along the first block
    a_prev = 0.0
    while total < length_m:
        d = _DIRS[h]
        nxt = _step(node, h)
        # choose the move at the next crossing
        options = [(turn, (h + dh) % 4) for turn, dh in (("straight", 0), ("left", 1), ("right", -1))]
        options = [o for o in options if inside(_step(nxt, o[1]))]
        straight = [o for o in options if o[0] == "straight"]
        turns = [o for o in options if o[0] != "straight"]
        if straight and (not turns or rng.random() >= cfg.turn_prob):
            turn, h2 = straight[0]
        else:
            turn, h2 = turns[int(rng.integers(len(turns)))]
        lanes, lw, _ = _road_of(roads, node, h)
        lanes2, lw2, _ = _road_of(roads, nxt, h2)
        _, _, hw_turn_onto = _road_of(roads, nxt, h)  # half width of the crossing road
        # lane needed at the end of this leg, and lane after the crossing
        lane_end = lanes - 1 if turn == "right" else (0 if turn == "left" else min(lane, lanes - 1))
        if turn == "straight" and lanes > 1 and rng.random() < cfg.lane_change_prob:
            lane_end = 1 - lane
        lane2 = lanes2 - 1 if turn == "right" else (0 if turn == "left" else min(lane_end, lanes2 - 1))
        o0 = (lane + 0.5) * lw
        o1 = (lane_end + 0.5) * lw
        B = roads.node(*nxt)
        A = roads.node(*node)
        r = _right(d)
        # leg along the centre line coordinate a (0 at A, |B - A| at B)
        L = float(np.dot(B - A, d))
        if turn == "straight":
            a1 = L - hw_turn_onto - 1.0  # intersection entry
            R = 0.0
        else:
            o_out = (lane2 + 0.5) * lw2
            if turn == "right":
                R = max(6.0, hw_turn_onto - o_out + 1.0)
                p_along = -o_out
            else:
                R = max(6.0, hw_turn_onto + o_out + 1.0)
                p_along = o_out
            a1 = L + p_along - R
        if first:
            a0 = float(rng.uniform(0.25, 0.6)) * L
            first = False
        else:
            a0 = a_prev
        a = np.arange(a0, a1, _DS)
        if len(a) < 2:
            a = np.array([a0, max(a1, a0 + _DS)])
        # lateral offset with a smooth lane change somewhere in the leg
        off = np.full(len(a), o0)
        if o1 != o0:
            span = min(max(15.0, 0.5 * (a1 - a0)), 40.0)
            c = rng.uniform(a0 + span / 2, max(a0 + span / 2, a1 - span / 2 - 5.0))
            w = np.clip((a - (c - span / 2)) / span, 0, 1)
            off = o0 + (o1 - o0) * (0.5 - 0.5 * np.cos(np.pi * w))
        p = A + a[:, None] * d + off[:, None] * r
        # cruise speed with a slow +-20 % modulation (traffic flow), sometimes a slow zone
        wave = 1.0 + 0.2 * np.sin(2 * np.pi * a / rng.uniform(40.0, 90.0) + rng.uniform(0, 2 * np.pi))
        v = cruise() * wave
        if rng.random() < 0.15 and a1 - a0 > 40:  # a slow zone (traffic ahead)
            c = rng.uniform(a0 + 10, a1 - 10)
            v[np.abs(a - c) < rng.uniform(5, 12)] = rng.uniform(1.5, 4.0)
        emit(p, v)
        if inside(nxt) and rng.random() < cfg.stop_prob:
            stops.append(total - 1.5)
            stop_s.append(float(rng.uniform(*cfg.stop_s)))
        # the crossing: an arc for a turn; the straight case continues next leg
        if turn == "straight":
            a_prev = a1 - L  # in the next leg's coordinates (from node nxt)
            a_prev = float(a_prev)
            lane = lane_end
        else:
            d2 = _DIRS[h2]
            r2 = _right(d2)
            o_in = o1
            o_out = (lane2 + 0.5) * lw2
            P = B + r * o_in + r2 * o_out
            T1 = P - R * d
            n_side = -r if turn == "left" else r
            centre = T1 + R * n_side
            phi0 = np.arctan2(*(T1 - centre)[::-1])
            dphi = (np.pi / 2) if turn == "left" else (-np.pi / 2)
            m = max(3, int(np.ceil(R * np.pi / 2 / _DS)))
            ph = phi0 + dphi * np.arange(1, m + 1) / m
            arc = centre + R * np.c_[np.cos(ph), np.sin(ph)]
            v_turn = min(cruise(), np.sqrt(cfg.lateral_acc_mps2 * R))
            emit(arc, np.full(m, v_turn))
            T2 = P + R * d2
            a_prev = float(np.dot(T2 - B, d2))
            lane = lane2
        node, h = nxt, h2
    xy = np.concatenate(pts)
    v = np.concatenate(vlim)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    v = np.minimum(v, cfg.max_mps)
    # acceleration limits: forward pass (accelerate) and backward pass (brake)
    ds = np.diff(s)
    for k in range(1, len(v)):
        v[k] = min(v[k], np.sqrt(v[k - 1] ** 2 + 2 * 0.8 * cfg.accel_mps2 * ds[k - 1]))
    for k in range(len(v) - 2, -1, -1):
        v[k] = min(v[k], np.sqrt(v[k + 1] ** 2 + 2 * 0.7 * cfg.decel_mps2 * ds[k]))
    return Route(xy, s, v, np.array(stops), np.array(stop_s))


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


def drive(
    route: Route, cfg: VehicleConfig, rng: np.random.Generator, n: int, rate_hz: float, substeps: int = 4
) -> Motion:
    """Drive ``route`` with the bicycle model for ``n`` samples at ``rate_hz``."""
    dt = 1.0 / (rate_hz * substeps)
    xy, s_path, vmax = route.xy, route.s, route.v_max
    stops = list(zip(route.stops.tolist(), route.stop_s.tolist(), strict=True))
    d0 = xy[1] - xy[0]
    x, y, yaw = float(xy[0, 0]), float(xy[0, 1]), float(np.arctan2(d0[1], d0[0]))
    v = float(min(rng.uniform(*cfg.start_mps), vmax[0]))
    acc, delta, idx, dwell = 0.0, 0.0, 0, 0.0
    L = cfg.wheelbase_m
    out = np.zeros((n, 7))
    jerk = 3.0  # m/s^3
    for k in range(n * substeps):
        # closest route point, searched forward from the last one
        w = slice(idx, min(idx + 80, len(xy)))
        dd = np.sum((xy[w] - (x, y)) ** 2, axis=1)
        idx = idx + int(np.argmin(dd))
        if idx >= len(xy) - 2:
            raise RuntimeError("the route is too short for the requested number of frames")
        s_cur = s_path[idx]
        # speed target: profile, braking envelope of the next stop, dwell
        v_t = float(vmax[min(idx + int(2.0 / _DS), len(vmax) - 1)])
        v_t = min(v_t, float(vmax[idx]) + 1.0)
        if stops:
            s_stop, t_stop = stops[0]
            gap = s_stop - s_cur
            v_t = min(v_t, np.sqrt(2 * 0.6 * cfg.decel_mps2 * max(gap, 0.0)))
            if gap < 1.0 and v < 0.25:
                v_t = 0.0
                dwell += dt
                if dwell >= t_stop:
                    stops.pop(0)
                    dwell = 0.0
            elif gap < -3.0:  # passed without stopping (started beyond it)
                stops.pop(0)
        a_cmd = float(np.clip(1.2 * (v_t - v), -cfg.decel_mps2, cfg.accel_mps2))
        acc += float(np.clip(a_cmd - acc, -jerk * dt, jerk * dt))
        if v <= 0.0 and acc < 0:
            acc = 0.0
        # pure pursuit steering
        Ld = float(np.clip(2.5 + 0.55 * v, 4.0, 14.0))
        j = min(idx + int(Ld / _DS), len(xy) - 1)
        dx, dy = xy[j, 0] - x, xy[j, 1] - y
        alpha = np.arctan2(dy, dx) - yaw
        alpha = (alpha + np.pi) % (2 * np.pi) - np.pi
        d_cmd = float(np.clip(np.arctan2(2 * L * np.sin(alpha), Ld), -0.6, 0.6))
        delta += (d_cmd - delta) * min(1.0, dt / 0.12)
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

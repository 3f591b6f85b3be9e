"""A route through the road grid: the lane centre line to follow, with speed limits and stops.

:func:`plan_route` walks the grid (straight on or turning at each crossing, lane changes on
two-lane roads) and samples the lane centre line densely, with a speed limit per point
(cruise speed of the block, slow zones, the curvature limit ``sqrt(a_lat / kappa)``) and
optional stop points before crossings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.config import VehicleConfig
from bevfg.sim.roads import RoadNetwork

_DIRS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])  # E, N, W, S
STEP_M = 0.25  # route sampling step, metres


@dataclass(frozen=True)
class Route:
    """A densely sampled lane centre line to follow.

    Attributes:
        xy: (N, 2) world points, metres, ``STEP_M`` apart along the path.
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


def _cruise(cfg: VehicleConfig, rng: np.random.Generator) -> float:
    """Cruise speed of a block, m/s: usually in ``cfg.cruise_mps``, sometimes fast or slow."""
    u = rng.random()
    if u < cfg.fast_prob:
        return float(rng.uniform(max(cfg.cruise_mps[1], 10.0), cfg.max_mps))
    if u < cfg.fast_prob + cfg.slow_prob:
        return float(rng.uniform(2.5, 4.5))
    return float(rng.uniform(*cfg.cruise_mps))


class _Laid:
    """The route laid so far: polyline pieces with their speed limits, the stops, the length."""

    def __init__(self):
        self.pts: list[np.ndarray] = []
        self.vlim: list[np.ndarray] = []
        self.stops: list[float] = []
        self.stop_s: list[float] = []
        self.total = 0.0  # metres

    def emit(self, p: np.ndarray, v: np.ndarray) -> None:
        """Append points p (n, 2) with speed limits v (n,), dropping a first point that repeats the last."""
        if self.pts:
            prev = self.pts[-1][-1]
            if np.linalg.norm(p[0] - prev) < 1e-6:
                p, v = p[1:], v[1:]
        if len(p):
            start = self.pts[-1][-1] if self.pts else p[0]
            seg = np.concatenate([[start], p])
            self.total += float(np.linalg.norm(np.diff(seg, axis=0), axis=1).sum())
            self.pts.append(p)
            self.vlim.append(v)

    def stop_here(self, dwell_s: float) -> None:
        """A stop 1.5 m before the end of the route so far, for ``dwell_s`` seconds."""
        self.stops.append(self.total - 1.5)
        self.stop_s.append(dwell_s)

    def route(self, cfg: VehicleConfig) -> Route:
        """The finished route, its speed limits capped at ``cfg.max_mps`` and acceleration-limited."""
        xy = np.concatenate(self.pts)
        v = np.concatenate(self.vlim)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        v = np.minimum(v, cfg.max_mps)
        # acceleration limits: forward pass (accelerate) and backward pass (brake)
        ds = np.diff(s)
        for k in range(1, len(v)):
            v[k] = min(v[k], np.sqrt(v[k - 1] ** 2 + 2 * 0.8 * cfg.accel_mps2 * ds[k - 1]))
        for k in range(len(v) - 2, -1, -1):
            v[k] = min(v[k], np.sqrt(v[k + 1] ** 2 + 2 * 0.7 * cfg.decel_mps2 * ds[k]))
        return Route(xy, s, v, np.array(self.stops), np.array(self.stop_s))


def _choose_turn(h: int, nxt: tuple[int, int], inside, cfg: VehicleConfig, rng: np.random.Generator):
    """(turn, new heading) at crossing ``nxt`` approached in heading h: straight on with probability
    ``1 - cfg.turn_prob`` where the grid allows, else a random turn that stays ``inside``."""
    options = [(turn, (h + dh) % 4) for turn, dh in (("straight", 0), ("left", 1), ("right", -1))]
    options = [o for o in options if inside(_step(nxt, o[1]))]
    straight = [o for o in options if o[0] == "straight"]
    turns = [o for o in options if o[0] != "straight"]
    if straight and (not turns or rng.random() >= cfg.turn_prob):
        return straight[0]
    return turns[int(rng.integers(len(turns)))]


def _lanes_through(turn: str, lane: int, lanes: int, lanes2: int, cfg: VehicleConfig, rng: np.random.Generator):
    """(lane at the end of this leg, lane after the crossing) for a leg started in ``lane`` of
    ``lanes``, onto a road of ``lanes2``: the outer lane to turn right, the inner to turn left,
    sometimes a lane change when going straight on."""
    lane_end = lanes - 1 if turn == "right" else (0 if turn == "left" else min(lane, lanes - 1))
    if turn == "straight" and lanes > 1 and rng.random() < cfg.lane_change_prob:
        lane_end = 1 - lane
    lane2 = lanes2 - 1 if turn == "right" else (0 if turn == "left" else min(lane_end, lanes2 - 1))
    return lane_end, lane2


def _leg_end(turn: str, L: float, hw_cross: float, o_out: float) -> tuple[float, float]:
    """(a1, R): where the leg ends along its centre line (the crossing is at L) and the turn radius
    (0 straight on), for a crossing road of half width hw_cross and lane offset o_out after the turn."""
    if turn == "straight":
        return L - hw_cross - 1.0, 0.0  # intersection entry
    if turn == "right":
        R = max(6.0, hw_cross - o_out + 1.0)
        p_along = -o_out
    else:
        R = max(6.0, hw_cross + o_out + 1.0)
        p_along = o_out
    return L + p_along - R, R


def _lane_offset(a: np.ndarray, a0: float, a1: float, o0: float, o1: float, rng: np.random.Generator) -> np.ndarray:
    """Lateral offset (n,) at leg coordinates a (n,) in a0..a1: o0, or a smooth change to o1 somewhere."""
    off = np.full(len(a), o0)
    if o1 != o0:
        span = min(max(15.0, 0.5 * (a1 - a0)), 40.0)
        c = rng.uniform(a0 + span / 2, max(a0 + span / 2, a1 - span / 2 - 5.0))
        w = np.clip((a - (c - span / 2)) / span, 0, 1)
        off = o0 + (o1 - o0) * (0.5 - 0.5 * np.cos(np.pi * w))
    return off


def _leg_speed(a: np.ndarray, a0: float, a1: float, cfg: VehicleConfig, rng: np.random.Generator) -> np.ndarray:
    """Speed limits (n,) at leg coordinates a (n,): cruise speed with a slow +-20 % modulation
    (traffic flow), sometimes a slow zone."""
    wave = 1.0 + 0.2 * np.sin(2 * np.pi * a / rng.uniform(40.0, 90.0) + rng.uniform(0, 2 * np.pi))
    v = _cruise(cfg, rng) * wave
    if rng.random() < 0.15 and a1 - a0 > 40:  # a slow zone (traffic ahead)
        c = rng.uniform(a0 + 10, a1 - 10)
        v[np.abs(a - c) < rng.uniform(5, 12)] = rng.uniform(1.5, 4.0)
    return v


def _turn_arc(B, d, r, d2, turn: str, o_in: float, o_out: float, R: float) -> tuple[np.ndarray, float]:
    """(arc (m, 2), a0 of the next leg): the quarter circle of radius R through crossing B (2,),
    from lane offset o_in right of heading d (2,) (right vector r) to o_out right of heading d2."""
    r2 = _right(d2)
    P = B + r * o_in + r2 * o_out
    T1 = P - R * d
    n_side = -r if turn == "left" else r
    centre = T1 + R * n_side
    phi0 = np.arctan2(*(T1 - centre)[::-1])
    dphi = (np.pi / 2) if turn == "left" else (-np.pi / 2)
    m = max(3, int(np.ceil(R * np.pi / 2 / STEP_M)))
    ph = phi0 + dphi * np.arange(1, m + 1) / m
    arc = centre + R * np.c_[np.cos(ph), np.sin(ph)]
    T2 = P + R * d2
    return arc, float(np.dot(T2 - B, d2))


def plan_route(roads: RoadNetwork, cfg: VehicleConfig, rng: np.random.Generator, length_m: float) -> Route:
    """Random drive through the grid of at least ``length_m`` metres, starting mid-block near the origin.

    Leg by leg: choose the move at the next crossing, sample the lane centre line up to the
    crossing (leg coordinate a: 0 at the node left, the node ahead at L), then the turn arc.
    """
    nx, ny = len(roads.xr.pos), len(roads.yr.pos)

    def inside(n):
        return 1 <= n[0] < nx - 1 and 1 <= n[1] < ny - 1

    h = int(rng.integers(4))
    node = (nx // 2, ny // 2)
    lanes, _, _ = _road_of(roads, node, h)
    lane = int(rng.integers(lanes))
    laid = _Laid()
    a_next = None  # where the next leg starts; None: part way along the first block
    while laid.total < length_m:
        d = _DIRS[h]
        nxt = _step(node, h)
        turn, h2 = _choose_turn(h, nxt, inside, cfg, rng)
        lanes, lw, _ = _road_of(roads, node, h)
        lanes2, lw2, _ = _road_of(roads, nxt, h2)
        _, _, hw_cross = _road_of(roads, nxt, h)  # half width of the crossing road
        lane_end, lane2 = _lanes_through(turn, lane, lanes, lanes2, cfg, rng)
        o0, o1, o_out = (lane + 0.5) * lw, (lane_end + 0.5) * lw, (lane2 + 0.5) * lw2
        A, B = roads.node(*node), roads.node(*nxt)
        r = _right(d)
        L = float(np.dot(B - A, d))
        a1, R = _leg_end(turn, L, hw_cross, o_out)
        a0 = float(rng.uniform(0.25, 0.6)) * L if a_next is None else a_next
        a = np.arange(a0, a1, STEP_M)
        if len(a) < 2:
            a = np.array([a0, max(a1, a0 + STEP_M)])
        off = _lane_offset(a, a0, a1, o0, o1, rng)
        laid.emit(A + a[:, None] * d + off[:, None] * r, _leg_speed(a, a0, a1, cfg, rng))
        if inside(nxt) and rng.random() < cfg.stop_prob:
            laid.stop_here(float(rng.uniform(*cfg.stop_s)))
        # the crossing: an arc for a turn; the straight case continues next leg
        if turn == "straight":
            a_next = float(a1 - L)  # in the next leg's coordinates (from node nxt)
            lane = lane_end
        else:
            arc, a_next = _turn_arc(B, d, r, _DIRS[h2], turn, o1, o_out, R)
            laid.emit(arc, np.full(len(arc), min(_cruise(cfg, rng), np.sqrt(cfg.lateral_acc_mps2 * R))))
            lane = lane2
        node, h = nxt, h2
    return laid.route(cfg)

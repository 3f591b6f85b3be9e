"""The road network: a jittered Manhattan grid of roads with lanes, parking strips and kerbs.

World frame: x east, y north, z up, metres. *x-roads* run along y at fixed x, *y-roads*
run along x at fixed y. Each road has 1 or 2 lanes per direction (right-hand traffic),
optional parking strips on both sides and a kerb to the raised pavement of the blocks
between roads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.config import WorldConfig

PARK_W = 2.2  # width of a parking strip, metres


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

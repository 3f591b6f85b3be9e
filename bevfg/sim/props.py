"""What stands on and beside the roads: buildings, trees, street lamps, signs, parked cars.

:class:`Props` adds them to the static mesh, drawing every size, position and colour from
the world's generator in a fixed order (so a seed gives the same city).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.mesh import Mat, MeshBuilder, ObjectTable
from bevfg.sim.roads import RoadNetwork
from bevfg.sim.terrain import Terrain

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
_FACADE_COLOURS = np.array(
    [
        [0.75, 0.7, 0.62],
        [0.6, 0.35, 0.25],
        [0.8, 0.8, 0.78],
        [0.5, 0.52, 0.55],
        [0.85, 0.75, 0.55],
        [0.4, 0.3, 0.25],
    ]
)
_SIGN_COLOURS = np.array([[0.8, 0.1, 0.1], [0.1, 0.25, 0.7], [0.9, 0.9, 0.9], [0.95, 0.8, 0.1], [0.1, 0.5, 0.2]])


def car_paint(rng: np.random.Generator) -> list:
    """Object parameters of a car: r, g, b of its paint and a gloss value."""
    return [*_CAR_COLOURS[rng.integers(len(_CAR_COLOURS))], rng.uniform(0.4, 0.9)]


def _facade_colour(rng: np.random.Generator) -> np.ndarray:
    base = _FACADE_COLOURS[rng.integers(6)]
    return (base * rng.uniform(0.75, 1.15, 3)).clip(0, 1)


def _sign_colour(rng: np.random.Generator) -> np.ndarray:
    return _SIGN_COLOURS[rng.integers(5)]


@dataclass(frozen=True)
class _Edge:
    """One side of a block, walked with the block on the left."""

    p0: np.ndarray  # (2,) start corner, world metres
    d: np.ndarray  # (2,) unit direction along the edge
    nin: np.ndarray  # (2,) unit inward normal
    length: float  # metres

    @property
    def yaw(self) -> float:
        return float(np.arctan2(self.d[1], self.d[0]))

    def at(self, s: float, inward: float) -> np.ndarray:
        """World (x, y) ``s`` metres along the edge and ``inward`` metres into the block."""
        return self.p0 + self.d * s + self.nin * inward


def _edges(rect: tuple[float, float, float, float]) -> list[_Edge]:
    """The four edges of the block (x0, x1, y0, y1), counter-clockwise from (x0, y0)."""
    x0, x1, y0, y1 = rect
    return [
        _Edge(np.array([x0, y0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]), x1 - x0),
        _Edge(np.array([x1, y0]), np.array([0.0, 1.0]), np.array([-1.0, 0.0]), y1 - y0),
        _Edge(np.array([x1, y1]), np.array([-1.0, 0.0]), np.array([0.0, -1.0]), x1 - x0),
        _Edge(np.array([x0, y1]), np.array([0.0, -1.0]), np.array([1.0, 0.0]), y1 - y0),
    ]


class Props:
    """Adds props to a mesh, drawing them from ``rng``; their parameters go into ``objects``."""

    def __init__(
        self, mb: MeshBuilder, objects: ObjectTable, rng: np.random.Generator, terrain: Terrain, roads: RoadNetwork
    ):
        self.mb, self.objects, self.rng = mb, objects, rng
        self.terrain, self.roads = terrain, roads

    def _pavement_z(self, c: np.ndarray):
        """Height of the raised pavement at world (x, y) c (2,)."""
        return self.terrain.height(c[0], c[1]) + self.roads.kerb_h

    def block(self, rect: tuple[float, float, float, float]) -> None:
        """Buildings, trees, lamps and signs along the four edges of the block (x0, x1, y0, y1)."""
        x0, x1, y0, y1 = rect
        inner = min(x1 - x0, y1 - y0) / 2 - self.roads.pavement_w - 1.0
        for edge in _edges(rect):
            self._buildings(edge, inner)
            self._trees(edge)
            self._lamps(edge)
            self._corner_signs(edge)

    def _buildings(self, e: _Edge, inner: float) -> None:
        """A row of boxes with facade parameters, gaps between some; ``inner``: the depth available."""
        rng, pw = self.rng, self.roads.pavement_w
        s = pw + 0.5
        while inner > 4.0 and s < e.length - pw - 4.0:
            front = min(rng.uniform(8.0, 30.0), e.length - pw - 0.5 - s)
            if front < 4.0:
                break
            if rng.random() < 0.8:
                depth = min(rng.uniform(8.0, 22.0), inner)
                setback = rng.uniform(0.0, 2.5)
                c = e.at(s + front / 2, pw + setback + depth / 2)
                zc = self._pavement_z(c)
                height = rng.uniform(5.0, 35.0) if rng.random() < 0.7 else rng.uniform(3.5, 9.0)
                colour = _facade_colour(rng)
                floor = rng.uniform(2.9, 3.8)
                win = rng.uniform(1.6, 4.0)
                obj = self.objects.new(
                    [*colour, floor, win, rng.uniform(0.3, 0.75), rng.uniform(0.25, 0.6), float(rng.integers(0, 3))]
                )
                self.mb.box(c[0], c[1], e.yaw, front / 2, depth / 2, zc - 2.0, zc + height, Mat.WALL, obj, Mat.ROOF)
            s += front + (rng.uniform(0.5, 8.0) if rng.random() < 0.4 else 0.0)

    def _trees(self, e: _Edge) -> None:
        """Trees on the pavement: a trunk and a lumpy crown each."""
        rng = self.rng
        s = rng.uniform(5.0, 15.0)
        while s < e.length - 5.0:
            c = e.at(s, min(1.0, self.roads.pavement_w * 0.4))
            z = self._pavement_z(c)
            trunk_h = rng.uniform(1.8, 3.5)
            leaf = (np.array([0.16, 0.3, 0.1]) * rng.uniform(0.6, 1.5, 3)).clip(0, 1)
            obj = self.objects.new([*leaf, rng.uniform(0.5, 1.0)])
            self.mb.cylinder(c[0], c[1], rng.uniform(0.12, 0.25), z - 0.2, z + trunk_h + 0.5, Mat.TRUNK, obj, n=6)
            r = rng.uniform(1.5, 3.2)
            self.mb.blob(c[0], c[1], z + trunk_h + r * 0.8, r, r, r * rng.uniform(0.8, 1.4), Mat.FOLIAGE, obj, rng)
            s += rng.uniform(7.0, 25.0)

    def _lamps(self, e: _Edge) -> None:
        """Street lamp poles near the kerb."""
        rng = self.rng
        s = rng.uniform(3.0, 20.0)
        while s < e.length - 3.0:
            c = e.at(s, 0.45)
            z = self._pavement_z(c)
            obj = self.objects.new([0.45, 0.46, 0.47])
            self.mb.cylinder(c[0], c[1], 0.08, z, z + rng.uniform(5.5, 8.0), Mat.POLE, obj, n=6)
            s += rng.uniform(20.0, 45.0)

    def _corner_signs(self, e: _Edge) -> None:
        """A sign on a pole near either end of the edge, each with probability 1/2."""
        rng, pw = self.rng, self.roads.pavement_w
        for s in (pw + 1.0, e.length - pw - 1.0):
            if rng.random() < 0.5:
                c = e.at(s, 0.5)
                z = self._pavement_z(c)
                pole = self.objects.new([0.5, 0.5, 0.52])
                top = z + rng.uniform(2.2, 3.0)
                self.mb.cylinder(c[0], c[1], 0.05, z, top, Mat.POLE, pole, n=6)
                sign = self.objects.new([*_sign_colour(rng), float(rng.integers(0, 3))])
                self.mb.box(c[0], c[1], e.yaw, 0.35, 0.03, top - 0.3, top + 0.4, Mat.SIGN, sign)

    def parked_car(self, cx: float, cy: float, yaw: float, hl: float) -> None:
        """A parked car of half length ``hl`` at (cx, cy) on the road: body, cabin and four tyres."""
        rng, mb = self.rng, self.mb
        z = self.terrain.height(cx, cy)
        hw = rng.uniform(0.85, 0.95)
        obj = self.objects.new(car_paint(rng))
        c, s = np.cos(yaw), np.sin(yaw)
        mb.box(cx, cy, yaw, hl, hw, z + 0.3, z + 1.0, Mat.CAR, obj)
        off = rng.uniform(-0.35, 0.1) * hl
        cabin_top = z + rng.uniform(1.4, 1.6)
        mb.box(cx + c * off, cy + s * off, yaw, hl * 0.55, hw * 0.9, z + 1.0, cabin_top, Mat.GLASS, obj, Mat.CAR)
        for fx in (-0.68, 0.68):
            for fy in (-1, 1):
                lx, ly = fx * hl, fy * (hw - 0.12)
                mb.box(cx + c * lx - s * ly, cy + s * lx + c * ly, yaw, 0.33, 0.13, z, z + 0.62, Mat.TYRE, obj)

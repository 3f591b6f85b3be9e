"""The static scene's triangle mesh: material codes, a mesh builder and the object table.

Every triangle carries a material code (:class:`Mat`) and an object index; the object
index selects a row of parameters (colour, facade layout, ...) that the textures of
:mod:`bevfg.sim.materials` read.
"""

from __future__ import annotations

import numpy as np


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


N_PARAMS = 8  # parameters per object: r, g, b (albedo 0..1), then material-specific values


class ObjectTable:
    """Object parameters, one row of ``N_PARAMS`` per object; object 0 has none (all zero)."""

    def __init__(self):
        self._rows: list[list[float]] = [[0.0] * N_PARAMS]

    def new(self, row) -> int:
        """Add an object with parameters ``row`` (at most ``N_PARAMS``, zero-padded); its index."""
        self._rows.append([float(v) for v in row] + [0.0] * (N_PARAMS - len(row)))
        return len(self._rows) - 1

    def array(self) -> np.ndarray:
        """The table, (n_obj, N_PARAMS) float32."""
        return np.array(self._rows, dtype=np.float32)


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

    def blob(self, cx, cy, cz, rx, ry, rz, mat, obj, rng: np.random.Generator, nlat=5, nlon=9, jitter=0.18) -> None:
        """A lumpy ellipsoid (tree crown): radii jittered by up to +-``jitter`` (fraction) per vertex."""
        lat = np.linspace(0, np.pi, nlat + 1)
        lon = np.arange(nlon) * (2 * np.pi / nlon)
        LA, LO = np.meshgrid(lat, lon, indexing="ij")
        jit = 1.0 + rng.uniform(-jitter, jitter, LA.shape)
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

"""Sun cast shadows: one shadow ray towards the sun per lit hit point, against the static mesh
(Open3D ``RaycastingScene.test_occlusions``) and the moving cars (:func:`bevfg.sim.traffic.shadow_cars`).

Each point's visibility depends only on its own ray, so it does not depend on the number of threads.
"""

from __future__ import annotations

import numpy as np

from bevfg.sim.o3d import o3c, o3d
from bevfg.sim.traffic import shadow_cars
from bevfg.sim.world import World


def sunlit(
    scene: o3d.t.geometry.RaycastingScene,
    world: World,
    sun_dir: np.ndarray,
    lam: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    n: np.ndarray,
    dist: np.ndarray,
    hit: dict,
    nthreads: int = 0,
) -> np.ndarray:
    """The Lambert factors lam (M,) of hit points x, y, z (M,) with camera-facing unit normals n (M, 3)
    at dist (M,) metres from the camera, set to 0 where the ray towards the sun sun_dir (3,) meets the
    mesh of ``scene`` or one of ``world``'s moving cars (at ``hit["time"]`` s, near ``hit["origin"]``).

    The rays start a little off the surface (2 cm + 1 mm per 10 m along the normal), so a surface
    does not shadow itself. ``lam`` is not changed.
    """
    lit = np.nonzero(lam > 0)[0]
    if not len(lit):
        return lam
    sun = np.asarray(sun_dir, dtype=np.float32)
    eps = np.float32(0.02) + np.float32(1e-4) * dist[lit]
    rays = np.empty((len(lit), 6), dtype=np.float32)
    for a, c in enumerate((x, y, z)):
        rays[:, a] = c[lit] + n[lit, a] * eps
        rays[:, 3 + a] = sun[a]
    blocked = scene.test_occlusions(o3c.Tensor.from_numpy(rays), nthreads=nthreads).numpy().astype(bool, copy=False)
    shadow_cars(world.moving, world.terrain, hit["time"], hit["origin"], rays[:, :3], sun, blocked)
    lam = lam.copy()
    lam[lit[blocked]] = 0.0
    return lam

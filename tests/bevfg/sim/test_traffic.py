"""Moving traffic: the analytic car intersection, and its image-box shortcut against all rays."""

from __future__ import annotations

import numpy as np
import pytest

import bevfg.sim.render as render
import bevfg.sim.traffic as traffic
from bevfg.sim import load_sim_config, prepare
from bevfg.sim.mesh import Mat
from bevfg.sim.terrain import Terrain
from bevfg.types import Camera


def _one_car(speed: float) -> traffic.MovingCars:
    """A car 2 m long each way of (10, 0), driving along x (on a y-road at y = 0)."""
    one = np.ones(1)
    return traffic.MovingCars(
        np.ones(1, dtype=np.int64), 0 * one, 10 * one, speed * one, 2 * one, 0.9 * one, np.full(1, 7), 1000.0
    )


def _hits(n: int):
    return np.full(n, np.inf, np.float32), np.zeros(n, np.uint8), np.zeros(n, np.int32), np.zeros((n, 3), np.float32)


@pytest.mark.parametrize(
    "z, want_t, want_mat", [(0.2, 8.16, Mat.TYRE), (0.5, 8.0, Mat.CAR), (1.2, 8.9, Mat.GLASS), (1.6, np.inf, 0)]
)
def test_ray_hits_the_car_part_at_its_height(z, want_t, want_mat):
    """A ray along +x at height z hits the part of that height on its rear face (tyres 0.92 x, cabin 0.55 x
    the half length of 2 m), facing -x; above the cabin it misses."""
    T_Wc = np.eye(4)
    T_Wc[2, 3] = z
    hit = _hits(1)
    cam = Camera(np.eye(3), np.eye(4), 1, 1)
    traffic.cast_cars(_one_car(5.0), Terrain(), cam, T_Wc, np.array([[1.0, 0.0, 0.0]], np.float32), 0.0, hit, False)
    t, mat, obj, normal = hit
    np.testing.assert_allclose(t, [want_t], rtol=1e-6, err_msg=f"z = {z}")
    assert mat[0] == want_mat and obj[0] == (7 if want_mat else 0), z
    if want_mat:
        np.testing.assert_allclose(normal[0], [-1.0, 0.0, 0.0], err_msg=f"z = {z}")


def test_car_moves_with_time():
    """At 5 m/s the rear face is 5 m farther after 1 s; driving the other way, 5 m nearer."""
    T_Wc = np.eye(4)
    T_Wc[2, 3] = 0.5
    d = np.array([[1.0, 0.0, 0.0]], np.float32)
    cam = Camera(np.eye(3), np.eye(4), 1, 1)
    for speed, want in ((5.0, 13.0), (-5.0, 3.0)):
        hit = _hits(1)
        traffic.cast_cars(_one_car(speed), Terrain(), cam, T_Wc, d, 1.0, hit, False)
        np.testing.assert_allclose(hit[0], [want], rtol=1e-6, err_msg=f"speed {speed}")


def test_car_image_boxes_give_the_hits_of_all_rays(monkeypatch):
    """Testing only the rays inside each car's image box changes no hit of a full frame."""
    cfg = load_sim_config(None, ["frames=30", "camera.width=160", "camera.height=48", "world.moving_cars=200"])
    sim = prepare(cfg, 5, nthreads=1)
    r, names = sim.renderer, ("t", "mat", "obj", "normal")
    moving_hits = 0
    try:
        for f in range(0, 30, 3):
            T_Wc, t = sim.T_Wc[f], f / 10
            fast = r.cast(T_Wc, r.dirs_cam, t)
            with monkeypatch.context() as m:
                m.setattr(render, "cast_cars", lambda *a: None)
                static = r.cast(T_Wc, r.dirs_cam, t)
            hit = tuple(static[k].copy() for k in names)
            traffic.cast_cars(sim.world.moving, sim.world.terrain, sim.camera, T_Wc, static["dirs"], t, hit, False)
            for name, a in zip(names, hit, strict=True):
                np.testing.assert_array_equal(fast[name], a, err_msg=f"{name}, frame {f}")
            moving_hits += int(np.isin(fast["obj"], sim.world.moving.obj).sum())
    finally:
        r.close()
    assert moving_hits > 100  # the frames do show moving cars

"""prepare() starts the albedo helpers before the world exists; they get it later, same pixels."""

from __future__ import annotations

import numpy as np
import pytest

import bevfg.sim.workers as workers
from bevfg.sim import load_sim_config, prepare

SMALL = ["frames=4", "camera.width=160", "camera.height=48", "world.moving_cars=10"]


@pytest.fixture
def shared_small_frames(monkeypatch):
    monkeypatch.setattr(workers, "_MIN_SHARED_HITS", 0)
    monkeypatch.setattr(workers, "_MIN_CHUNK", 300)


def test_prepare_starts_the_helpers_before_the_first_frame(shared_small_frames, monkeypatch):
    started = []
    real = workers.AlbedoWorkers.__init__

    def spy(self, world, helpers, capacity):
        started.append(world)  # None: started before the world was built
        real(self, world, helpers, capacity)

    monkeypatch.setattr(workers.AlbedoWorkers, "__init__", spy)
    cfg = load_sim_config(None, SMALL)
    sim = prepare(cfg, 5, nthreads=2)
    try:
        assert started == [None] and sim.renderer._workers is not None
        early = sim.renderer.render(sim.T_Wc[2], 0.2, np.random.default_rng(2))
        assert sim.renderer.helper_cpu_s > 0  # the helper shaded
    finally:
        sim.renderer.close()
    one = prepare(cfg, 5, nthreads=1)  # no helpers: everything shaded in this thread
    try:
        assert one.renderer._workers is None
        here = one.renderer.render(one.T_Wc[2], 0.2, np.random.default_rng(2))
    finally:
        one.renderer.close()
    for a, b in zip(early, here, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_helper_without_its_world_is_an_error():
    w = workers.AlbedoWorkers(None, 1, 1000)
    try:
        with pytest.raises(RuntimeError, match="set_world"):
            w.albedo(None, 10)
    finally:
        w.close()


def test_the_first_helper_builds_the_scene_and_a_lost_one_is_built_here(shared_small_frames, monkeypatch):
    """prepare() takes the scene from its helper; where that helper is gone, it builds it itself and the
    renderer starts new helpers: the same pixels either way."""
    from bevfg.sim.scene import build_scene

    cfg = load_sim_config(None, SMALL)
    w = workers.AlbedoWorkers(None, 1, 160 * 48)
    try:
        w.request_scene(cfg, 5)
        scene, here = w.scene(), build_scene(cfg, 5)
        np.testing.assert_array_equal(scene.world.vertices, here.world.vertices)
        np.testing.assert_array_equal(scene.body.T_Wb, here.body.T_Wb)
    finally:
        w.close()
    real = workers.AlbedoWorkers.request_scene

    def lose_the_helper(self, cfg, seed):
        self._procs[0].kill()
        self._procs[0].join()
        real(self, cfg, seed)

    monkeypatch.setattr(workers.AlbedoWorkers, "request_scene", lose_the_helper)
    lost = prepare(cfg, 5, nthreads=2)
    try:
        assert lost.renderer._workers is None  # the dead ones were closed; new ones start at the first frame
        a = lost.renderer.render(lost.T_Wc[2], 0.2, np.random.default_rng(2))
        assert lost.renderer._workers is not None and lost.renderer.helper_cpu_s > 0
    finally:
        lost.renderer.close()
    one = prepare(cfg, 5, nthreads=1)
    try:
        b = one.renderer.render(one.T_Wc[2], 0.2, np.random.default_rng(2))
    finally:
        one.renderer.close()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)

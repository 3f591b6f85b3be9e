"""prepare() starts the albedo helpers before the world exists; they get it later, same pixels."""

from __future__ import annotations

import numpy as np
import pytest

import bevfg.sim.render as render
import bevfg.sim.workers as workers
from bevfg.sim import load_sim_config, prepare

SMALL = ["frames=4", "camera.width=160", "camera.height=48", "world.moving_cars=10"]


@pytest.fixture
def shared_small_frames(monkeypatch):
    monkeypatch.setattr(render, "_MIN_SHARED_HITS", 0)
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

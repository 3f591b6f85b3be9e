"""The fused graph on a fast straight drive: each gyro bias model's online, fixed-lag and batch outputs.

The drive (25 m/s, 300 frames at 10 Hz, an ideal gyro) is the one where a gyro bias state
made the outputs built of each frame's own estimate zigzag sideways by 0.66 m RMS per step
(``experiments/diagnoses/online_zigzag.py``); the chained outputs must not.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bevfg.geometry import se2, se2_relative
from graph.config import BiasModel, OutputModel, load_graph_config
from graph.measurements import integrate_gyro, integrate_wheel
from graph.simulate import VisualSimConfig, simulate_imu_log, simulate_visual_edges, simulate_wheel_log
from graph.smoother import SlidingWindowSmoother

SPEED = 25.0  # m/s
N = 300  # frames at 10 Hz: 30 s, 750 m


def _straight_drive(seed: int = 0):
    stamps = np.arange(N) * 0.1
    gt = se2(SPEED * stamps, np.zeros(N), np.zeros(N))
    rng = np.random.default_rng(seed)
    # Edges of realistic noise: 5 cm + 2 % of the baseline forward, 3 mrad + 1 mrad/m of yaw
    # (0.3 degrees on a one-frame edge at 25 m/s).
    sim = VisualSimConfig(base=(0.05, 0.02, 0.003), per_metre=(0.02, 0.01, 0.001))
    edges, _ = simulate_visual_edges(gt, sim, rng)
    wheel = simulate_wheel_log(stamps, gt, rng, 100.0, 0.0, 0.02, 0.002, 0.05)
    imu = simulate_imu_log(stamps, gt, rng, 100.0, 0.0, 0.0)  # an ideal gyro
    return gt, stamps, edges, wheel, imu


def _lateral_steps(poses: np.ndarray) -> np.ndarray:
    """(N-1,) lateral component of each step T_{k-1,k}, m."""
    return se2_relative(poses[:-1], poses[1:])[:, 1, 2]


def _fuse(cfg, stamps, edges, wheel, imu) -> SlidingWindowSmoother:
    s = SlidingWindowSmoother(cfg, log_warnings=False)
    for k in range(N):
        w = g = None
        if k:
            w = integrate_wheel(wheel, stamps[k - 1], stamps[k], cfg)
            g = integrate_gyro(imu, stamps[k - 1], stamps[k], cfg)
        s.add_frame(k, stamps[k], edges[k], w, g)
    return s


def _final_error(s: SlidingWindowSmoother, name: str, gt: np.ndarray) -> float:
    return float(np.hypot(*(getattr(s, name)().poses[-1, :2, 2] - gt[-1, :2, 2])))


def _lateral_rms(s: SlidingWindowSmoother, name: str) -> float:
    return float(np.sqrt(np.mean(_lateral_steps(getattr(s, name)().poses) ** 2)))


@pytest.mark.slow
def test_gyro_bias_models_on_a_fast_straight_drive():
    gt, stamps, edges, wheel, imu = _straight_drive()
    assert np.sqrt(np.mean(_lateral_steps(gt) ** 2)) < 1e-9
    cfg = load_graph_config("wheel_gyro")
    assert cfg.gyro.bias_model is BiasModel.STATE and cfg.outputs is OutputModel.CHAINED
    no_gyro = dataclasses.replace(cfg, sensors=dataclasses.replace(cfg.sensors, gyro=False))
    without = _fuse(no_gyro, stamps, edges, wheel, imu)
    # The shipped bias state: the gyro makes no final position worse than leaving it out
    # (online 41.5 m, fixed-lag 39.5 m, batch 24.8 m against 45.5, 45.5, 45.4 m), and no output swings sideways.
    s = _fuse(cfg, stamps, edges, wheel, imu)
    for name in ("online", "smoothed", "batch"):
        assert _final_error(s, name, gt) < _final_error(without, name, gt), name
        assert _lateral_rms(s, name) <= 0.05, name
    # Each frame's own estimate moves sideways with every solve's bend of the heading
    # history (docs/graph.md): those outputs swing; the chained ones keep their headings.
    est = _fuse(dataclasses.replace(cfg, outputs=OutputModel.ESTIMATE), stamps, edges, wheel, imu)
    for name in ("online", "smoothed"):
        assert _lateral_rms(est, name) > 0.2, name
        heading = se2_relative(getattr(s, name)().poses, getattr(est, name)().poses)[:, :2, 0]
        np.testing.assert_allclose(heading, np.tile([1.0, 0.0], (N, 1)), atol=1e-9)
    np.testing.assert_allclose(est.batch().poses, s.batch().poses, atol=1e-9)
    # The allowance (for a calibrated gyro, as this ideal one is): no swing in any output.
    allowance = dataclasses.replace(cfg, gyro=dataclasses.replace(cfg.gyro, bias_model=BiasModel.ALLOWANCE))
    s = _fuse(allowance, stamps, edges, wheel, imu)
    for name in ("online", "smoothed", "batch"):
        assert _lateral_rms(s, name) <= 0.05, name

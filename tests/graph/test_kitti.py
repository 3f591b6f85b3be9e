"""The back end on real KITTI 00 ground truth (first few hundred poses), scored with bevfg.eval."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest

from bevfg.eval import evaluate
from bevfg.geometry import body_from_camera_trajectory, se2_inverse, se2_log
from bevfg.io import read_kitti_poses, read_times
from bevfg.types import Trajectory
from graph.config import RobustKernel, load_graph_config
from graph.measurements import integrate_wheel
from graph.simulate import VisualSimConfig, simulate_visual_edges, simulate_wheel_log
from graph.smoother import SlidingWindowSmoother

N = 400  # poses (about 330 m of KITTI 00)


@pytest.fixture(scope="module")
def gt(kitti00_gt) -> Trajectory:
    T_wc = read_kitti_poses(kitti00_gt)[:N]
    stamps = read_times(kitti00_gt.with_name("00_times.txt"))[:N]
    return Trajectory(stamps, body_from_camera_trajectory(T_wc))


def _run(cfg, gt, edges, wheel=None) -> SlidingWindowSmoother:
    s = SlidingWindowSmoother(cfg, T_w0=gt.poses[0])
    for k in range(len(gt)):
        s.add_frame(k, gt.stamps[k], edges[k], wheel=None if wheel is None else wheel[k])
    return s


def _scores(traj, gt) -> tuple[float, float]:
    r = evaluate(gt, traj, planar=True).row()
    return r["rte2d_pct"], r["ate_se3_rmse_m"]


def test_smoothing_kernel_and_wheel_on_kitti00(gt, caplog):
    caplog.set_level(logging.ERROR)
    rng = np.random.default_rng(0)
    edges, outlier = simulate_visual_edges(gt.poses, VisualSimConfig(K=3, outlier_rate=0.02), rng)
    assert outlier.sum() >= 10  # the draw does contain gross outliers
    wlog = simulate_wheel_log(gt.stamps, gt.poses, rng, 100.0, 0.02, 0.02, 0.002, 0.05)
    wcfg = load_graph_config("wheel")
    wheel = [None] + [integrate_wheel(wlog, gt.stamps[k - 1], gt.stamps[k], wcfg) for k in range(1, len(gt))]

    s = _run(load_graph_config("default"), gt, edges)
    raw = _scores(s.raw_chain(), gt)
    lag = _scores(s.smoothed(), gt)
    bat = _scores(s.batch(), gt)
    none = _scores(_run(load_graph_config("no_kernel"), gt, edges).batch(), gt)
    sw = _run(wcfg, gt, edges, wheel)
    fused, fused_lag = _scores(sw.batch(), gt), _scores(sw.smoothed(), gt)
    msg = f"(RTE %, ATE m): raw {raw}, fixed-lag {lag}, batch {bat}, no kernel {none}, batch+wheel {fused}"
    for est in (lag, bat):  # smoothing beats the raw chain on RTE and ATE
        assert est[0] < 0.5 * raw[0] and est[1] < 0.5 * raw[1], msg
    assert bat[0] < 0.5 * none[0] and bat[1] < 0.5 * none[1], msg  # the kernel keeps outliers out
    assert fused[0] < bat[0] and fused_lag[0] < lag[0], msg  # wheel fusion cuts RTE further
    assert sw.wheel_scale("batch") == pytest.approx(1.02, abs=0.003)  # the scale state finds the 2 % error
    assert s.stats.rejected == 0 and s.stats.bridged == 0


@pytest.mark.slow
def test_nees_of_window_final_poses_is_near_3(gt, caplog):
    """Outlier-free Monte Carlo: mean NEES of each frame's estimate when it leaves the window.

    Tolerance: 3 +- 1. The per-run mean is noisy (drift makes errors of successive frames
    strongly correlated; the run-to-run spread on 200 poses is about 1), so 10 runs give a
    standard error of about 0.3 and +- 1 is about 3 standard errors.
    """
    caplog.set_level(logging.ERROR)
    cfg = load_graph_config("default", ["record_covariance=true", "visual.kernel=none"])
    sub = gt.select(slice(0, 200))
    means = []
    for r in range(10):
        edges, _ = simulate_visual_edges(sub.poses, VisualSimConfig(K=3), np.random.default_rng(100 + r))
        s = _run(cfg, sub, edges)
        sm, window = s.smoothed(), set(s.window_ids())
        nees = []
        for k in range(1, len(sub)):
            if k in window:
                continue
            e = se2_log(se2_inverse(sm.poses[k]) @ sub.poses[k])
            nees.append(e @ np.linalg.solve(s.marginal_covariance(k), e))
        means.append(np.mean(nees))
    assert 2.0 <= np.mean(means) <= 4.0, means


def test_kernel_choice_is_what_the_config_says():
    # Guards the study's "kernel off" rows: the no_kernel config really has no kernel.
    assert load_graph_config("no_kernel").visual.kernel is RobustKernel.NONE
    assert dataclasses.replace(load_graph_config("default").visual, kernel=RobustKernel.CAUCHY).kernel_param > 0

"""SlidingWindowSmoother: GTSAM-example-style known answers, noise, robustness, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bevfg.errors import BevfgError
from bevfg.geometry import se2, se2_inverse, se2_log, se2_relative
from bevfg.types import RelativePose, WheelLog
from graph.config import (
    BiasModel,
    GraphConfig,
    OutputModel,
    RobustKernel,
    SensorsConfig,
    SmootherKind,
    load_graph_config,
)
from graph.errors import GraphInputError
from graph.measurements import integrate_gyro, integrate_wheel
from graph.simulate import VisualSimConfig, simulate_imu_log, simulate_visual_edges, simulate_wheel_log
from graph.smoother import SlidingWindowSmoother

OUTPUTS = ("raw_chain", "online", "smoothed", "batch")
KINDS = [SmootherKind.INCREMENTAL, SmootherKind.BATCH]


def straight_line(n: int = 60, step: float = 1.0) -> np.ndarray:
    return se2(np.arange(n) * step, np.zeros(n), np.zeros(n))


def loop(n: int = 80, radius: float = 10.0, turns: float = 1.5) -> np.ndarray:
    """Counter-clockwise circle starting at the identity, driven ``turns`` times."""
    a = np.linspace(0.0, 2 * np.pi * turns, n)
    return se2(radius * np.sin(a), radius * (1 - np.cos(a)), a)


def exact_edges(gt: np.ndarray, K: int = 3) -> list[list[RelativePose]]:
    cov = np.diag([0.05, 0.05, 0.01]) ** 2
    return [[RelativePose(k - d, k, se2_relative(gt[k - d], gt[k]), cov) for d in range(1, min(K, k) + 1)]
            for k in range(len(gt))]  # fmt: skip


def run(cfg: GraphConfig, gt: np.ndarray, edges, stamps=None, wheel=None, gyro=None) -> SlidingWindowSmoother:
    stamps = np.arange(len(gt)) * 0.1 if stamps is None else stamps
    s = SlidingWindowSmoother(cfg, T_w0=gt[0])
    for k in range(len(gt)):
        s.add_frame(k, stamps[k], edges[k], None if wheel is None else wheel[k], None if gyro is None else gyro[k])
    return s


def ate(est: np.ndarray, gt: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((est[:, :2, 2] - gt[:, :2, 2]) ** 2, axis=1))))


def pose_err(est: np.ndarray, gt: np.ndarray) -> float:
    return float(np.abs(se2_log(se2_inverse(est) @ gt)).max())


# ------------------------------------------------------------------ known answers


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("path", ["straight", "loop"])
def test_exact_measurements_rebuild_the_truth(kind, path):
    gt = straight_line() if path == "straight" else loop()
    cfg = GraphConfig(window=10, smoother=kind)
    s = run(cfg, gt, exact_edges(gt))
    for name in OUTPUTS:
        traj = getattr(s, name)()
        assert len(traj) == len(gt)
        np.testing.assert_array_equal(traj.frame_ids, np.arange(len(gt)))
        assert pose_err(traj.poses, gt) < 1e-6, f"{path}/{kind.value}: {name} differs from the truth"
    assert len(s.window_ids()) == cfg.window
    assert s.stats.visual_edges == 3 * len(gt) - 6 and s.stats.rejected == 0


def test_noisy_batch_and_fixed_lag_beat_the_raw_chain():
    gt = loop(200, radius=15.0, turns=1.0)
    scores = {n: [] for n in OUTPUTS}
    for seed in range(4):
        edges, _ = simulate_visual_edges(gt, VisualSimConfig(), np.random.default_rng(seed))
        s = run(GraphConfig(), gt, edges)
        for n in OUTPUTS:
            scores[n].append(ate(getattr(s, n)().poses, gt))
    mean = {n: float(np.mean(v)) for n, v in scores.items()}
    assert mean["batch"] < 0.75 * mean["raw_chain"], mean
    assert mean["smoothed"] < 0.75 * mean["raw_chain"], mean
    # The offline batch uses every factor: never worse than the causal estimate.
    assert mean["batch"] <= mean["online"] * 1.02, mean


def test_incremental_and_batch_window_agree():
    gt = loop(60)
    edges, _ = simulate_visual_edges(gt, VisualSimConfig(), np.random.default_rng(1))
    a = run(GraphConfig(smoother=SmootherKind.INCREMENTAL), gt, edges)
    b = run(GraphConfig(smoother=SmootherKind.BATCH), gt, edges)
    # iSAM2 relinearises lazily (threshold 0.01): centimetre-level agreement with LM.
    np.testing.assert_allclose(a.smoothed().poses, b.smoothed().poses, atol=2e-2)
    np.testing.assert_allclose(a.batch().poses, b.batch().poses, atol=1e-4)  # LM tolerance
    np.testing.assert_allclose(a.marginal_covariance(59), b.marginal_covariance(59), rtol=0.02, atol=1e-9)


def test_smoothed_is_the_estimate_when_leaving_the_window():
    gt = loop(50)
    edges, _ = simulate_visual_edges(gt, VisualSimConfig(), np.random.default_rng(2))
    cfg = GraphConfig(window=5)
    assert cfg.outputs is OutputModel.ESTIMATE
    s = SlidingWindowSmoother(cfg, T_w0=gt[0])
    leaving = {}
    for k in range(len(gt)):
        if k >= cfg.window:  # frame k - window is in the window for the last time before this update
            leaving[k - cfg.window] = s.smoothed().poses[k - cfg.window]
        s.add_frame(k, 0.1 * k, edges[k])
    sm, on = s.smoothed().poses, s.online().poses
    for f, T in leaving.items():
        np.testing.assert_allclose(sm[f], T, atol=1e-12)
    assert not np.allclose(sm[: -cfg.window], on[: -cfg.window], atol=1e-4), "smoothing changed nothing"


def test_chained_outputs_take_each_step_and_heading_from_the_solve_that_outputs_it():
    """Cross-check against the estimates of a second smoother over the same factors (``outputs: estimate``)."""
    gt = loop(40)
    edges, _ = simulate_visual_edges(gt, VisualSimConfig(), np.random.default_rng(3))
    cfg = GraphConfig(window=5, outputs=OutputModel.CHAINED)
    chained = SlidingWindowSmoother(cfg)
    est = SlidingWindowSmoother(dataclasses.replace(cfg, outputs=OutputModel.ESTIMATE))
    online_moves, leaving_steps = {}, {}
    for k in range(len(gt)):
        before = est.smoothed().poses if k else None  # the window's estimates before frame k
        if k >= cfg.window:  # frame k - window leaves with this update: the step to its successor is this solve's
            f = k - cfg.window
            leaving_steps[f + 1] = se2_relative(before[f], before[f + 1])[:2, 2]
        for s in (chained, est):
            s.add_frame(k, 0.1 * k, edges[k])
        if k:
            now, o = est.smoothed().poses, est.window_ids()[0]
            # This solve's step into k, plus its move of frame k - 1 seen from the window's oldest frame o.
            step = se2_relative(now[k - 1], now[k])[:2, 2]
            within = se2_relative(now[o], now[k - 1])[:2, 2] - se2_relative(before[o], before[k - 1])[:2, 2]
            online_moves[k] = (step, now[o][:2, :2] @ within)
    P, E = chained.online().poses, est.online().poses
    for k, (step, shift) in online_moves.items():
        np.testing.assert_allclose(P[k][:2, 2], P[k - 1][:2, 2] + P[k - 1][:2, :2] @ step + shift, atol=1e-9)
    S = chained.smoothed().poses
    for k, step in leaving_steps.items():
        np.testing.assert_allclose(se2_relative(S[k - 1], S[k])[:2, 2], step, atol=1e-9)
    for name, C in (("online", P), ("smoothed", S)):
        E = getattr(est, name)().poses
        np.testing.assert_allclose(se2_log(se2_inverse(C) @ E)[:, 2], 0.0, atol=1e-12)  # the same headings
        assert not np.allclose(C[:, :2, 2], E[:, :2, 2], atol=1e-6), f"{name}: chaining changed nothing"
    np.testing.assert_allclose(P[0], est.online().poses[0])


def test_k_caps_the_visual_edges_per_frame():
    gt = straight_line(30)
    s = run(GraphConfig(max_visual_edges=2), gt, exact_edges(gt, K=5))
    assert s.stats.visual_edges == 2 * 29 - 1
    assert s.stats.dropped_over_k == sum(max(min(5, k) - 2, 0) for k in range(30))
    assert pose_err(s.batch().poses, gt) < 1e-6


def test_marginal_covariances_are_recorded_and_grow_along_the_chain():
    gt = straight_line(40)
    s = run(GraphConfig(window=8, record_covariance=True), gt, exact_edges(gt))
    var = [np.trace(s.marginal_covariance(k)) for k in (5, 20, 39)]
    assert var[0] < var[1] < var[2]
    for k in (3, 39):
        c = s.marginal_covariance(k, "online")
        np.testing.assert_allclose(c, c.T)
        assert np.all(np.linalg.eigvalsh(c) > 0)
        # Smoothing only adds information: smoothed (and batch) covariance <= online.
        assert np.trace(s.marginal_covariance(k, "batch")) <= np.trace(c) * (1 + 1e-6)
    no_rec = run(GraphConfig(window=8), gt, exact_edges(gt))
    with pytest.raises(GraphInputError, match="record_covariance"):
        no_rec.marginal_covariance(5)
    assert no_rec.marginal_covariance(39).shape == (3, 3)  # still in the window


# ------------------------------------------------------------------ robust kernel


def test_robust_kernel_keeps_a_gross_outlier_from_ruining_the_estimate():
    gt = straight_line(40)
    edges = exact_edges(gt)
    bad = edges[20][0]
    edges[20][0] = dataclasses.replace(bad, T_ij=bad.T_ij @ se2(3.0, -2.0, 0.4))
    errs = {}
    for kernel in RobustKernel:
        cfg = GraphConfig(visual=dataclasses.replace(GraphConfig().visual, kernel=kernel))
        errs[kernel] = pose_err(run(cfg, gt, edges).batch().poses, gt)
    assert errs[RobustKernel.NONE] > 0.05, errs
    assert errs[RobustKernel.CAUCHY] < 0.01, errs
    assert errs[RobustKernel.HUBER] < 0.3 * errs[RobustKernel.NONE], errs


# ------------------------------------------------------------------ wheel and gyro


def _wheel_gyro_sim(gt, stamps, seed, scale=0.0, bias=0.0):
    rng = np.random.default_rng(seed)
    wlog = simulate_wheel_log(stamps, gt, rng, 100.0, scale, 0.02, 0.002, 0.05)
    ilog = simulate_imu_log(stamps, gt, rng, 100.0, 0.001, bias)
    return wlog, ilog


def test_wheel_only_is_the_wheel_chain_and_fusion_cuts_the_error():
    gt = loop(120, radius=12.0, turns=1.0)
    stamps = np.arange(len(gt)) * 0.1
    wlog, _ = _wheel_gyro_sim(gt, stamps, 7)
    cfg = load_graph_config("wheel")
    wheel = [None] + [integrate_wheel(wlog, stamps[k - 1], stamps[k], cfg) for k in range(1, len(gt))]
    only = dataclasses.replace(cfg, sensors=SensorsConfig(visual=False, wheel=True))
    s = run(only, gt, [[] for _ in gt], stamps, wheel)
    assert s.stats.wheel_factors == len(gt) - 1 and s.stats.bridged == 0
    chain = [gt[0]]
    for w in wheel[1:]:
        chain.append(chain[-1] @ w.T_ij)
    for name in ("online", "smoothed", "batch"):  # one factor per pair: the solution is the chain
        assert pose_err(getattr(s, name)().poses, np.array(chain)) < 1e-6, name
    sim = VisualSimConfig(base=(0.15, 0.05, 0.003))  # visual weak in translation, good in yaw
    vis, fused = [], []
    for seed in range(3):
        edges, _ = simulate_visual_edges(gt, sim, np.random.default_rng(seed))
        vis.append(ate(run(load_graph_config("default"), gt, edges, stamps).batch().poses, gt))
        fused.append(ate(run(cfg, gt, edges, stamps, wheel).batch().poses, gt))
    assert np.mean(fused) < 0.8 * np.mean(vis), (fused, vis)


def _yaw_err(s: SlidingWindowSmoother, gt: np.ndarray, name: str = "batch") -> float:
    return float(np.abs(se2_log(se2_inverse(getattr(s, name)().poses) @ gt)[:, 2]).mean())


def _gyro_cfg(bias_model: BiasModel) -> GraphConfig:
    base = load_graph_config("wheel_gyro")
    return dataclasses.replace(
        base, gyro=dataclasses.replace(base.gyro, bias_model=bias_model), sensors=SensorsConfig(visual=True, gyro=True)
    )


@pytest.mark.parametrize("bias_model", [BiasModel.NONE, BiasModel.ALLOWANCE])
def test_unbiased_gyro_cuts_the_yaw_error(bias_model):
    gt = loop(150, radius=10.0, turns=1.0)
    stamps = np.arange(len(gt)) * 0.1
    _, ilog = _wheel_gyro_sim(gt, stamps, 11, bias=0.0)
    cfg = _gyro_cfg(bias_model)
    gyro = [None] + [integrate_gyro(ilog, stamps[k - 1], stamps[k], cfg) for k in range(1, len(gt))]
    edges, _ = simulate_visual_edges(gt, VisualSimConfig(base=(0.02, 0.02, 0.01)), np.random.default_rng(4))
    without = run(load_graph_config("default"), gt, edges, stamps)
    with_gyro = run(cfg, gt, edges, stamps, gyro=gyro)
    assert with_gyro.stats.gyro_factors == len(gt) - 1
    for name in ("smoothed", "batch"):
        assert _yaw_err(with_gyro, gt, name) < 0.3 * _yaw_err(without, gt, name), name


def test_gyro_bias_state_is_estimated_and_beats_ignoring_the_bias():
    gt = loop(300, radius=20.0, turns=1.0)
    stamps = np.arange(len(gt)) * 0.1
    true_bias = 0.004  # rad/s: 0.12 rad of yaw drift over the 30 s if ignored
    _, ilog = _wheel_gyro_sim(gt, stamps, 11, bias=true_bias)
    edges, _ = simulate_visual_edges(gt, VisualSimConfig(base=(0.02, 0.02, 0.005)), np.random.default_rng(4))
    without = _yaw_err(run(load_graph_config("default"), gt, edges, stamps), gt)
    err = {}
    for bm in (BiasModel.NONE, BiasModel.STATE):
        cfg = _gyro_cfg(bm)
        gyro = [None] + [integrate_gyro(ilog, stamps[k - 1], stamps[k], cfg) for k in range(1, len(gt))]
        s = run(cfg, gt, edges, stamps, gyro=gyro)
        err[bm] = _yaw_err(s, gt)
    assert err[BiasModel.STATE] < 0.8 * without, (err, without)
    assert err[BiasModel.STATE] < 0.3 * err[BiasModel.NONE], err
    b = s.gyro_bias("batch")
    assert len(b) == len(gt) - 1
    assert np.mean(list(b.values())) == pytest.approx(true_bias, abs=0.001)
    assert np.mean(list(s.gyro_bias().values())[150:]) == pytest.approx(true_bias, abs=0.0015)


# ------------------------------------------------------------------ bad input


def test_missing_frame_is_bridged_by_wheel_or_constant_velocity(caplog):
    gt = straight_line(40)
    stamps = np.arange(40) * 0.1
    edges = exact_edges(gt)
    ids = [k for k in range(40) if k != 15]  # frame 15 never arrives ...
    edges[16] = [e for e in edges[16] if e.i != 15]
    edges[17] = [e for e in edges[17] if e.i != 15]
    edges[25] = []  # ... and frame 25 has no visual edge
    s = SlidingWindowSmoother(GraphConfig(), T_w0=gt[0])
    for k in ids:
        s.add_frame(k, stamps[k], edges[k])
    st = s.stats
    assert st.frame_gaps == 1 and st.velocity_bridged == 1 and st.wheel_bridged == 0
    assert any("frame 16: frame 15 is missing" in m for m in s.events)
    assert any("frame 25" in m and "constant-velocity" in m for m in s.events)
    assert "constant-velocity" in caplog.text
    for name in OUTPUTS:
        traj = getattr(s, name)()
        np.testing.assert_array_equal(traj.frame_ids, ids)
        assert pose_err(traj.poses, gt[ids]) < 1e-6, name  # constant velocity is exact on this line

    wlog = simulate_wheel_log(stamps, gt, np.random.default_rng(0))
    cfg = load_graph_config("default")
    s = SlidingWindowSmoother(cfg, T_w0=gt[0])
    for k in range(40):
        w = integrate_wheel(wlog, stamps[k - 1], stamps[k], cfg) if k else None
        s.add_frame(k, stamps[k], edges[k] if k != 16 else [], wheel=w)
    assert s.stats.wheel_bridged == 2 and s.stats.velocity_bridged == 0  # frames 16 and 25
    assert s.stats.wheel_factors == 2  # wheel off in "default": used for the gaps only
    assert pose_err(s.batch().poses, gt) < 1e-3


@pytest.mark.parametrize("field", ["T_ij", "cov"])
def test_nan_measurement_is_rejected_and_counted(field):
    gt = loop(40)
    edges = exact_edges(gt)
    e = edges[10][0]
    bad = e.T_ij.copy() if field == "T_ij" else e.cov.copy()
    bad[0, 0] = np.nan
    edges[10][0] = dataclasses.replace(e, **{field: bad})
    s = run(GraphConfig(), gt, edges)
    assert s.stats.rejected_nonfinite == 1 and s.stats.rejected == 1
    assert any("frame 10: rejected visual edge (9, 10)" in m for m in s.events)
    assert next(r for r in s.edges if r.status == "rejected").reason.startswith("edge (9, 10)")
    for name in OUTPUTS:
        assert np.all(np.isfinite(getattr(s, name)().poses))
        if name != "raw_chain":
            assert pose_err(getattr(s, name)().poses, gt) < 1e-6, name
    assert s.stats.raw_fallbacks == 1  # the raw chain used the skip edge (8, 10)


def test_other_bad_edges_are_rejected_with_their_reason():
    gt = straight_line(30)
    edges = exact_edges(gt)
    e = edges[10][0]
    edges[10] = [
        dataclasses.replace(e, ok=False),
        dataclasses.replace(edges[10][1], T_ij=np.diag([2.0, 1.0, 1.0])),  # not rigid
        dataclasses.replace(edges[10][2], cov=-np.eye(3)),
        RelativePose(11, 10, e.T_ij),  # wrong direction
        RelativePose(9, 12, e.T_ij),  # does not end at the new frame
    ]
    edges[20] = [RelativePose(0, 20, se2_relative(gt[0], gt[20]))] + edges[20]
    s = run(GraphConfig(window=10), gt, edges)
    st = s.stats
    assert (st.rejected_not_ok, st.rejected_bad_pose, st.rejected_bad_cov) == (1, 1, 1)
    assert st.rejected_index == 2 and st.rejected_outside_window == 1 and st.velocity_bridged == 1
    assert pose_err(s.batch().poses, gt) < 1e-6


def test_duplicated_timestamp_is_flagged_and_its_increments_ignored():
    gt = straight_line(30)
    stamps = np.arange(30) * 0.1
    stamps[12] = stamps[11]
    wlog = simulate_wheel_log(np.arange(30) * 0.1, gt, np.random.default_rng(0))
    cfg = load_graph_config("wheel")
    s = SlidingWindowSmoother(cfg, T_w0=gt[0])
    for k in range(30):
        w = integrate_wheel(wlog, stamps[k - 1], stamps[k], cfg) if k else None
        s.add_frame(k, stamps[k], exact_edges(gt)[k], wheel=w)
    assert s.stats.bad_stamps == 1 and s.stats.wheel_factors == 27  # intervals 11-12 and 12-13 ignored
    assert any("frame 12: timestamp" in m for m in s.events)
    assert pose_err(s.batch().poses, gt) < 1e-3
    np.testing.assert_array_equal(s.smoothed().stamps, stamps)


def test_calls_that_cannot_be_honoured_raise_clear_errors():
    s = SlidingWindowSmoother(GraphConfig())
    s.add_frame(3, 0.0)
    with pytest.raises(GraphInputError, match="frame ids must increase: got 3 after 3"):
        s.add_frame(3, 0.1)
    with pytest.raises(GraphInputError, match="not finite"):
        s.add_frame(4, float("nan"))
    with pytest.raises(GraphInputError, match="never added"):
        s.marginal_covariance(7)
    with pytest.raises(GraphInputError, match="SE\\(2\\)"):
        SlidingWindowSmoother(GraphConfig(), T_w0=np.eye(4))
    assert issubclass(GraphInputError, BevfgError)


def test_speed_only_wheel_bridging_a_visual_gap_keeps_the_yaw_determined():
    gt = straight_line(20)
    stamps = np.arange(len(gt)) * 0.1
    t = np.arange(0.0, stamps[-1] + 1e-9, 0.01)
    speed_only = WheelLog(t, np.full_like(t, 10.0), None)  # 1 m per frame, no yaw rate
    cfg = load_graph_config("default")
    wheel = [None] + [integrate_wheel(speed_only, stamps[k - 1], stamps[k], cfg) for k in range(1, len(gt))]
    edges = exact_edges(gt)
    edges[10] = []  # frame 10 has no visual edge: the speed-only increment alone would leave its yaw free
    s = run(cfg, gt, edges, stamps, wheel)
    assert s.stats.wheel_bridged == 1 and s.stats.velocity_bridged == 1
    assert pose_err(s.batch().poses, gt) < 1e-3


def test_switched_off_wheel_is_neither_screened_nor_a_first_guess():
    # sensors.wheel false and no gap bridging: a (badly scaled) wheel log changes nothing, not even
    # the first guesses of the solve, and each increment is counted as ignored by the config.
    gt = loop(40, radius=10.0, turns=0.3)
    stamps = np.arange(len(gt)) * 0.1
    edges = exact_edges(gt)
    wlog = simulate_wheel_log(stamps, gt, np.random.default_rng(0), 100.0, 0.3)  # 30 % scale error
    cfg = GraphConfig(sensors=SensorsConfig(visual=True, wheel=False, wheel_bridges_gaps=False))
    wheel = [None] + [integrate_wheel(wlog, stamps[k - 1], stamps[k], cfg) for k in range(1, len(gt))]
    with_log, without = run(cfg, gt, edges, stamps, wheel), run(cfg, gt, edges, stamps)
    assert with_log.stats.ignored_by_config == len(gt) - 1 and with_log.stats.wheel_factors == 0
    assert not any("wheel" in m for m in with_log.events)
    for name in OUTPUTS:
        np.testing.assert_array_equal(getattr(with_log, name)().poses, getattr(without, name)().poses)

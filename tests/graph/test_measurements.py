"""Wheel and gyro integration: exact arcs, covariance growth and calibration, coverage errors."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest

from bevfg.errors import BevfgError
from bevfg.geometry import se2, se2_adjoint, se2_exp, se2_inverse, se2_log
from bevfg.types import ImuLog, WheelLog
from graph.config import BiasModel, GraphConfig, GyroNoiseConfig, ScaleModel, WheelNoiseConfig
from graph.errors import SensorCoverageError
from graph.measurements import integrate_gyro, integrate_wheel
from graph.simulate import simulate_imu_log, simulate_wheel_log


def _const_log(v: float, w: float, rate: float, T: float = 2.0) -> WheelLog:
    t = np.arange(0.0, T + 1e-12, 1.0 / rate)
    return WheelLog(t, np.full_like(t, v), np.full_like(t, w))


@pytest.mark.parametrize("v, w", [(5.0, 0.0), (3.0, 0.4), (2.0, -1.2), (0.0, 0.5)])
@pytest.mark.parametrize("rate", [10.0, 100.0, 333.0])
def test_constant_twist_gives_the_exact_arc(v, w, rate):
    log = _const_log(v, w, rate)
    inc = integrate_wheel(log, 0.25, 1.05, GraphConfig())
    expected = se2_exp(np.array([v * 0.8, 0.0, w * 0.8]))
    np.testing.assert_allclose(inc.T_ij, expected, atol=1e-12, err_msg=f"v={v} w={w} rate={rate}")
    assert inc.distance == pytest.approx(abs(v) * 0.8)


def test_covariance_does_not_depend_on_the_sample_rate():
    cfg = dataclasses.replace(GraphConfig().wheel, sigma_floor=(0.0, 0.0, 0.0))
    covs = [integrate_wheel(_const_log(4.0, 0.3, r), 0.1, 1.1, cfg).cov for r in (50.0, 200.0, 1000.0)]
    for c in covs[1:]:
        np.testing.assert_allclose(c, covs[0], rtol=0.03, atol=1e-9)


def test_covariance_grows_with_distance_and_turn():
    cfg = GraphConfig()
    straight = [np.trace(integrate_wheel(_const_log(v, 0.0, 100.0), 0.0, 1.0, cfg).cov) for v in (1.0, 2.0, 4.0)]
    assert straight[0] < straight[1] < straight[2]
    yaw = [integrate_wheel(_const_log(0.0, w, 100.0), 0.0, 1.0, cfg).cov[2, 2] for w in (0.1, 0.5, 1.0)]
    assert yaw[0] < yaw[1] < yaw[2]


def test_scale_allowance_lies_along_the_translation():
    base = dataclasses.replace(GraphConfig().wheel, scale_model=ScaleModel.ALLOWANCE, scale_error=0.0)
    scaled = dataclasses.replace(base, scale_error=0.05)
    state = dataclasses.replace(base, scale_model=ScaleModel.STATE, scale_error=0.05)
    log = _const_log(5.0, 0.0, 100.0)
    d = integrate_wheel(log, 0.0, 1.0, scaled).cov - integrate_wheel(log, 0.0, 1.0, base).cov
    np.testing.assert_allclose(d, np.diag([(0.05 * 5.0) ** 2, 0.0, 0.0]), atol=1e-12)
    # With a scale state the smoother estimates the scale: no allowance in the increment.
    np.testing.assert_allclose(integrate_wheel(log, 0.0, 1.0, state).cov, integrate_wheel(log, 0.0, 1.0, base).cov)


def test_adjoint_matches_gtsam():
    for x, y, th in [(1.0, 2.0, 0.3), (-3.0, 0.5, -2.0), (0.0, 0.0, 1.0)]:
        np.testing.assert_allclose(se2_adjoint(se2(x, y, th)), gtsam.Pose2(x, y, th).AdjointMap(), atol=1e-12)


def test_wheel_covariance_is_calibrated_by_monte_carlo():
    """Empirical covariance of simulated noisy odometry matches the propagated one."""
    cfg = WheelNoiseConfig(
        sigma_along=0.05, sigma_lateral=0.0, sigma_yaw_per_m=0.01, sigma_yaw_per_rad=0.05, scale_error=0.0,
        scale_model=ScaleModel.ALLOWANCE,
        sigma_floor=(0.0, 1e-4, 0.0),
    )  # fmt: skip
    stamps = np.array([0.0, 2.0])
    gt = se2(np.array([0.0, 7.0]), np.array([0.0, 3.0]), np.array([0.0, 0.8]))
    rng = np.random.default_rng(3)
    errs, cov = [], None
    for _ in range(400):
        log = simulate_wheel_log(stamps, gt, rng, rate=50.0, sigma_along=0.05, sigma_yaw_per_m=0.01,
                                 sigma_yaw_per_rad=0.05)  # fmt: skip
        inc = integrate_wheel(log, 0.0, 2.0, cfg)
        T_true = se2_exp(se2_log(se2_inverse(gt[0]) @ gt[1]) * np.array([1.0, 0.0, 1.0]))  # lateral part dropped
        errs.append(se2_log(se2_inverse(inc.T_ij) @ T_true))
        cov = inc.cov
    emp = np.cov(np.array(errs).T)
    for d in (0, 2):
        assert emp[d, d] == pytest.approx(cov[d, d], rel=0.25), f"component {d}: {emp[d, d]} vs {cov[d, d]}"
    assert emp[1, 1] == pytest.approx(cov[1, 1], rel=0.35)


@pytest.mark.parametrize(
    "t0, t1, needle",
    [(-0.5, 1.0, "starts 0.500 s late"), (1.0, 2.5, "ends 0.500 s early"), (1.0, 0.5, "ends before"),
     (float("nan"), 1.0, "not finite")],
)  # fmt: skip
def test_wheel_log_not_covering_the_interval_is_a_clear_error(t0, t1, needle):
    log = _const_log(1.0, 0.0, 10.0)
    with pytest.raises(SensorCoverageError, match=needle) as e:
        integrate_wheel(log, t0, t1, GraphConfig())
    assert isinstance(e.value, BevfgError) and "wheel log" in str(e.value)


def test_gap_inside_the_log_is_a_clear_error():
    log = _const_log(1.0, 0.0, 10.0, T=3.0)
    keep = (log.t < 1.0) | (log.t > 1.9)
    gappy = WheelLog(log.t[keep], log.v[keep], log.omega[keep])
    with pytest.raises(SensorCoverageError, match=r"gap of 1\.000 s"):
        integrate_wheel(gappy, 0.5, 2.5, GraphConfig())
    integrate_wheel(gappy, 2.0, 2.5, GraphConfig())  # an interval after the gap is fine


def test_empty_interval_is_the_identity():
    inc = integrate_wheel(_const_log(3.0, 0.2, 100.0), 0.5, 0.5, GraphConfig())
    np.testing.assert_allclose(inc.T_ij, np.eye(3))
    assert inc.distance == 0.0


def test_gyro_integrates_a_constant_rate_and_adds_the_bias_allowance():
    t = np.arange(0.0, 3.0, 0.01)
    log = ImuLog(t, np.full_like(t, 0.3))
    none = GyroNoiseConfig(bias_model=BiasModel.NONE, noise_density=0.002, sigma_floor=0.0)
    inc = integrate_gyro(log, 0.5, 2.5, none)
    assert inc.dtheta == pytest.approx(0.6, abs=1e-12)
    assert inc.var == pytest.approx(0.002**2 * 2.0)
    allow = dataclasses.replace(none, bias_model=BiasModel.ALLOWANCE, bias_sigma=0.01)
    assert integrate_gyro(log, 0.5, 2.5, allow).var == pytest.approx(0.002**2 * 2.0 + (0.01 * 2.0) ** 2)
    with pytest.raises(SensorCoverageError, match="gyro log"):
        integrate_gyro(log, 2.0, 3.5, none)


def test_gyro_noise_is_calibrated_by_monte_carlo():
    stamps = np.array([0.0, 1.0])
    gt = se2(np.zeros(2), np.zeros(2), np.array([0.0, 0.5]))
    cfg = GyroNoiseConfig(bias_model=BiasModel.NONE, noise_density=0.01, sigma_floor=0.0)
    rng = np.random.default_rng(5)
    incs = [integrate_gyro(simulate_imu_log(stamps, gt, rng, 200.0, 0.01), 0.0, 1.0, cfg) for _ in range(400)]
    err = np.array([i.dtheta - 0.5 for i in incs])
    assert abs(err.mean()) < 4 * 0.01 / np.sqrt(400)
    assert err.var() == pytest.approx(incs[0].var, rel=0.25)


def test_noise_floors_are_added_once():
    """A standing wheel's factor has exactly the configured floor; the gyro's sigma is sqrt(q dt + floor^2)."""
    from graph import noise

    cfg = GraphConfig()
    still = integrate_wheel(_const_log(0.0, 0.0, 100.0), 0.5, 0.6, cfg)
    np.testing.assert_allclose(still.cov, np.zeros((3, 3)), atol=1e-15)
    sigmas = np.sqrt(np.diag(noise.wheel_covariance(still, cfg.wheel)))
    np.testing.assert_allclose(sigmas, cfg.wheel.sigma_floor, rtol=1e-12)  # 2 mm, not 2.83 mm
    gc = dataclasses.replace(cfg.gyro, bias_model=BiasModel.NONE)
    t = np.arange(0.0, 2.0, 0.01)
    inc = integrate_gyro(ImuLog(t, np.zeros_like(t)), 0.5, 0.6, gc)
    expected = np.sqrt(gc.noise_density**2 * 0.1 + gc.sigma_floor**2)  # 1.87e-4 rad with the defaults
    assert noise.gyro_noise(inc, gc).sigmas()[0] == pytest.approx(expected, rel=1e-9)
    assert expected == pytest.approx(1.871e-4, rel=1e-3)  # sqrt(5e-4^2 0.1 + 1e-4^2)


def test_speed_only_log_takes_its_arcs_from_the_gyro():
    full = _const_log(4.0, 0.3, 100.0)
    speed_only = WheelLog(full.t, full.v, None)
    imu = ImuLog(full.t, np.full_like(full.t, 0.3))
    cfg = GraphConfig().wheel
    ref = integrate_wheel(full, 0.2, 1.2, cfg)
    inc = integrate_wheel(speed_only, 0.2, 1.2, cfg, imu)
    np.testing.assert_allclose(inc.T_ij, ref.T_ij, atol=1e-12)
    np.testing.assert_allclose(inc.cov[:2, :2], ref.cov[:2, :2], atol=1e-15)
    from graph.measurements import SPEED_ONLY_YAW_SIGMA

    np.testing.assert_allclose(inc.cov[2], [0.0, 0.0, SPEED_ONLY_YAW_SIGMA**2])
    straight = integrate_wheel(speed_only, 0.2, 1.2, cfg)  # no gyro: a straight 4 m
    np.testing.assert_allclose(straight.T_ij, se2(4.0, 0.0, 0.0), atol=1e-12)
    with pytest.raises(SensorCoverageError, match="speed-only"):
        integrate_wheel(speed_only, 0.2, 1.2, cfg, ImuLog(full.t[:50], imu.gyro_z[:50]))


def test_lateral_speed_enters_the_arc():
    t = np.arange(0.0, 2.0 + 1e-12, 0.01)
    log = WheelLog(t, np.full_like(t, 5.0), np.full_like(t, 0.2), v_lat=np.full_like(t, 0.3))
    inc = integrate_wheel(log, 0.0, 1.0, GraphConfig().wheel)
    np.testing.assert_allclose(inc.T_ij, se2_exp(np.array([5.0, 0.3, 0.2])), atol=1e-12)
    assert inc.distance == pytest.approx(np.hypot(5.0, 0.3))


def test_a_gap_in_the_log_is_refused_with_its_place():
    t = np.r_[np.arange(0.0, 1.0, 0.01), np.arange(3.0, 4.0, 0.01)]  # 2 s without samples
    log = WheelLog(t, np.ones_like(t), np.zeros_like(t))
    with pytest.raises(SensorCoverageError, match=r"gap of 2\.010 s in the log at 0\.990000 s"):
        integrate_wheel(log, 0.9, 3.1, GraphConfig())

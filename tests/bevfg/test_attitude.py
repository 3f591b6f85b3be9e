"""Gyro -> pitch and roll: body rates of known rotations, integration, the leak."""

from __future__ import annotations

import numpy as np
import pytest

from bevfg.attitude import body_rates, frame_attitude_from_imu, pitch_roll_from_gyro, remove_rate_bias
from bevfg.geometry import euler_zyx


def _motion(n: int = 2001, dt: float = 0.005):
    t = np.arange(n) * dt
    yaw = 0.4 * t + 0.3 * np.sin(0.7 * t)  # turning
    pitch = np.radians(0.8) * np.sin(2 * np.pi * 1.5 * t) + np.radians(0.3)
    roll = np.radians(0.5) * np.sin(2 * np.pi * 0.9 * t + 1.0)
    return t, yaw, pitch, roll


def test_a_constant_yaw_rate_is_a_body_z_rate():
    t = np.linspace(0, 2, 201)
    R = euler_zyx(np.zeros_like(t), np.zeros_like(t), 0.5 * t)
    np.testing.assert_allclose(body_rates(t, R), np.tile([0, 0, 0.5], (len(t), 1)), atol=1e-9)


def test_a_constant_body_rate_is_recovered_about_any_axis():
    # R(t) = R0 exp(t [w]x): build by rotating about the body axis w (Rodrigues), then differentiate
    w = np.array([0.05, -0.1, 0.3])
    t = np.linspace(0, 1, 101)
    a = np.linalg.norm(w)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / a
    R0 = euler_zyx(-0.2, 0.1, 0.3)
    R = np.stack([R0 @ (np.eye(3) + np.sin(a * s) * K + (1 - np.cos(a * s)) * K @ K) for s in t])
    np.testing.assert_allclose(body_rates(t, R), np.tile(w, (len(t), 1)), atol=1e-9)


def test_integrating_exact_body_rates_returns_the_pitch_and_roll():
    t, yaw, pitch, roll = _motion()
    w = body_rates(t, euler_zyx(roll, pitch, yaw))
    est = pitch_roll_from_gyro(t, w, initial=(pitch[0], roll[0]))
    np.testing.assert_allclose(est[:, 0], pitch, atol=2e-5)  # ~0.001 deg over 10 s
    np.testing.assert_allclose(est[:, 1], roll, atol=2e-5)


def test_the_leak_bounds_a_gyro_bias_at_bias_times_tau():
    t = np.arange(0, 60, 0.01)
    bias = np.array([0.0, 0.003, 0.0])  # pitch-rate bias, rad/s
    plain = pitch_roll_from_gyro(t, np.tile(bias, (len(t), 1)))
    leaky = pitch_roll_from_gyro(t, np.tile(bias, (len(t), 1)), tau_s=2.0)
    assert plain[-1, 0] == pytest.approx(0.003 * t[-1], rel=1e-6)  # drift grows
    assert leaky[-1, 0] == pytest.approx(0.003 * 2.0, rel=1e-3)  # settles at bias * tau
    step = leaky[-1, 0] - leaky[-31, 0]  # over a 0.3 s step: no change once settled
    assert abs(step) < 1e-6


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        pitch_roll_from_gyro(np.arange(3.0), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="tau_s"):
        pitch_roll_from_gyro(np.arange(3.0), np.zeros((3, 3)), tau_s=0.0)
    with pytest.raises(ValueError, match="N >= 2"):
        body_rates(np.zeros(1), np.eye(3)[None])


def test_frame_attitudes_from_a_three_axis_log():
    from bevfg.errors import BevfgError
    from bevfg.types import ImuLog

    t, yaw, pitch, roll = _motion()
    pitch, roll = pitch - pitch[0], roll - roll[0]  # the integration starts level
    w = body_rates(t, euler_zyx(roll, pitch, yaw))
    stamps = np.array([0.0, 1.234, 5.0, t[-1]])
    att = frame_attitude_from_imu(ImuLog(t, w[:, 2], w[:, 0], w[:, 1]), stamps, tau_s=np.inf, bias_window_s=None)
    want = np.c_[np.interp(stamps, t, pitch), np.interp(stamps, t, roll)]
    np.testing.assert_allclose(att, want, atol=2e-5)
    assert np.abs(want).max() > 0.01  # (the body does pitch and roll)
    with pytest.raises(BevfgError, match="z gyro only"):
        frame_attitude_from_imu(ImuLog(t, w[:, 2]), stamps, source="seq/imu.csv")
    with pytest.raises(BevfgError, match=r"seq/imu.csv: covers \[0.000, 10.000\] s.*1 frame"):
        frame_attitude_from_imu(ImuLog(t, w[:, 2], w[:, 0], w[:, 1]), [1.0, 10.5], source="seq/imu.csv")


def test_the_rate_bias_is_the_windowed_mean_and_a_biased_gyro_keeps_no_offset():
    from bevfg.types import ImuLog

    t, _, pitch, roll = _motion(n=8001)  # 40 s
    yaw = 0.3 * np.sin(0.7 * t)  # weaving, no sustained turn (which, pitched, has a mean x rate)
    pitch, roll = pitch - pitch[0], roll - roll[0]  # starting level, as the integration does
    w = body_rates(t, euler_zyx(roll, pitch, yaw))
    bias = np.array([0.004, -0.003, 0.002])
    clean = remove_rate_bias(t, w + bias, 20.0)
    np.testing.assert_array_equal(clean[:, 2], (w + bias)[:, 2])  # z (turning) untouched
    np.testing.assert_allclose(clean[:, :2], remove_rate_bias(t, w, 20.0)[:, :2], atol=1e-12)  # a constant bias goes
    mid = (t > 10) & (t < 30)  # a full window: the vibration's mean rate is ~0, the bias is gone
    assert np.abs(clean[mid, :2] - w[mid, :2]).max() < 2e-4
    biased = ImuLog(t, w[:, 2] + bias[2], w[:, 0] + bias[0], w[:, 1] + bias[1])
    true = np.c_[pitch, roll][mid]
    leak_only = frame_attitude_from_imu(biased, t[mid], tau_s=10.0, bias_window_s=None)
    cleaned = frame_attitude_from_imu(biased, t[mid], tau_s=10.0)
    assert np.abs(leak_only - true).mean() > np.radians(1.0)  # bias x tau: up to 0.04 rad
    err = cleaned - true
    assert np.abs(err - err.mean(0)).max() < np.radians(0.2)  # about the mean attitude (the leak's level)
    change = lambda a: a[60:] - a[:-60]  # noqa: E731  over 0.3 s, a step of the network
    assert np.abs(change(cleaned) - change(true)).max() < np.radians(0.05)  # (0.8 deg of vibration here)

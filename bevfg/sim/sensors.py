"""Wheel odometry and gyro logs from the true motion, with scale error, noise, slip and bias.

Wheel model (per sample k, left/right wheel speeds in m/s)::

    v_l = (v - omega * track / 2) * (1 + scale - asym / 2) + slip_l + n_l
    v_r = (v + omega * track / 2) * (1 + scale + asym / 2) + slip_r + n_r
    v = (v_l + v_r) / 2,   omega = (v_r - v_l) / track

with ``n ~ N(0, wheel_noise_mps^2)`` faded to 0 below 0.5 m/s (encoders read 0 at a
standstill) and slip episodes that make one wheel read ``slip_frac * |v|`` too fast.
Gyro: ``gyro_z = w_z + b(t) + n``, ``b(0) ~ N(0, gyro_bias_rps^2)``, ``b`` a random walk
with density ``gyro_bias_rw`` rad/s/sqrt(s), ``n ~ N(0, gyro_noise_rps^2)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.sim.config import SensorConfig
from bevfg.sim.noise import smoothstep
from bevfg.types import ImuLog, WheelLog


@dataclass(frozen=True)
class SensorDraw:
    """The per-sequence random sensor errors (recorded in meta.yaml)."""

    wheel_scale: float  # common scale error (fraction)
    wheel_asym: float  # right minus left scale error (fraction)
    gyro_bias0: float  # initial gyro bias, rad/s
    slips: list[tuple[float, float, int, float]]  # (start s, duration s, wheel 0=left/1=right, fraction)

    def to_dict(self) -> dict:
        return {
            "wheel_scale": self.wheel_scale,
            "wheel_asym": self.wheel_asym,
            "gyro_bias0": self.gyro_bias0,
            "slips": [list(s) for s in self.slips],
        }


def simulate_gyro(t: np.ndarray, w_true: np.ndarray, cfg: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    """A 3-axis gyro (N, 3), rad/s, from the true body rates (N, 3) at times t (N,).

    The gyro model of :func:`simulate_sensors` (initial bias, bias random walk, white noise),
    drawn independently per axis. The simulator's ``imu.csv`` takes its x and y axes from this
    (:func:`bevfg.sim.sequence.gyro_xy`; the z axis comes from :func:`simulate_sensors`).
    """
    w_true = np.asarray(w_true, dtype=np.float64)
    n = len(t)
    dt = np.diff(np.asarray(t, dtype=np.float64), prepend=t[0])[:, None]
    bias = rng.normal(0.0, cfg.gyro_bias_rps, 3) + np.cumsum(
        rng.normal(0.0, 1.0, (n, 3)) * cfg.gyro_bias_rw * np.sqrt(dt), 0
    )
    return w_true + bias + rng.normal(0.0, cfg.gyro_noise_rps, (n, 3))


def simulate_sensors(
    t: np.ndarray, v: np.ndarray, omega: np.ndarray, gyro_true: np.ndarray, cfg: SensorConfig, track: float, rng
) -> tuple[WheelLog, ImuLog, SensorDraw]:
    """Wheel and gyro logs at the sample times t (N,) from the true v, omega and body z-rate (N,)."""
    n = len(t)
    dt = float(t[1] - t[0]) if n > 1 else 1.0 / cfg.rate_hz
    scale = float(rng.uniform(*cfg.wheel_scale_error))
    asym = float(rng.normal(0.0, cfg.wheel_scale_asym))
    bias0 = float(rng.normal(0.0, cfg.gyro_bias_rps))
    vl = (v - omega * track / 2) * (1 + scale - asym / 2)
    vr = (v + omega * track / 2) * (1 + scale + asym / 2)
    slips = []
    if cfg.slip and n > 1:
        duration = t[-1] - t[0]
        k = rng.poisson(cfg.slip_rate_hz * duration)
        for _ in range(k):
            slips.append(
                (
                    float(rng.uniform(t[0], t[-1])),
                    float(rng.uniform(*cfg.slip_s)),
                    int(rng.integers(2)),
                    float(rng.uniform(*cfg.slip_frac)),
                )
            )
        slips.sort()
        for t0, dur, wheel, frac in slips:
            env = np.clip(np.minimum(t - t0, t0 + dur - t) / 0.15, 0.0, 1.0)
            extra = env * frac * np.abs(v)
            if wheel == 0:
                vl = vl + extra
            else:
                vr = vr + extra
    moving = smoothstep(0.0, 0.5, np.abs(v))
    vl = vl + rng.normal(0.0, cfg.wheel_noise_mps, n) * moving
    vr = vr + rng.normal(0.0, cfg.wheel_noise_mps, n) * moving
    wheel = WheelLog(t.copy(), (vl + vr) / 2, (vr - vl) / track, vl, vr)
    bias = bias0 + np.concatenate([[0.0], np.cumsum(rng.normal(0.0, cfg.gyro_bias_rw * np.sqrt(dt), n - 1))])
    gyro = gyro_true + bias + rng.normal(0.0, cfg.gyro_noise_rps, n)
    return wheel, ImuLog(t.copy(), gyro), SensorDraw(scale, asym, bias0, slips)

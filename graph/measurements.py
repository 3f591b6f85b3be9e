"""Wheel and gyro increments between two frame timestamps (pure numpy functions).

Wheel odometry is integrated sample interval by sample interval with the midpoint value
of (v, v_lat, omega) held over each sub-interval and the exact constant-curvature arc
``se2_exp((v h, v_lat h, omega h))`` (no small-step approximation; ``v_lat`` is 0 unless the
log has it). A speed-only log takes omega from the gyro log, and its increment carries no
yaw information. Its covariance follows the
composition ``T <- T @ dT``: in GTSAM's local (right-perturbation) tangent,
``Sigma <- Ad(dT)^-1 Sigma Ad(dT)^-T + Q(dT)`` with a random-walk noise ``Q`` that grows with
the distance driven and the angle turned (variances per metre and per radian), and at
the end (``scale_model: allowance``) a systematic scale-error allowance along the
travelled translation; with ``scale_model: state`` the smoother estimates the scale.

Gyro yaw increments are the midpoint-rule integral of ``gyro_z``; the variance is the
angle random walk ``noise_density^2 * dt`` plus, for ``BiasModel.ALLOWANCE``, the
bounded-bias term ``(bias_sigma * dt)^2``.

The increments carry the sensor's own covariance only: the configured ``sigma_floor``
is added once, by the noise models of :mod:`graph.noise`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.geometry import se2_adjoint, se2_exp, se2_inverse
from bevfg.types import ImuLog, WheelLog
from graph.config import BiasModel, GraphConfig, GyroNoiseConfig, ScaleModel, WheelNoiseConfig
from graph.errors import SensorCoverageError

__all__ = ["SPEED_ONLY_YAW_SIGMA", "GyroIncrement", "WheelIncrement", "integrate_gyro", "integrate_wheel"]

# Tolerance (s) on the log's end points: timestamps written with float repr round-trip,
# this only absorbs arithmetic on them.
_EDGE_TOL = 1e-9


@dataclass(frozen=True)
class WheelIncrement:
    """Wheel odometry between two frames.

    Attributes:
        T_ij: (3, 3) SE(2) pose of the body at t1 seen from the body at t0.
        cov: (3, 3) covariance in the local tangent (x, y, theta) of ``T_ij`` (no floor:
            ``graph.noise.wheel_covariance`` adds ``sigma_floor``).
        t0, t1: the interval, s.
        distance: path length driven, m (>= 0).
        yaw_known: False for a speed-only increment (its yaw sigma is ``SPEED_ONLY_YAW_SIGMA``).
    """

    T_ij: np.ndarray
    cov: np.ndarray
    t0: float = 0.0
    t1: float = 0.0
    distance: float = 0.0
    yaw_known: bool = True


@dataclass(frozen=True)
class GyroIncrement:
    """Gyro yaw change between two frames.

    Attributes:
        dtheta: integrated yaw rate, rad (not wrapped: a full turn stays 2 pi).
        var: variance of ``dtheta``, rad^2 (bias allowance included where configured; no
            floor: ``graph.noise`` adds ``sigma_floor^2``).
        t0, t1: the interval, s.
    """

    dtheta: float
    var: float
    t0: float = 0.0
    t1: float = 0.0


def _sub_intervals(what: str, t: np.ndarray, t0: float, t1: float, max_gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Break [t0, t1] at the sample times inside it; check coverage. Returns (midpoints, widths)."""
    if not (np.isfinite(t0) and np.isfinite(t1)):
        raise SensorCoverageError(what, t0, t1, "interval end points are not finite")
    if t1 < t0:
        raise SensorCoverageError(what, t0, t1, "interval ends before it starts")
    if len(t) == 0:
        raise SensorCoverageError(what, t0, t1, "the log is empty")
    if t0 < t[0] - _EDGE_TOL or t1 > t[-1] + _EDGE_TOL:
        before = max(0.0, t[0] - t0)
        after = max(0.0, t1 - t[-1])
        raise SensorCoverageError(
            what,
            t0,
            t1,
            f"the log covers only [{t[0]:.6f}, {t[-1]:.6f}] s"
            + (f" (starts {before:.3f} s late)" if before > 0 else "")
            + (f" (ends {after:.3f} s early)" if after > 0 else ""),
        )
    inside = t[(t > t0) & (t < t1)]
    edges = np.concatenate([[t0], inside, [t1]])
    # The largest gap between samples that bracket the interval.
    lo = max(int(np.searchsorted(t, t0, side="right")) - 1, 0)
    hi = min(int(np.searchsorted(t, t1, side="left")), len(t) - 1)
    if hi > lo:
        gaps = np.diff(t[lo : hi + 1])
        if gaps.max() > max_gap:
            g = int(np.argmax(gaps))
            raise SensorCoverageError(
                what, t0, t1, f"gap of {gaps[g]:.3f} s in the log at {t[lo + g]:.6f} s (max_gap {max_gap} s)"
            )
    widths = np.diff(edges)
    keep = widths > 0
    return (edges[:-1] + widths / 2.0)[keep], widths[keep]


def _wheel_cfg(cfg: GraphConfig | WheelNoiseConfig) -> WheelNoiseConfig:
    return cfg.wheel if isinstance(cfg, GraphConfig) else cfg


def _gyro_cfg(cfg: GraphConfig | GyroNoiseConfig) -> GyroNoiseConfig:
    return cfg.gyro if isinstance(cfg, GraphConfig) else cfg


#: Sigma (rad) of the yaw of a speed-only wheel increment: the wheel says nothing about it.
SPEED_ONLY_YAW_SIGMA = 1e3


def _yaw_rate(log: WheelLog, imu: ImuLog | None, mid: np.ndarray, t0: float, t1: float, wc) -> np.ndarray:
    """(n,) yaw rate at ``mid``: the wheel's, else (speed only) the gyro's, else 0 (straight)."""
    if log.omega is not None:
        return np.interp(mid, np.asarray(log.t, dtype=np.float64), np.asarray(log.omega, dtype=np.float64))
    if imu is None:
        return np.zeros_like(mid)
    ti = np.asarray(imu.t, dtype=np.float64)
    _sub_intervals("gyro (the arcs of a speed-only wheel log)", ti, t0, t1, wc.max_gap)
    return np.interp(mid, ti, np.asarray(imu.gyro_z, dtype=np.float64))


def integrate_wheel(
    log: WheelLog, t0: float, t1: float, cfg: GraphConfig | WheelNoiseConfig, imu: ImuLog | None = None
) -> WheelIncrement:
    """Integrate wheel odometry (v[, v_lat], omega) over [t0, t1].

    Args:
        log: wheel samples (``t`` strictly increasing, s; ``v`` m/s; ``omega`` rad/s, or None
            for a speed-only log; ``v_lat`` m/s when given, else no lateral motion).
        t0, t1: frame timestamps, s, ``t0 <= t1``, inside the log.
        cfg: the graph config (its ``wheel`` section is used) or a WheelNoiseConfig.
        imu: gyro samples that shape the arcs of a speed-only log (without them, or with a
            yaw rate in the log, unused; a speed-only log without them is integrated straight).
    Returns:
        WheelIncrement with ``T_ij`` (3, 3) and ``cov`` (3, 3) in the local tangent of ``T_ij``.
        A speed-only increment's yaw is uncorrelated with sigma ``SPEED_ONLY_YAW_SIGMA``
        (the gyro factor, not the wheel, then carries the yaw).
    Raises:
        SensorCoverageError: the log (or, for a speed-only log, ``imu``) does not cover
            [t0, t1], has a gap longer than ``max_gap`` inside it, or [t0, t1] is not an interval.
    """
    wc = _wheel_cfg(cfg)
    t = np.asarray(log.t, dtype=np.float64)
    mid, h = _sub_intervals("wheel", t, float(t0), float(t1), wc.max_gap)
    v = np.interp(mid, t, np.asarray(log.v, dtype=np.float64))
    lat = np.zeros_like(v) if log.v_lat is None else np.interp(mid, t, np.asarray(log.v_lat, dtype=np.float64))
    w = _yaw_rate(log, imu, mid, float(t0), float(t1), wc)
    ds, dl, dth = v * h, lat * h, w * h
    steps = se2_exp(np.stack([ds, dl, dth], axis=-1))  # (n, 3, 3) exact arcs
    dist = np.hypot(ds, dl)
    # Random-walk noise of each step in its own local frame: variances per metre and per radian.
    q = np.stack(
        [
            wc.sigma_along**2 * dist,
            wc.sigma_lateral**2 * dist,
            wc.sigma_yaw_per_m**2 * dist + wc.sigma_yaw_per_rad**2 * np.abs(dth),
        ],
        axis=-1,
    )
    T = np.eye(3)
    cov = np.zeros((3, 3))
    for dT, qk in zip(steps, q, strict=True):
        A = se2_adjoint(se2_inverse(dT))
        cov = A @ cov @ A.T + np.diag(qk)
        T = T @ dT
    # Systematic scale error s: the translation t_ij becomes (1 + s) t_ij, i.e. a local
    # perturbation rho = R^T (s t_ij) of T_ij @ exp(rho). With a scale state the smoother
    # estimates s instead.
    if wc.scale_model is ScaleModel.ALLOWANCE:
        u = np.concatenate([T[:2, :2].T @ T[:2, 2], [0.0]])
        cov = cov + wc.scale_error**2 * np.outer(u, u)
    if log.omega is None:
        cov[2, :] = cov[:, 2] = 0.0
        cov[2, 2] = SPEED_ONLY_YAW_SIGMA**2
    cov = 0.5 * (cov + cov.T)
    return WheelIncrement(T, cov, float(t0), float(t1), float(dist.sum()), log.omega is not None)


def integrate_gyro(log: ImuLog, t0: float, t1: float, cfg: GraphConfig | GyroNoiseConfig) -> GyroIncrement:
    """Integrate the gyro yaw rate over [t0, t1].

    Args:
        log: gyro samples (``t`` s, ``gyro_z`` rad/s about body z, up).
        t0, t1: frame timestamps, s, ``t0 <= t1``, inside the log.
        cfg: the graph config (its ``gyro`` section is used) or a GyroNoiseConfig.
    Returns:
        GyroIncrement(dtheta rad, var rad^2). With ``bias_model: allowance`` the variance
        includes ``(bias_sigma * dt)^2``; with ``state`` the bias is estimated by the smoother.
    Raises:
        SensorCoverageError: as :func:`integrate_wheel`.
    """
    gc = _gyro_cfg(cfg)
    t = np.asarray(log.t, dtype=np.float64)
    mid, h = _sub_intervals("gyro", t, float(t0), float(t1), gc.max_gap)
    w = np.interp(mid, t, np.asarray(log.gyro_z, dtype=np.float64))
    dt = float(t1) - float(t0)
    var = gc.noise_density**2 * dt
    if gc.bias_model is BiasModel.ALLOWANCE:
        var += (gc.bias_sigma * dt) ** 2
    return GyroIncrement(float(np.sum(w * h)), float(var), float(t0), float(t1))

"""Measurements simulated from a ground-truth SE(2) trajectory, for graph tests and studies.

Noise models match those the graph assumes (so consistency can be checked):

- visual edges ``T_ij = T_ij_true @ exp(L z)``, ``z ~ N(0, I)``, ``L L^T = cov_ij`` (the
  stated covariance, GTSAM's local right perturbation), sigmas growing with the
  baseline; a fraction of gross outliers whose stated covariance stays the inlier one;
- wheel odometry (v, omega) sampled at ``rate`` Hz from the true motion between frames
  (its lateral part dropped: a non-holonomic model), scaled by ``1 + scale_error``, with
  random-walk noise per metre and per radian;
- a gyro with white rate noise and a constant bias.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevfg.geometry import se2_exp, se2_log, se2_relative
from bevfg.types import ImuLog, RelativePose, WheelLog

__all__ = [
    "VisualSimConfig",
    "simulate_imu_log",
    "simulate_visual_edges",
    "simulate_wheel_log",
    "visual_sigmas",
]


@dataclass(frozen=True)
class VisualSimConfig:
    """Visual edge noise: sigma = base + per_metre * |t_ij| + per_rad * |theta_ij| per component."""

    K: int = 3  # edges per new frame: (k-1, k), (k-2, k), ..., (k-K, k)
    base: tuple[float, float, float] = (0.02, 0.02, 0.002)  # m, m, rad
    per_metre: tuple[float, float, float] = (0.02, 0.01, 0.001)  # (m, m, rad) per metre of baseline
    per_rad: tuple[float, float, float] = (0.05, 0.05, 0.02)  # (m, m, rad) per radian turned
    outlier_rate: float = 0.0  # fraction of edges replaced by gross outliers
    outlier_translation: tuple[float, float] = (1.0, 5.0)  # m, range of the outlier's extra translation
    outlier_rotation: tuple[float, float] = (0.1, 0.5)  # rad, range of the outlier's extra rotation


def visual_sigmas(T_ij: np.ndarray, cfg: VisualSimConfig) -> np.ndarray:
    """(3,) stated sigmas (m, m, rad) of an edge with true relative pose ``T_ij`` (3, 3)."""
    d = float(np.hypot(T_ij[0, 2], T_ij[1, 2]))
    a = abs(float(np.arctan2(T_ij[1, 0], T_ij[0, 0])))
    return np.asarray(cfg.base) + np.asarray(cfg.per_metre) * d + np.asarray(cfg.per_rad) * a


def simulate_visual_edges(
    poses: np.ndarray, cfg: VisualSimConfig, rng: np.random.Generator
) -> tuple[list[list[RelativePose]], np.ndarray]:
    """Visual edges into every frame from its K predecessors.

    Args:
        poses: (N, 3, 3) true SE(2) ``T_wk``.
        cfg: noise settings.
        rng: random generator.
    Returns:
        (edges, outlier) where ``edges[k]`` lists the RelativePose(i, k) for i = k-1 … k-K
        (empty for k = 0) and ``outlier[k, d-1]`` says whether edge (k-d, k) is an outlier.
    """
    poses = np.asarray(poses, dtype=np.float64)
    N = len(poses)
    edges: list[list[RelativePose]] = [[] for _ in range(N)]
    outlier = np.zeros((N, cfg.K), dtype=bool)
    for k in range(1, N):
        for d in range(1, min(cfg.K, k) + 1):
            i = k - d
            T_true = se2_relative(poses[i], poses[k])
            sig = visual_sigmas(T_true, cfg)
            xi = sig * rng.standard_normal(3)
            if rng.random() < cfg.outlier_rate:
                outlier[k, d - 1] = True
                ang = rng.uniform(0, 2 * np.pi)
                r = rng.uniform(*cfg.outlier_translation)
                th = rng.uniform(*cfg.outlier_rotation) * rng.choice([-1.0, 1.0])
                xi = np.array([r * np.cos(ang), r * np.sin(ang), th])
            edges[k].append(RelativePose(i, k, T_true @ se2_exp(xi), np.diag(sig**2)))
    return edges, outlier


def _frame_twists(stamps: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward speed and yaw rate (N-1,) holding the true motion of each frame interval."""
    rel = se2_relative(poses[:-1], poses[1:])
    xi = se2_log(rel)
    dt = np.diff(stamps)
    return xi[:, 0] / dt, xi[:, 2] / dt


def _sample_times(stamps: np.ndarray, rate: float) -> np.ndarray:
    n = int(np.floor((stamps[-1] - stamps[0]) * rate)) + 1
    t = stamps[0] + np.arange(n) / rate
    return t if t[-1] >= stamps[-1] else np.append(t, stamps[-1])


def simulate_wheel_log(
    stamps: np.ndarray,
    poses: np.ndarray,
    rng: np.random.Generator,
    rate: float = 100.0,
    scale_error: float = 0.0,
    sigma_along: float = 0.0,
    sigma_yaw_per_m: float = 0.0,
    sigma_yaw_per_rad: float = 0.0,
) -> WheelLog:
    """Wheel odometry covering [stamps[0], stamps[-1]] from a true trajectory.

    Args:
        stamps: (N,) frame times, s, increasing.
        poses: (N, 3, 3) true SE(2) poses.
        rng: random generator.
        rate: samples per second.
        scale_error: the wheel speeds are (1 + scale_error) times the truth.
        sigma_along: m/sqrt(m) random-walk noise on the distance.
        sigma_yaw_per_m, sigma_yaw_per_rad: rad/sqrt(m), rad/sqrt(rad) noise on the yaw.
    Returns:
        WheelLog with t, v, omega.
    """
    stamps = np.asarray(stamps, dtype=np.float64)
    v_f, w_f = _frame_twists(stamps, np.asarray(poses, dtype=np.float64))
    t = _sample_times(stamps, rate)
    idx = np.clip(np.searchsorted(stamps, t, side="right") - 1, 0, len(v_f) - 1)
    v, w = v_f[idx], w_f[idx]
    h = 1.0 / rate
    ds, dth = np.abs(v) * h, np.abs(w) * h
    v_noise = sigma_along * np.sqrt(ds) / h * rng.standard_normal(len(t))
    w_noise = np.sqrt(sigma_yaw_per_m**2 * ds + sigma_yaw_per_rad**2 * dth) / h * rng.standard_normal(len(t))
    return WheelLog(t, (1.0 + scale_error) * v + v_noise, w + w_noise)


def simulate_imu_log(
    stamps: np.ndarray,
    poses: np.ndarray,
    rng: np.random.Generator,
    rate: float = 100.0,
    noise_density: float = 0.0,
    bias: float = 0.0,
) -> ImuLog:
    """Gyro yaw rate covering [stamps[0], stamps[-1]]: truth + constant ``bias`` (rad/s) + white noise.

    ``noise_density`` is in rad/s/sqrt(Hz): each sample's noise sigma is ``density * sqrt(rate)``.
    """
    stamps = np.asarray(stamps, dtype=np.float64)
    _, w_f = _frame_twists(stamps, np.asarray(poses, dtype=np.float64))
    t = _sample_times(stamps, rate)
    idx = np.clip(np.searchsorted(stamps, t, side="right") - 1, 0, len(w_f) - 1)
    return ImuLog(t, w_f[idx] + bias + noise_density * np.sqrt(rate) * rng.standard_normal(len(t)))

"""Noise models of the smoother's factors, one builder per kind of measurement.

Covariances and sigmas are in GTSAM's local tangent (x, y, theta), m and rad. The
``*_covariance`` functions are pure numpy (the consensus guess inverts them too); the
``*_noise`` functions wrap them in ``gtsam.noiseModel`` objects.

- visual: ``inflation * cov + diag(sigma_floor^2)`` (``default_sigma * sqrt(j - i)`` without
  a stated covariance), a Gaussian wrapped in the robust kernel of ``visual.kernel``;
- wheel: the increment's covariance + ``diag(sigma_floor^2)``, Gaussian;
- gyro: ``sqrt(var + sigma_floor^2)`` on the yaw, 1-D (bias factor) or a Pose2 diagonal whose
  x/y sigmas of ``GYRO_XY_SIGMA`` make it rotation-only;
- gyro bias: the prior ``bias_sigma`` on the first state, a random walk
  ``bias_random_walk * sqrt(dt)`` between states;
- wheel scale: the prior ``scale_error`` on the scale state;
- prior on the first pose and the constant-velocity bridge: diagonal sigmas.

The wheel and gyro floors are added here, once: the increments of ``graph.measurements``
carry the sensors' own covariances only.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np

from bevfg.types import RelativePose
from graph.config import GyroNoiseConfig, RobustKernel, VisualNoiseConfig, WheelNoiseConfig
from graph.measurements import GyroIncrement, WheelIncrement

__all__ = [
    "GYRO_XY_SIGMA",
    "bias_prior_noise",
    "bias_walk_noise",
    "bridge_noise",
    "bridge_sigmas",
    "gyro_noise",
    "gyro_pose_noise",
    "prior_noise",
    "scale_prior_noise",
    "spd",
    "visual_covariance",
    "visual_noise",
    "wheel_covariance",
    "wheel_noise",
]

#: Sigma (m) of the x/y rows of a rotation-only gyro constraint (information 1e-6 / m^2).
GYRO_XY_SIGMA = 1e3


def spd(cov: np.ndarray) -> np.ndarray | None:
    """(3, 3) symmetrised covariance if it is positive definite, else None."""
    cov = 0.5 * (cov + cov.T)
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return None
    return cov


def _gaussian(cov: np.ndarray, what: str) -> gtsam.noiseModel.Gaussian:
    sym = spd(cov)
    if sym is None:
        raise ValueError(f"{what} covariance is not positive definite:\n{cov}")
    return gtsam.noiseModel.Gaussian.Covariance(sym)


def visual_covariance(e: RelativePose, vc: VisualNoiseConfig) -> np.ndarray:
    """(3, 3) covariance of a visual edge: the stated one inflated (or the default), plus the floor."""
    if e.cov is None:
        cov = np.diag((np.asarray(vc.default_sigma) * np.sqrt(max(e.j - e.i, 1))) ** 2)
    else:
        cov = vc.inflation * np.asarray(e.cov, dtype=np.float64)
    return cov + np.diag(np.square(vc.sigma_floor))


def visual_noise(e: RelativePose, vc: VisualNoiseConfig) -> gtsam.noiseModel.Base:
    """Gaussian of :func:`visual_covariance` in the robust kernel ``vc.kernel`` (threshold ``kernel_param``)."""
    gaussian = _gaussian(visual_covariance(e, vc), f"visual edge ({e.i}, {e.j})")
    if vc.kernel is RobustKernel.HUBER:
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(vc.kernel_param), gaussian)
    if vc.kernel is RobustKernel.CAUCHY:
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(vc.kernel_param), gaussian)
    return gaussian


def wheel_covariance(wheel: WheelIncrement, wc: WheelNoiseConfig) -> np.ndarray:
    """(3, 3) covariance of a wheel increment plus ``diag(sigma_floor^2)``."""
    return np.asarray(wheel.cov, dtype=np.float64) + np.diag(np.square(wc.sigma_floor))


def wheel_noise(wheel: WheelIncrement, wc: WheelNoiseConfig) -> gtsam.noiseModel.Gaussian:
    """Gaussian of :func:`wheel_covariance` (symmetrised)."""
    return _gaussian(wheel_covariance(wheel, wc), "wheel increment")


def _gyro_sigma(gyro: GyroIncrement, gc: GyroNoiseConfig) -> float:
    return float(np.sqrt(gyro.var + gc.sigma_floor**2))


def gyro_noise(gyro: GyroIncrement, gc: GyroNoiseConfig) -> gtsam.noiseModel.Isotropic:
    """1-D yaw noise of the gyro factor with a bias state, rad."""
    return gtsam.noiseModel.Isotropic.Sigma(1, _gyro_sigma(gyro, gc))


def gyro_pose_noise(gyro: GyroIncrement, gc: GyroNoiseConfig) -> gtsam.noiseModel.Diagonal:
    """Pose2 noise (GYRO_XY_SIGMA m, GYRO_XY_SIGMA m, yaw sigma rad) of the rotation-only gyro factor."""
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([GYRO_XY_SIGMA, GYRO_XY_SIGMA, _gyro_sigma(gyro, gc)]))


def bias_prior_noise(gc: GyroNoiseConfig) -> gtsam.noiseModel.Isotropic:
    """Prior sigma ``bias_sigma`` (rad/s) of the first gyro bias state."""
    return gtsam.noiseModel.Isotropic.Sigma(1, gc.bias_sigma)


def bias_walk_noise(gc: GyroNoiseConfig, dt: float) -> gtsam.noiseModel.Isotropic:
    """Random walk ``bias_random_walk * sqrt(dt)`` (rad/s) between bias states ``dt`` s apart."""
    return gtsam.noiseModel.Isotropic.Sigma(1, gc.bias_random_walk * np.sqrt(max(dt, 1e-6)))


def scale_prior_noise(wc: WheelNoiseConfig) -> gtsam.noiseModel.Isotropic:
    """Prior sigma ``scale_error`` of the wheel scale state."""
    return gtsam.noiseModel.Isotropic.Sigma(1, wc.scale_error)


def prior_noise(sigmas: Sequence[float]) -> gtsam.noiseModel.Diagonal:
    """Diagonal noise (m, m, rad) of the prior on the first pose."""
    return gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas, dtype=np.float64))


def bridge_sigmas(base: Sequence[float], frames: int) -> np.ndarray:
    """(3,) sigmas (m, m, rad) of a constant-velocity bridge over ``frames`` frame ids."""
    return np.asarray(base) * np.sqrt(frames)


def bridge_noise(sigmas: np.ndarray) -> gtsam.noiseModel.Diagonal:
    """Diagonal noise of a constant-velocity bridge with :func:`bridge_sigmas`."""
    return gtsam.noiseModel.Diagonal.Sigmas(sigmas)

"""Factor builders, one per sensor, adding to the factors, values and stamps of one frame.

- prior: ``PriorFactorPose2`` on the first pose;
- visual: ``BetweenFactorPose2(X(i), X(k), T_ik)`` in the robust visual noise;
- wheel: ``BetweenFactorPose2(X(p), X(k))``, or with ``scale_model: state`` a CustomFactor
  on ``(X(p), X(k), S)`` with one scale state ``S`` for the sequence (a prior
  ``scale_error`` when it is created);
- bridge: a constant-velocity ``BetweenFactorPose2`` with a large covariance;
- gyro: ``bias_model: none | allowance`` use a ``BetweenFactorPose2`` with measurement
  ``Pose2(0, 0, dtheta)`` and sigmas ``(1e3 m, 1e3 m, sigma_theta)``: a standard C++ factor
  (fast, no Python callback) whose theta residual is exactly ``wrap(theta_k - theta_p -
  dtheta)`` and whose x/y rows carry an information of 1e-6 / m^2, negligible beside any
  visual or wheel edge. ``bias_model: state`` needs the bias in the residual, which no
  built-in Pose2 factor has, so it is a ``gtsam.CustomFactor`` on ``(X(p), X(k), B(k))``
  with residual ``wrap(theta_k - theta_p - (dtheta - b_k dt))``; the scalar bias states
  ``B(k)`` form a random walk (``BetweenFactorDouble``) with a prior on the first one. A
  ``BetweenFactorRot2`` on auxiliary rotation keys would need its own Pose2-Rot2 link
  factor and bias handling all the same, so it buys nothing here.

The builders keep GTSAM's order of the factors (the smoothers' orderings depend on it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import gtsam
import numpy as np

from bevfg.geometry import se2, se2_xyt, wrap_angle
from bevfg.types import RelativePose
from graph import noise
from graph.config import BiasModel, GyroNoiseConfig, ScaleModel, VisualNoiseConfig, WheelNoiseConfig
from graph.keys import SCALE_KEY, bias_key, pose_key
from graph.measurements import GyroIncrement, WheelIncrement

__all__ = [
    "BiasLink",
    "FrameFactors",
    "add_bridge",
    "add_gyro",
    "add_prior",
    "add_visual",
    "add_wheel",
    "from_pose2",
    "to_pose2",
]


def to_pose2(T: np.ndarray) -> gtsam.Pose2:
    """gtsam.Pose2 of a (3, 3) SE(2) matrix."""
    x, y, th = se2_xyt(T)
    return gtsam.Pose2(float(x), float(y), float(th))


def from_pose2(p: gtsam.Pose2) -> np.ndarray:
    """(3, 3) SE(2) matrix of a gtsam.Pose2."""
    return se2(p.x(), p.y(), p.theta())


@dataclass
class FrameFactors:
    """What one frame adds to the smoother: new factors, initial values and key stamps (clock)."""

    graph: gtsam.NonlinearFactorGraph = field(default_factory=gtsam.NonlinearFactorGraph)
    values: gtsam.Values = field(default_factory=gtsam.Values)
    stamps: dict[int, float] = field(default_factory=dict)


@dataclass(frozen=True)
class BiasLink:
    """The latest gyro bias state still in the window, which a new one chains to.

    Attributes:
        frame: its frame id.
        dt: s from its frame's stamp to the new frame's.
        estimate: its current estimate, rad/s (the new state's initial value).
    """

    frame: int
    dt: float
    estimate: float


def _gyro_bias_factor(noise_model, keys: Sequence[int], dtheta: float, dt: float) -> gtsam.CustomFactor:
    """Residual wrap(theta_j - theta_i - (dtheta - b dt)) on (X(i), X(j), B(j)).

    The gyro measures ``dtheta = (theta_j - theta_i) + b dt + noise``; Pose2's local
    (right) perturbation moves theta by the third tangent component, hence the Jacobians.
    """
    Hi, Hj, Hb = np.array([[0.0, 0.0, -1.0]]), np.array([[0.0, 0.0, 1.0]]), np.array([[dt]])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        ki, kj, kb = this.keys()
        th_i = values.atPose2(ki).theta()
        th_j = values.atPose2(kj).theta()
        b = values.atDouble(kb)
        if H is not None:
            H[0], H[1], H[2] = Hi, Hj, Hb
        return np.array([float(wrap_angle(th_j - th_i - dtheta + b * dt))])

    return gtsam.CustomFactor(noise_model, list(keys), error)


def _wheel_scale_factor(noise_model, keys: Sequence[int], T_meas: np.ndarray) -> gtsam.CustomFactor:
    """Wheel between factor with a scale state: on (X(i), X(j), S), wheel distance = (1 + s) x true.

    Residual ``Log(M(s)^-1 X_i^-1 X_j)`` with ``M(s) = (R_meas, t_meas / (1 + s))``; the pose
    Jacobians are those of a BetweenFactorPose2, the scale one is a central difference.
    """
    x, y, th = (float(v) for v in se2_xyt(T_meas))

    def residual(D: gtsam.Pose2, s: float) -> tuple[np.ndarray, gtsam.Pose2]:
        E = gtsam.Pose2(x / (1.0 + s), y / (1.0 + s), th).between(D)
        return gtsam.Pose2.Logmap(E), E

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        ki, kj, ks = this.keys()
        Xi, Xj, s = values.atPose2(ki), values.atPose2(kj), values.atDouble(ks)
        D = Xi.between(Xj)
        e, E = residual(D, s)
        if H is not None:
            J = gtsam.Pose2.LogmapDerivative(E)
            H[0] = -J @ D.inverse().AdjointMap()
            H[1] = J
            h = 1e-6
            H[2] = ((residual(D, s + h)[0] - residual(D, s - h)[0]) / (2 * h)).reshape(3, 1)
        return e

    return gtsam.CustomFactor(noise_model, list(keys), error)


def add_prior(new: FrameFactors, k: int, T_w0: np.ndarray, sigmas: Sequence[float]) -> None:
    """Prior ``T_w0`` (3, 3) on X(k) with diagonal ``sigmas`` (m, m, rad)."""
    new.graph.add(gtsam.PriorFactorPose2(pose_key(k), to_pose2(T_w0), noise.prior_noise(sigmas)))


def add_visual(new: FrameFactors, k: int, e: RelativePose, vc: VisualNoiseConfig) -> None:
    """Visual edge ``T_ik`` between X(e.i) and X(k) in its robust noise."""
    T_ik = to_pose2(np.asarray(e.T_ij))
    new.graph.add(gtsam.BetweenFactorPose2(pose_key(e.i), pose_key(k), T_ik, noise.visual_noise(e, vc)))


def add_wheel(new: FrameFactors, kp: int, k: int, wheel: WheelIncrement, wc: WheelNoiseConfig, has_scale: bool) -> bool:
    """Wheel increment X(kp) -> X(k); with a scale state, create S first unless ``has_scale``.

    Returns:
        whether the scale state S exists after this call.
    """
    model = noise.wheel_noise(wheel, wc)
    if wc.scale_model is not ScaleModel.STATE:
        T_pk = to_pose2(np.asarray(wheel.T_ij))
        new.graph.add(gtsam.BetweenFactorPose2(pose_key(kp), pose_key(k), T_pk, model))
        return has_scale
    if not has_scale:
        new.graph.add(gtsam.PriorFactorDouble(SCALE_KEY, 0.0, noise.scale_prior_noise(wc)))
        new.values.insert(SCALE_KEY, 0.0)
    new.graph.add(_wheel_scale_factor(model, [pose_key(kp), pose_key(k), SCALE_KEY], np.asarray(wheel.T_ij)))
    return True


def add_bridge(new: FrameFactors, kp: int, k: int, T_pk: np.ndarray, sigmas: np.ndarray) -> None:
    """Constant-velocity guess ``T_pk`` (3, 3) between X(kp) and X(k) with diagonal ``sigmas``."""
    new.graph.add(gtsam.BetweenFactorPose2(pose_key(kp), pose_key(k), to_pose2(T_pk), noise.bridge_noise(sigmas)))


def add_gyro(
    new: FrameFactors,
    kp: int,
    k: int,
    gyro: GyroIncrement,
    dt: float,
    gc: GyroNoiseConfig,
    link: BiasLink | None,
    clock: float,
) -> None:
    """Gyro yaw increment X(kp) -> X(k) over ``dt`` s; with a bias state, B(k) and its chain.

    With ``bias_model: state``, B(k) is chained to ``link`` by a random walk and starts at
    its estimate, or (``link`` None) gets the prior ``bias_sigma`` and starts at 0; it is
    stamped ``clock``.
    """
    if gc.bias_model is not BiasModel.STATE:
        dtheta = gtsam.Pose2(0.0, 0.0, float(gyro.dtheta))
        new.graph.add(gtsam.BetweenFactorPose2(pose_key(kp), pose_key(k), dtheta, noise.gyro_pose_noise(gyro, gc)))
        return
    keys = [pose_key(kp), pose_key(k), bias_key(k)]
    new.graph.add(_gyro_bias_factor(noise.gyro_noise(gyro, gc), keys, gyro.dtheta, dt))
    if link is not None:
        walk = noise.bias_walk_noise(gc, link.dt)
        new.graph.add(gtsam.BetweenFactorDouble(bias_key(link.frame), bias_key(k), 0.0, walk))
        b0 = link.estimate
    else:
        new.graph.add(gtsam.PriorFactorDouble(bias_key(k), 0.0, noise.bias_prior_noise(gc)))
        b0 = 0.0
    new.values.insert(bias_key(k), float(b0))
    new.stamps[bias_key(k)] = clock

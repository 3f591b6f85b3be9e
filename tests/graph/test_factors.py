"""Factor builders and noise models: CustomFactor Jacobians vs numerical ones, keys, noise kinds."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from bevfg.geometry import se2
from bevfg.types import RelativePose
from graph import factors, noise
from graph.config import (
    BiasModel,
    GraphConfig,
    GyroNoiseConfig,
    RobustKernel,
    ScaleModel,
    VisualNoiseConfig,
    WheelNoiseConfig,
)
from graph.keys import SCALE_KEY, bias_key, pose_key
from graph.measurements import GyroIncrement, WheelIncrement


def _values(theta_j: float = 0.5) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(pose_key(0), gtsam.Pose2(0.1, -0.2, 0.3))
    v.insert(pose_key(1), gtsam.Pose2(1.2, 0.4, theta_j))
    v.insert(bias_key(1), 0.004)
    v.insert(SCALE_KEY, 0.03)
    return v


def _dim(key: int) -> int:
    return 3 if key in (pose_key(0), pose_key(1)) else 1


def _numerical_jacobian(factor: gtsam.NonlinearFactor, values: gtsam.Values, h: float = 1e-6) -> np.ndarray:
    """(m, n) central-difference Jacobian of the unwhitened error in the keys' local tangents."""

    def error_at(key: int, step: np.ndarray) -> np.ndarray:
        delta = gtsam.VectorValues()
        for other in factor.keys():
            delta.insert(other, step if other == key else np.zeros(_dim(other)))
        return factor.unwhitenedError(values.retract(delta))

    cols = []
    for key in factor.keys():
        for d in range(_dim(key)):
            step = np.zeros(_dim(key))
            step[d] = h
            cols.append((error_at(key, step) - error_at(key, -step)) / (2 * h))
    return np.stack(cols, axis=1)


def _analytic_jacobian(factor: gtsam.NonlinearFactor, values: gtsam.Values) -> np.ndarray:
    A, _ = factor.linearize(values).jacobian()
    return A


@pytest.mark.parametrize("theta_j", [0.5, np.pi - 0.01])
def test_custom_factor_jacobians_match_numerical_ones(theta_j):
    v = _values(theta_j)
    new = factors.FrameFactors()
    wheel = WheelIncrement(se2(1.0, 0.2, 0.1), np.diag([0.01, 0.02, 0.001]) ** 2)
    factors.add_wheel(new, 0, 1, wheel, WheelNoiseConfig(scale_model=ScaleModel.STATE), has_scale=True)
    gyro = GyroIncrement(0.25, 1e-6, 0.0, 0.1)
    factors.add_gyro(new, 0, 1, gyro, 0.1, GyroNoiseConfig(bias_model=BiasModel.STATE), None, 1.0)
    custom = [new.graph.at(i) for i in range(new.graph.size()) if isinstance(new.graph.at(i), gtsam.CustomFactor)]
    assert len(custom) == 2, "one wheel-scale and one gyro-bias CustomFactor"
    for f in custom:
        sqrt_info = f.noiseModel().R()  # whitening: A = R J
        np.testing.assert_allclose(
            _analytic_jacobian(f, v), sqrt_info @ _numerical_jacobian(f, v), rtol=1e-5, atol=1e-6
        )


def test_builders_add_their_states_once_with_the_right_priors():
    wc, gc = WheelNoiseConfig(scale_model=ScaleModel.STATE), GyroNoiseConfig(bias_model=BiasModel.STATE)
    wheel = WheelIncrement(se2(1.0, 0.0, 0.0), np.eye(3) * 1e-4)
    new = factors.FrameFactors()
    assert factors.add_wheel(new, 0, 1, wheel, wc, has_scale=False)
    assert new.values.exists(SCALE_KEY) and new.graph.size() == 2  # scale prior + wheel factor
    again = factors.FrameFactors()
    assert factors.add_wheel(again, 1, 2, wheel, wc, has_scale=True)
    assert not again.values.exists(SCALE_KEY) and again.graph.size() == 1
    gyro = GyroIncrement(0.1, 1e-6)
    first = factors.FrameFactors()
    factors.add_gyro(first, 0, 1, gyro, 0.1, gc, None, 1.0)  # no link: prior, starts at 0
    assert first.values.atDouble(bias_key(1)) == 0.0 and first.stamps == {bias_key(1): 1.0}
    chained = factors.FrameFactors()
    factors.add_gyro(chained, 1, 2, gyro, 0.1, gc, factors.BiasLink(1, 0.1, 0.003), 2.0)
    assert chained.values.atDouble(bias_key(2)) == 0.003
    assert isinstance(chained.graph.at(1), gtsam.BetweenFactorDouble)
    plain = factors.FrameFactors()
    factors.add_gyro(plain, 0, 1, gyro, 0.1, GyroNoiseConfig(bias_model=BiasModel.NONE), None, 1.0)
    assert isinstance(plain.graph.at(0), gtsam.BetweenFactorPose2) and plain.values.size() == 0


@pytest.mark.parametrize("kernel", list(RobustKernel))
def test_visual_noise_has_the_kernel_and_the_floored_covariance(kernel):
    vc = VisualNoiseConfig(kernel=kernel, inflation=2.0)
    e = RelativePose(3, 5, np.eye(3), np.diag([0.1, 0.2, 0.01]) ** 2)
    cov = noise.visual_covariance(e, vc)
    np.testing.assert_allclose(cov, 2.0 * e.cov + np.diag(np.square(vc.sigma_floor)))
    model = noise.visual_noise(e, vc)
    assert isinstance(model, gtsam.noiseModel.Robust) == (kernel is not RobustKernel.NONE), kernel
    no_cov = noise.visual_covariance(RelativePose(3, 5, np.eye(3)), vc)  # default sigma * sqrt(2)
    np.testing.assert_allclose(np.diag(no_cov), 2 * np.square(vc.default_sigma) + np.square(vc.sigma_floor))
    with pytest.raises(ValueError, match="not positive definite"):
        noise.visual_noise(RelativePose(3, 5, np.eye(3), -np.eye(3)), vc)


def test_scalar_noise_models_carry_the_configured_sigmas():
    gc, wc = GraphConfig().gyro, GraphConfig().wheel
    gyro = GyroIncrement(0.1, 4e-6)
    sigma = np.sqrt(4e-6 + gc.sigma_floor**2)
    np.testing.assert_allclose(noise.gyro_noise(gyro, gc).sigmas(), [sigma])
    np.testing.assert_allclose(noise.gyro_pose_noise(gyro, gc).sigmas(), [noise.GYRO_XY_SIGMA] * 2 + [sigma])
    np.testing.assert_allclose(noise.bias_prior_noise(gc).sigmas(), [gc.bias_sigma])
    np.testing.assert_allclose(noise.bias_walk_noise(gc, 0.25).sigmas(), [gc.bias_random_walk * 0.5])
    np.testing.assert_allclose(noise.scale_prior_noise(wc).sigmas(), [wc.scale_error])
    np.testing.assert_allclose(noise.bridge_sigmas((2.0, 1.0, 0.2), 4), [4.0, 2.0, 0.4])
    assert noise.spd(np.diag([1.0, -1.0, 1.0])) is None
